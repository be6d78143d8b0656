"""Speed of the SAC stack, as ratios measured in one process (issue: foundation, "Performance").

    OMP_PROC_BIND=true OMP_PLACES=cores python bench/bench_sac.py [--task cheetah-run] [--repeats 5]

Prints, each as the median of ``--repeats`` interleaved A/B measurements:
1. env steps/s with ``distractors=paper`` vs ``none`` (goal >= 0.95);
2. SAC updates/s with ``mask=critic`` vs ``none`` (goal >= 0.97);
3. our SAC update (TorchRL ``SACLoss``) vs the plain-PyTorch SAC update of ``bench/plain_sac.py``
   (same networks and batch; goal >= 0.9);
4. end-to-end training frames/s (collector + replay + one update per frame).
Pin the process (see above): unpinned 2-thread torch can be many times slower on a busy machine.
"""

from __future__ import annotations

import argparse

import torch
from common import agent_and_batches, build_env, compose_config, end_to_end, interleaved, task_spec, timed
from plain_sac import PlainSAC


def env_rate(env, steps: int):
    """A measurement: env steps/s with a fixed action, through TorchRL's step_and_maybe_reset."""
    td = env.reset()
    action = env.action_spec.rand()

    def step() -> None:
        nonlocal td
        td["action"] = action
        td = env.step_and_maybe_reset(td)[1]

    return lambda: timed(step, steps)


def plain_batch(batch) -> tuple[torch.Tensor, ...]:
    """A TorchRL replay batch of one seed (``[1, B]``) as ``PlainSAC.update``'s tensors."""
    batch = batch[0]
    nxt = batch["next"]
    reward, terminated = nxt["reward"].squeeze(-1), nxt["terminated"].squeeze(-1).float()
    return batch["observation"], batch["action"], reward, nxt["observation"], terminated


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
    reference = PlainSAC(obs_dim, plain.policy.low.shape[-1])
    a, b, r = interleaved(
        lambda: timed(lambda: plain.update(sample()), args.updates),
        lambda: timed(lambda: reference.update(*plain_batch(sample())), args.updates),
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
