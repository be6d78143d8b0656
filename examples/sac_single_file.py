"""SAC in one file (in the spirit of CleanRL) on ``absmask_rl/Distracted-v0``, with the input mask.

Plain PyTorch, Gymnasium and NumPy: none of the project's agents. Only the mask comes from the
project: ``alpha = sigmoid(phi)``, ``phi = 0`` at the start, and :func:`absmask_rl.modules.routing.
routed` puts ``alpha * s`` in front of the network whose loss trains it and ``alpha.detach() * s``
in front of the other (the paper's Eq. 2). ``--mask none`` is the full agent (every input as it
is). At the end the gate AUROC says how well the gates rank the task's own inputs above the
distractors: ``P(alpha_relevant > alpha_distractor)``, 0.5 for gates that know nothing.

    python examples/sac_single_file.py --task cartpole-balance --mask critic --total-frames 20000
"""

from __future__ import annotations

import argparse
import sys
import time
from contextlib import nullcontext

import gymnasium
import numpy as np
import torch
import torch.nn.functional as F
from scipy.stats import mannwhitneyu
from torch import nn

import absmask_rl
from absmask_rl.envs import configure
from absmask_rl.modules.mask import InputMask
from absmask_rl.modules.routing import routed

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="cartpole-balance", help="a dm_control <domain>-<task> or Gymnasium id")
    p.add_argument("--distractors", default="paper", help="a distractor family (conf/distractors/)")
    p.add_argument("--n-controllable", type=int, default=20)
    p.add_argument("--n-uncontrollable", type=int, default=20)
    p.add_argument("--mask", default="critic", choices=["none", "critic", "actor", "separate"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--total-frames", type=int, default=50_000)
    p.add_argument("--learning-starts", type=int, default=1000, help="random actions first (at most half)")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--tau", type=float, default=0.005)
    return p.parse_args()


class SoftQ(nn.Module):
    """``Q(view(s), a)``: the view is the critic's masked input (or the identity)."""

    def __init__(self, view: nn.Module, n_obs: int, n_act: int, hidden: int) -> None:
        super().__init__()
        self.view = view
        self.net = nn.Sequential(
            nn.Linear(n_obs + n_act, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([self.view(s), a], -1))


class Actor(nn.Module):
    """A tanh-squashed Gaussian policy on ``view(s)``, rescaled to the action bounds."""

    def __init__(self, view: nn.Module, n_obs: int, space: gymnasium.spaces.Box, hidden: int) -> None:
        super().__init__()
        self.view = view
        n_act = space.shape[0]
        self.trunk = nn.Sequential(nn.Linear(n_obs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.mean, self.log_std = nn.Linear(hidden, n_act), nn.Linear(hidden, n_act)
        self.register_buffer("scale", torch.tensor((space.high - space.low) / 2.0, dtype=torch.float32))
        self.register_buffer("bias", torch.tensor((space.high + space.low) / 2.0, dtype=torch.float32))

    def forward(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """A sampled action, its log-probability and the deterministic (mean) action."""
        h = self.trunk(self.view(s))
        mean = self.mean(h)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(self.log_std(h)) + 1)
        normal = torch.distributions.Normal(mean, log_std.exp())
        u = normal.rsample()
        y = torch.tanh(u)
        log_prob = normal.log_prob(u) - torch.log(self.scale * (1 - y.pow(2)) + 1e-6)
        return (
            y * self.scale + self.bias,
            log_prob.sum(-1, keepdim=True),
            torch.tanh(mean) * self.scale + self.bias,
        )


class Replay:
    """A fixed-size ring of transitions in NumPy."""

    def __init__(self, size: int, n_obs: int, n_act: int) -> None:
        self.s, self.s2 = np.zeros((size, n_obs), np.float32), np.zeros((size, n_obs), np.float32)
        self.a, self.r = np.zeros((size, n_act), np.float32), np.zeros((size, 1), np.float32)
        self.term = np.zeros((size, 1), np.float32)
        self.size, self.i, self.full = size, 0, False

    def add(self, s, a, r, s2, terminated) -> None:
        self.s[self.i], self.a[self.i], self.r[self.i], self.s2[self.i], self.term[self.i] = (
            s,
            a,
            r,
            s2,
            terminated,
        )
        self.i = (self.i + 1) % self.size
        self.full = self.full or self.i == 0

    def sample(self, n: int, rng: np.random.Generator) -> list[torch.Tensor]:
        idx = rng.integers(0, self.size if self.full else self.i, n)
        return [torch.from_numpy(x[idx]) for x in (self.s, self.a, self.r, self.s2, self.term)]


def gate_auroc(alpha: np.ndarray, relevant: np.ndarray) -> float:
    """``P(alpha_relevant > alpha_distractor)`` (ties count half): the Mann-Whitney ``U`` of the
    relevant gates over ``n_relevant * n_distractors``, the area under the ROC curve."""
    if relevant.all() or not relevant.any():  # a projection mixes every input: none is relevant
        return float("nan")
    u = mannwhitneyu(alpha[relevant], alpha[~relevant]).statistic
    return float(u / (relevant.sum() * (~relevant).sum()))


def main() -> None:
    args = parse_args()
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    configure()  # as run.py does: a headless MuJoCo renderer without a display, before dm_control loads
    gymnasium.register_envs(absmask_rl)
    try:
        env = gymnasium.make(
            "absmask_rl/Distracted-v0",
            task=args.task,
            distractors=args.distractors,
            n_controllable=args.n_controllable,
            n_uncontrollable=args.n_uncontrollable,
        )
    except ValueError as e:  # a bad --task, --distractors or count: the env's own one line
        sys.exit(f"error: {e}")
    env.action_space.seed(args.seed)
    n_obs, n_act = env.observation_space.shape[0], env.action_space.shape[0]

    names = {"none": [], "separate": ["actor", "critic"]}.get(args.mask, [args.mask])
    masks = {name: InputMask(n_obs) for name in names}  # phi = 0: every gate at 0.5
    r = routed(tuple(masks.values()) if len(masks) > 1 else masks[args.mask], args.mask) if masks else None
    actor_view, critic_view = r if r else (nn.Identity(), nn.Identity())
    actor = Actor(actor_view, n_obs, env.action_space, args.hidden)
    qs = [SoftQ(critic_view, n_obs, n_act, args.hidden) for _ in range(2)]
    targets = [SoftQ(critic_view, n_obs, n_act, args.hidden) for _ in range(2)]  # the live mask too
    for q, t in zip(qs, targets, strict=True):
        t.load_state_dict(q.state_dict())
    q_params = [p for q in qs for p in q.parameters()] + (r.parameters("critic") if r else [])
    q_opt = torch.optim.Adam(q_params, lr=args.lr)
    pi_opt = torch.optim.Adam([*actor.parameters(), *(r.parameters("actor") if r else [])], lr=args.lr)
    target_entropy = -float(n_act)
    log_ent = torch.zeros(1, requires_grad=True)
    ent_opt = torch.optim.Adam([log_ent], lr=args.lr)

    replay = Replay(args.total_frames, n_obs, n_act)
    learning_starts = min(args.learning_starts, args.total_frames // 2)
    obs, _ = env.reset(seed=args.seed)
    episode_return, start = 0.0, time.time()
    for step in range(args.total_frames):
        if step < learning_starts:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                action = actor(torch.from_numpy(obs).unsqueeze(0))[0][0].numpy()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        replay.add(obs, action, reward, next_obs, terminated)
        episode_return += reward
        obs = next_obs
        if terminated or truncated:
            print(
                f"step={step + 1} episodic_return={episode_return:.1f} ({time.time() - start:.0f} s)",
                flush=True,
            )
            obs, _ = env.reset()
            episode_return = 0.0
        if step < learning_starts:
            continue

        s, a, rew, s2, term = replay.sample(args.batch_size, rng)
        ent = log_ent.exp().detach()
        with torch.no_grad():
            a2, logp2, _ = actor(s2)
            q_next = torch.min(*(t(s2, a2) for t in targets)) - ent * logp2
            y = rew + args.gamma * (1 - term) * q_next
        q_loss = sum(F.mse_loss(q(s, a), y) for q in qs)
        q_opt.zero_grad()
        q_loss.backward()
        q_opt.step()

        with r.critic_fixed() if r else nullcontext():  # the actor loss trains no critic mask
            pi, logp, _ = actor(s)
            pi_loss = (ent * logp - torch.min(*(q(s, pi) for q in qs))).mean()
        pi_opt.zero_grad()
        pi_loss.backward()
        pi_opt.step()
        ent_loss = -(log_ent.exp() * (logp.detach() + target_entropy)).mean()
        ent_opt.zero_grad()
        ent_loss.backward()
        ent_opt.step()

        with torch.no_grad():
            for q, t in zip(qs, targets, strict=True):
                for p, tp in zip(q.parameters(), t.parameters(), strict=True):
                    tp.lerp_(p, args.tau)
    relevant = env.unwrapped.relevant_mask
    env.close()
    for name, mask in masks.items():
        alpha = mask.alpha().detach().numpy()[0]
        rel, dis, auroc = alpha[relevant].mean(), alpha[~relevant].mean(), gate_auroc(alpha, relevant)
        print(f"gates[{name}]: relevant {rel:.3f}, distractors {dis:.3f}, auroc {auroc:.3f}")


if __name__ == "__main__":
    main()
