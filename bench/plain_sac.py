"""Plain-PyTorch SAC on DMC with the paper's distractors: the speed anchor of the TorchRL stack.

A CleanRL-style training loop, read top to bottom, with the experiment of ``conf/algo/sac.yaml``
(Appendix C.1): DMC observation dict flattened, then 20 controllable ``x_con = W a + b`` and 20
uncontrollable ``x_unc ~ U(mu - 1, mu + 1)`` distractors; twin-Q SAC with learned entropy
coefficient, ``learning_starts`` uniform-random frames, then one update per frame. It uses nothing
from ``absmask_rl``, so "our stack must not be slower than this per core" compares against code a
researcher would write by hand.

    OMP_NUM_THREADS=1 taskset -c 0 python bench/plain_sac.py --task cheetah-run --frames 3000 \\
        --learning-starts 1000 --threads 1 --seed 0

Prints a progress line (frame, frames/s) to stderr every 1000 frames and one JSON line at the end;
``run(...)`` returns the same dict for other bench scripts. ``bench/bench_sac.py`` times ``PlainSAC``.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time

import dm_env
import numpy as np
import torch
from dm_control import suite
from torch import Tensor, nn
from torch.nn.functional import softplus

N_CON = N_UNC = 20
SCALE_BIAS = float(np.log(np.expm1(0.99)))  # softplus(x + SCALE_BIAS) + 0.01 is 1 at x = 0


def mlp(n_in: int, n_out: int, hidden: int = 256) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_out)
    )


def adam(params: list[nn.Parameter], lr: float) -> torch.optim.Adam:
    try:  # the fused kernel (CPU since torch 2.4) is the fastest; foreach otherwise
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, foreach=True)


def sample_action(actor: nn.Module, obs: Tensor) -> tuple[Tensor, Tensor]:
    """Tanh-Gaussian action (reparameterised) and its log-prob with the tanh correction."""
    loc, raw_scale = actor(obs).chunk(2, -1)
    scale = softplus(raw_scale + SCALE_BIAS) + 0.01
    eps = torch.randn_like(loc)
    u = loc + scale * eps
    # log N(u; loc, scale) - log|d tanh(u)/du|, the latter as 2 (log 2 - u - softplus(-2u)) (stable)
    log_prob = -0.5 * eps.pow(2) - scale.log() - 0.5 * np.log(2 * np.pi)
    log_prob = log_prob - 2 * (np.log(2) - u - softplus(-2 * u))
    return torch.tanh(u), log_prob.sum(-1)


class PlainSAC:
    """One SAC update in plain PyTorch: twin critics + Polyak targets, auto-entropy, clipped Adam."""

    def __init__(self, obs_dim: int, action_dim: int, gamma: float = 0.99, tau: float = 0.005) -> None:
        self.actor = mlp(obs_dim, 2 * action_dim)
        self.qs = nn.ModuleList(mlp(obs_dim + action_dim, 1) for _ in range(2))
        self.targets = copy.deepcopy(self.qs).requires_grad_(False)
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.target_entropy, self.gamma, self.tau = -float(action_dim), gamma, tau
        self.actor_params, self.q_params = list(self.actor.parameters()), list(self.qs.parameters())
        self.target_params = list(self.targets.parameters())
        self.actor_opt, self.q_opt = adam(self.actor_params, 3e-4), adam(self.q_params, 1e-3)
        self.alpha_opt = adam([self.log_alpha], 1e-3)

    def update(
        self, obs: Tensor, action: Tensor, reward: Tensor, next_obs: Tensor, terminated: Tensor
    ) -> None:
        """One step of critics, actor and entropy coefficient on a batch (``terminated`` as 0/1 floats)."""
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_action, next_logp = sample_action(self.actor, next_obs)
            sa = torch.cat([next_obs, next_action], -1)
            q_next = torch.min(self.targets[0](sa), self.targets[1](sa)).squeeze(-1) - alpha * next_logp
            target = reward + self.gamma * (1.0 - terminated) * q_next
        sa = torch.cat([obs, action], -1)
        q_loss = (self.qs[0](sa).squeeze(-1) - target).pow(2).mean()
        q_loss = q_loss + (self.qs[1](sa).squeeze(-1) - target).pow(2).mean()
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        nn.utils.clip_grad_norm_(self.q_params, 10.0)
        self.q_opt.step()

        new_action, logp = sample_action(self.actor, obs)
        sa = torch.cat([obs, new_action], -1)
        actor_loss = (alpha * logp - torch.min(self.qs[0](sa), self.qs[1](sa)).squeeze(-1)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=self.actor_params)  # no weight grads for the critics
        nn.utils.clip_grad_norm_(self.actor_params, 10.0)
        self.actor_opt.step()

        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy).mean())
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.target_params, self.q_params, self.tau)


class DistractedDMC:
    """``suite.load(domain, task)`` with the flat observation ``(x_rel, x_con, x_unc)`` (float32)."""

    def __init__(self, domain: str, task: str, seed: int) -> None:
        self.env = suite.load(domain, task, task_kwargs={"random": seed})
        spec = self.env.action_spec()
        assert np.all(spec.minimum == -1) and np.all(spec.maximum == 1), "expects actions in [-1, 1]"
        self.action_dim = spec.shape[0]
        self.rng = np.random.default_rng(seed)
        self.w = self.rng.uniform(0, 1 / self.action_dim, (N_CON, self.action_dim))
        self.b, self.mu = self.rng.uniform(1, 2, N_CON), self.rng.uniform(1, 2, N_UNC)
        n_rel = sum(int(np.prod(s.shape)) for s in self.env.observation_spec().values())
        self.obs_dim = n_rel + N_CON + N_UNC

    def _obs(self, time_step: dm_env.TimeStep, x_con: np.ndarray) -> np.ndarray:
        x_unc = self.rng.uniform(self.mu - 1, self.mu + 1)
        parts = [np.ravel(v) for v in time_step.observation.values()]
        return np.concatenate([*parts, x_con, x_unc], dtype=np.float32)

    def reset(self) -> np.ndarray:
        return self._obs(self.env.reset(), self.rng.uniform(self.b - 1, self.b + 1))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """Next observation, reward, terminated, episode over (DMC's time limit is a truncation)."""
        ts = self.env.step(action)
        last = ts.last()
        return self._obs(ts, self.w @ action + self.b), ts.reward, last and ts.discount == 0, last


def run(task: str, frames: int, learning_starts: int, seed: int = 0, threads: int = 1) -> dict:
    """Train for ``frames`` frames; returns the speeds and the returns of the finished episodes."""
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    env = DistractedDMC(*task.split("-", 1), seed)
    agent = PlainSAC(env.obs_dim, env.action_dim)

    # Replay: preallocated tensors, written through numpy views of the same memory.
    keys = ("obs", "action", "reward", "next_obs", "terminated")
    shapes = ((env.obs_dim,), (env.action_dim,), (), (env.obs_dim,), ())
    buf = {k: torch.zeros(frames, *shape) for k, shape in zip(keys, shapes, strict=True)}
    view = {k: v.numpy() for k, v in buf.items()}

    learning_starts = min(learning_starts, frames)
    obs, episode_return, returns = env.reset(), 0.0, []
    start = tick = train_start = time.perf_counter()
    for step in range(frames):
        if step == learning_starts:
            train_start = time.perf_counter()
        if step < learning_starts:
            action = env.rng.uniform(-1, 1, env.action_dim).astype(np.float32)
        else:
            with torch.inference_mode():
                action = sample_action(agent.actor, torch.from_numpy(obs))[0].numpy()
        next_obs, reward, terminated, episode_over = env.step(action)
        view["obs"][step], view["action"][step], view["reward"][step] = obs, action, reward
        view["next_obs"][step], view["terminated"][step] = next_obs, terminated
        episode_return += reward
        obs = next_obs
        if episode_over:
            returns.append(episode_return)
            obs, episode_return = env.reset(), 0.0

        if step >= learning_starts:
            idx = torch.randint(0, step + 1, (256,))
            agent.update(*(buf[k][idx] for k in keys))

        if (step + 1) % 1000 == 0:
            now = time.perf_counter()
            print(f"frame {step + 1}: {1000 / (now - tick):.1f} frames/s", file=sys.stderr, flush=True)
            tick = now
    end = time.perf_counter()
    if learning_starts == frames:
        train_start = end
    n_train = frames - learning_starts
    return {
        "task": task,
        "seed": seed,
        "threads": threads,
        "frames": frames,
        "learning_starts": learning_starts,
        "train_frames_per_s": n_train / (end - train_start) if n_train else None,
        "warmup_frames_per_s": learning_starts / (train_start - start) if learning_starts else None,
        "episode_returns": [round(float(r), 3) for r in returns],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cheetah-run", help="<domain>-<task>, as in conf/task/*.yaml")
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = parser.parse_args()
    print(json.dumps(run(args.task, args.frames, args.learning_starts, args.seed, args.threads)))


if __name__ == "__main__":
    main()
