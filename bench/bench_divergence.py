"""What a seed that stops alone costs: the update with the per-seed divergence guard (per-seed
gradient norms, the in-graph masking, the hold) and TD3's per-seed smoothing noise, against the
same update as it was before them (no guard; TD3's smoothing drawn by ``TD3Loss`` from the global
generator), interleaved in one process.

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_divergence.py [--ks 1 8] [--repeats 9]

The "before" agent is the same agent with the guard replaced by a no-op, its per-seed norms not
computed where clipping does not compute them anyway (TD3's default ``max_grad_norm: null``), and
for TD3 ``policy_noise`` handed back to TorchRL; its numbers are the old code's work. Medians of
the rates and of the per-repeat ratios (this machine drifts 10-20 % between minutes).
"""

from __future__ import annotations

import argparse
from contextlib import contextmanager

import torch
from common import agent_and_batches, cpu_model, interleaved, update_rate

from absmask_rl.algos import agent as agent_module


class NoGuard:
    """The agent without the divergence guard: nothing checked, zeroed or held."""

    def __init__(self, health) -> None:
        self.alive, self.diverged = health.alive, health.diverged

    def guard(self, *_) -> None:
        pass

    def hold(self) -> None:
        pass

    def seed_state(self, k: int) -> None:
        return None


@contextmanager
def without_norms():
    """The per-seed norms the guard reads, not computed where nothing is clipped (clipping still
    computes its own): ``step_optimizers`` looks ``clip_grad_norm_per_seed`` up in its module."""
    clip = agent_module.clip_grad_norm_per_seed

    def clip_only(params, dims, max_norm=None):
        return torch.zeros(1) if max_norm is None else clip(params, dims, max_norm)

    agent_module.clip_grad_norm_per_seed = clip_only
    try:
        yield
    finally:
        agent_module.clip_grad_norm_per_seed = clip


def before(agent, algo: str):
    agent.health = NoGuard(agent.health)
    if algo == "td3":  # TorchRL's own draw from the global generator, as before
        agent.loss.policy_noise, agent.smoothing.sigma = agent.smoothing.sigma, 0.0
    return agent


def rate(agent, batches, old: bool) -> float:
    if old:
        with without_norms():
            return update_rate(agent, batches)
    return update_rate(agent, batches)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "td3"])
    parser.add_argument("--ks", nargs="+", type=int, default=[1, 8])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--updates", type=int, default=10)
    args = parser.parse_args()
    threads = torch.get_num_threads()
    print(f"torch {torch.__version__}, {threads} thread(s), cheetah-run, mask=critic, 20 + 20")
    print(f"CPU: {cpu_model()}, torch CPU capability {torch.backends.cpu.get_cpu_capability()}")
    print("| algo | K | before ms/update | now ms/update | now / before (time) |")
    print("| --- | --- | --- | --- | --- |")
    for algo in args.algos:
        for k in args.ks:
            now, sample = agent_and_batches(algo, "critic", "cheetah-run", n_seeds=k)
            old, _ = agent_and_batches(algo, "critic", "cheetah-run", n_seeds=k)
            old = before(old, algo)
            batches = [sample() for _ in range(args.updates)]
            rate(now, batches[:2], False)
            rate(old, batches[:2], True)
            a, b, ratio = interleaved(
                lambda x=old, d=batches: rate(x, d, True),
                lambda x=now, d=batches: rate(x, d, False),
                args.repeats,
            )
            print(f"| {algo} | {k} | {1e3 / a:.2f} | {1e3 / b:.2f} | {ratio:.3f} |", flush=True)


if __name__ == "__main__":
    main()
