"""Videos of evaluation episodes: MuJoCo's offscreen frames of chosen sub-envs of an evaluation env,
every ``every``-th step, encoded to H.264 mp4 with PyAV (FFmpeg's encoder, bundled in its wheels).

Rendering is software-only on a machine without a GPU (EGL, about 0.05 s per 120 x 160 frame
here), so it stays off the training hot path: only evaluation episodes are recorded, only when
asked (``eval.video=true``, ``evaluate.py --video``), at a small size and a stride. TorchRL's
``VideoRecorder`` transform would render every step of every sub-env of the env it wraps, and
its loggers' video paths need torchvision or moviepy, which this project does not install.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import av
import numpy as np
from torch import Tensor
from torchrl.envs import TransformedEnv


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
        self.frames: list[list[np.ndarray]] = [[] for _ in self.sub_envs]
        self._step = 0

    @property
    def fps(self) -> float:
        return 1.0 / (self.base.control_timestep * self.every)

    def start(self) -> None:
        self.frames = [[] for _ in self.sub_envs]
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
        write_mp4(self.frames[k], path, self.fps)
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
            for packet in stream.encode(av.VideoFrame.from_ndarray(padded, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def filmstrip(frames: Sequence[np.ndarray], n: int = 8) -> np.ndarray:
    """``n`` evenly spaced frames, ``[n, H, W, 3]`` (TensorBoard's images: it has no mp4)."""
    idx = np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int)
    return np.stack([frames[i] for i in idx])
