"""Speed of the SAC stack, as ratios measured in one process (issue: foundation, "Performance").

    OMP_PROC_BIND=true OMP_PLACES=cores python bench/bench_sac.py [--task cheetah-run] [--repeats 5]

Prints, each as the median of ``--repeats`` interleaved A/B measurements:
1. env steps/s with ``distractors=paper`` vs ``none`` (goal >= 0.95);
2. SAC updates/s with ``mask=critic`` vs ``none`` (goal >= 0.97);
3. our SAC update (TorchRL ``SACLoss``) vs a plain-PyTorch SAC update of the same networks and batch
   written below (goal >= 0.9);
4. end-to-end training frames/s (collector + replay + one update per frame).
Pin the process (see above): unpinned 2-thread torch can be many times slower on a busy machine.
"""

from __future__ import annotations

import argparse
import copy

import torch
from common import agent_and_batches, build_env, compose_config, end_to_end, interleaved, task_spec, timed
from torch import nn
from torchrl.modules import MLP


def env_rate(env, steps: int):
    """A measurement: env steps/s with a fixed action, through TorchRL's step_and_maybe_reset."""
    td = env.reset()
    action = env.action_spec.rand()

    def step() -> None:
        nonlocal td
        td["action"] = action
        td = env.step_and_maybe_reset(td)[1]

    return lambda: timed(step, steps)


class PlainSAC:
    """The same SAC update in plain PyTorch (twin critics, targets, auto-entropy, clipping, Adam)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int]) -> None:
        self.actor = MLP(
            in_features=obs_dim, out_features=2 * action_dim, num_cells=hidden, activation_class=nn.ReLU
        )
        self.qs = nn.ModuleList(
            MLP(in_features=obs_dim + action_dim, out_features=1, num_cells=hidden, activation_class=nn.ReLU)
            for _ in range(2)
        )
        self.targets = copy.deepcopy(self.qs)
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.target_entropy = -float(action_dim)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.q_opt = torch.optim.Adam(self.qs.parameters(), lr=1e-3)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=1e-3)

    def policy(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw_scale = self.actor(obs).chunk(2, -1)
        scale = nn.functional.softplus(raw_scale) + 1e-4
        dist = torch.distributions.Normal(loc, scale)
        u = dist.rsample()
        action = torch.tanh(u)
        log_prob = (dist.log_prob(u) - torch.log1p(-action.pow(2) + 1e-6)).sum(-1)
        return action, log_prob

    def update(self, batch) -> None:
        obs, action = batch["observation"], batch["action"]
        nxt = batch["next"]
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            next_action, next_logp = self.policy(nxt["observation"])
            sa = torch.cat([nxt["observation"], next_action], -1)
            q_next = torch.min(self.targets[0](sa), self.targets[1](sa)).squeeze(-1) - alpha * next_logp
            target = nxt["reward"].squeeze(-1) + 0.99 * (~nxt["terminated"].squeeze(-1)) * q_next
        sa = torch.cat([obs, action], -1)
        q_loss = sum((q(sa).squeeze(-1) - target).pow(2).mean() for q in self.qs)
        self.q_opt.zero_grad()
        q_loss.backward()
        nn.utils.clip_grad_norm_(self.qs.parameters(), 10.0)
        self.q_opt.step()
        new_action, logp = self.policy(obs)
        sa = torch.cat([obs, new_action], -1)
        q_pi = torch.min(self.qs[0](sa), self.qs[1](sa)).squeeze(-1)
        actor_loss = (alpha * logp - q_pi).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), 10.0)
        self.actor_opt.step()
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(list(self.targets.parameters()), list(self.qs.parameters()), 0.005)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=2000, help="env steps per measurement")
    parser.add_argument("--updates", type=int, default=100, help="SAC updates per measurement")
    parser.add_argument("--e2e-frames", type=int, default=2000, help="training frames after learning starts")
    args = parser.parse_args()
    task = task_spec(compose_config([f"task={args.task}"]))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, task {args.task}")

    with_d, without_d = build_env(task, 20), build_env(task, 0)
    a, b, r = interleaved(env_rate(with_d, args.steps), env_rate(without_d, args.steps), args.repeats)
    print(f"env steps/s: distractors=paper {a:.0f}, none {b:.0f}, ratio {r:.3f} (goal >= 0.95)")

    masked, sample = agent_and_batches("sac", "critic", args.task)
    plain, _ = agent_and_batches("sac", "none", args.task)
    a, b, r = interleaved(
        lambda: timed(lambda: masked.update(sample()), args.updates),
        lambda: timed(lambda: plain.update(sample()), args.updates),
        args.repeats,
    )
    print(f"SAC updates/s: mask=critic {a:.1f}, none {b:.1f}, ratio {r:.3f} (goal >= 0.97)")

    obs_dim = sample()["observation"].shape[-1]
    reference = PlainSAC(obs_dim, plain.policy.spec["action"].shape[-1], [256, 256])
    a, b, r = interleaved(
        lambda: timed(lambda: plain.update(sample()), args.updates),
        lambda: timed(lambda: reference.update(sample()), args.updates),
        args.repeats,
    )
    print(f"SAC updates/s: ours (SACLoss) {a:.1f}, plain PyTorch {b:.1f}, ratio {r:.3f} (goal >= 0.9)")

    fps = end_to_end("sac", args.task, args.e2e_frames)
    print(
        f"end-to-end training: {fps:.1f} frames/s "
        f"({args.e2e_frames} frames with one update each after 1000 random ones, mask=critic)"
    )


if __name__ == "__main__":
    main()
