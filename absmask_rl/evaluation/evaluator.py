"""Videos of evaluation episodes: MuJoCo's offscreen frames of chosen sub-envs of an evaluation env,
every ``every``-th step, encoded to H.264 mp4 with PyAV (FFmpeg's encoder, bundled in its wheels).

Rendering is software-only on a machine without a GPU (EGL, about 0.05 s per 120 x 160 frame
here), so it stays off the training hot path: only evaluation episodes are recorded, only when
asked (``eval.video=true``, ``evaluate.py --video``), at a small size and a stride. TorchRL's
``VideoRecorder`` transform would render every step of every sub-env of the env it wraps, and
its loggers' video paths need torchvision or moviepy, which this project does not install.

Deterministic evaluation on a separate env with its own distractors (§5.1, "Evaluation Protocol").

The evaluation env runs ``episodes`` episodes of every seed of the batch in lockstep (``K x
episodes`` sub-envs, seed-major), so the policy is called once per step for all of them. Each
seed's episodes share that seed's evaluation distractor parameters, drawn independently of
training from its own ``eval_distractors`` stream; with ``resample_distractors`` each seed draws a
fresh set before every evaluation after the first, as in the paper's released code.
``before_each`` runs before every evaluation (PPO loads the training env's observation-normalisation
statistics into the evaluation env).

The loop is a plain ``step`` / ``step_mdp`` loop rather than ``env.rollout``: it keeps only the
running returns, not every step of every episode (a 50-episode evaluation of 8 seeds would
otherwise hold 400,000 transitions); ``observe`` sees each step's policy input when a caller
needs the states (the distractor-shift probe), with the mask of episodes not yet ended.

``start_state`` is the env's state right before the latest evaluation's reset (its distractor
parameters and random streams, after the re-draw and ``before_each``); the checkpoint keeps it,
so ``evaluate.py`` can run that evaluation again and get its returns exactly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import av
import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type
from torchrl.envs.utils import step_mdp

from absmask_rl.envs.env import distractor_transform, env_state, load_env_state


class EpisodeRecorder:
    """Frames of the first episode of ``sub_envs`` (one per seed: its first evaluation episode),
    at every evaluation, or at the next one only (``once``)."""

    def __init__(
        self,
        env: TransformedEnv,
        sub_envs: Sequence[int],
        every: int,
        height: int,
        width: int,
        camera: int = 0,
        once: bool = False,
    ) -> None:
        self.base = env.base_env
        self.sub_envs = list(sub_envs)
        self.every, self.height, self.width, self.camera = every, height, width, camera
        self.once = once
        self.start()

    def start(self) -> None:
        self.frames: list[list[np.ndarray]] = [[] for _ in self.sub_envs]
        self._step = 0

    def capture(self, finished: Tensor) -> None:
        """Called before each step's action: the state the policy acts on."""
        if self._step % self.every == 0:
            for frames, i in zip(self.frames, self.sub_envs, strict=True):
                if not bool(finished[i]):
                    frames.append(self.base.render(i, self.height, self.width, self.camera))
        self._step += 1

    def write(self, k: int, path: Path) -> Path:
        """The ``k``-th recorded episode as an mp4 at ``path``."""
        write_mp4(self.frames[k], path, 1.0 / (self.base.control_timestep * self.every))
        return path

    def clear(self) -> None:
        """Drop the recorded frames (an episode of them is megabytes per seed)."""
        self.frames = [[] for _ in self.sub_envs]


def write_mp4(frames: Sequence[np.ndarray], path: Path, fps: float) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    height, width = frames[0].shape[:2]
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=max(1, round(fps)))
        stream.width, stream.height = width + width % 2, height + height % 2  # H.264: even sizes
        stream.pix_fmt = "yuv420p"
        for frame in frames:
            padded = np.pad(frame, ((0, height % 2), (0, width % 2), (0, 0)))
            container.mux(stream.encode(av.VideoFrame.from_ndarray(padded, format="rgb24")))
        container.mux(stream.encode())  # the encoder's buffered packets


def filmstrip(frames: Sequence[np.ndarray], n: int = 8) -> np.ndarray:
    """``n`` evenly spaced frames, ``[n, H, W, 3]`` (TensorBoard's images: it has no mp4)."""
    idx = np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int)
    return np.stack([frames[i] for i in idx])


class Evaluator:
    def __init__(
        self,
        env: TransformedEnv,
        distractor_generators: Sequence[torch.Generator],
        resample_distractors: bool,
        max_steps: int,
        device: torch.device | str = "cpu",
        before_each: Callable[[], None] | None = None,
    ) -> None:
        self.env = env
        self.distractor_generators = list(distractor_generators)
        self.resample_distractors = resample_distractors
        self.max_steps = max_steps
        self.device = torch.device(device)
        self.before_each = before_each
        self.count = 0
        self.start_state: dict | None = None
        self.recorder: EpisodeRecorder | None = None  # records the evaluation's video when set

    @torch.no_grad()
    def __call__(
        self,
        policy: TensorDictModuleBase,
        start_state: dict | None = None,
        observe: Callable[[TensorDictBase, Tensor], None] | None = None,
    ) -> Tensor:
        """Returns ``[K, episodes]`` of deterministic episodes: each seed's first episode per
        sub-env (the task's own return, before any reward transform; an episode cut by
        ``max_steps`` counts up to its last step). ``start_state``: run from that state (an
        earlier evaluation's ``start_state``: the same episodes again) instead of the next draw."""
        if start_state is None:
            if self.resample_distractors and self.count > 0:
                distractor_transform(self.env).resample(self.distractor_generators)
            self.count += 1
        if self.before_each is not None:
            self.before_each()
        if start_state is not None:
            self.env.reset()  # builds lazily initialised transform state (VecNorm) before the load
            load_env_state(self.env, start_state)
        self.start_state = env_state(self.env)
        n = self.env.batch_size.numel()
        returns = torch.zeros(n)
        finished = torch.zeros(n, dtype=torch.bool)
        in_keys = policy.in_keys
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            td = self.env.reset()
            recorder = self.recorder
            if recorder is not None:
                recorder.start()
                if recorder.once:
                    self.recorder = None
            for _ in range(self.max_steps):
                obs = td.select(*in_keys)
                if observe is not None:
                    observe(obs, ~finished)
                if recorder is not None:
                    recorder.capture(finished)
                action = policy(obs if self.device.type == "cpu" else obs.to(self.device)).get("action")
                td.set("action", action.to(td.device))
                td = self.env.step(td)
                nxt = td.get("next")
                done = nxt.get("done").reshape(n)
                newly = done & ~finished
                returns = torch.where(newly, nxt.get("episode_reward").reshape(n), returns)
                finished |= done
                if bool(finished.all()):
                    break
                td = step_mdp(td)
            returns = torch.where(~finished, nxt.get("episode_reward").reshape(n), returns)
        return returns.view(len(self.distractor_generators), -1)
