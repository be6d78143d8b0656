"""Overhead of the lockstep batch env over raw stepping of the same N envs, on either backend
(goals: DMC <= 1.5x raw, ideally ~1.3x; Gymnasium <= 1.2x).

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_lockstep.py [--task cheetah-run] [--envs 50]
    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_lockstep.py --task Hopper-v5 --envs 10

Prints totals over ``--steps`` batched steps, measured in interleaved chunks, and median ratios:
raw ``env.step`` of the N dm_control or ``gymnasium.make`` envs in a Python loop (a Gymnasium env
is reset when its episode ends, as the batch env restarts it); the batch env through TorchRL's
``env.step(td)`` + ``step_mdp``; its ``_step`` alone (our loop without EnvBase's bookkeeping);
the ratios to raw and the fixed per-batched-step overhead. ``--serial`` adds TorchRL's
``SerialEnv`` of N ``DMControlEnv`` (DMC only; the pipeline the batch env replaces; slow, run
with fewer ``--steps``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
from dm_control import suite
from torchrl.envs import DMControlEnv, SerialEnv
from torchrl.envs.utils import step_mdp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from absmask_rl.envs.lockstep import (
    DMCBatch,  # noqa: E402
    GymBatch,  # noqa: E402
)


class Raw:
    """N dm_control envs stepped in a plain Python loop: the physics-only reference."""

    def __init__(self, envs: list) -> None:
        self.envs = envs
        for env in envs:  # twice, as DMCBatch (construction, then reset()): the same trajectories
            env.reset()
            env.reset()

    def __call__(self, actions: np.ndarray) -> float:
        envs = self.envs
        start = time.perf_counter()
        for step_actions in actions:
            for env, action in zip(envs, step_actions, strict=True):
                env.step(action)
        return time.perf_counter() - start


class RawGym:
    """N ``gymnasium.make`` envs (as the batch env makes them) stepped in a plain Python loop."""

    def __init__(self, env_id: str, seeds: list[int]) -> None:
        import gymnasium

        self.envs = [gymnasium.make(env_id, disable_env_checker=True) for _ in seeds]
        for env, s in zip(self.envs, seeds, strict=True):
            env.reset(seed=s)

    def __call__(self, actions: np.ndarray) -> float:
        envs = self.envs
        start = time.perf_counter()
        for step_actions in actions:
            for env, action in zip(envs, step_actions, strict=True):
                _, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    env.reset()
        return time.perf_counter() - start


class Full:
    """A batched env through TorchRL's public path: ``env.step(td)`` then ``step_mdp``."""

    def __init__(self, env) -> None:
        self.env = env
        self.td = env.reset()

    def __call__(self, actions: torch.Tensor) -> float:
        env, td = self.env, self.td
        start = time.perf_counter()
        for action in actions:
            td.set("action", action)
            td = step_mdp(env.step(td))
        elapsed = time.perf_counter() - start
        self.td = td
        return elapsed


class Inner:
    """The batch env's ``_step`` alone: our loop without EnvBase's per-call bookkeeping."""

    def __init__(self, env) -> None:
        self.env = env
        self.td = env.reset()

    def __call__(self, actions: torch.Tensor) -> float:
        env, td = self.env, self.td
        start = time.perf_counter()
        for action in actions:
            td.set("action", action)
            env._step(td)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--envs", type=int, default=50)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--chunk", type=int, default=50, help="steps per interleaved measurement")
    parser.add_argument("--serial", action="store_true", help="also time SerialEnv of DMControlEnv")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(args.envs))
    gym = "-v" in args.task
    if gym:
        raw = RawGym(args.task, seeds)
        full_env, inner_env = GymBatch(args.task, seeds), GymBatch(args.task, seeds)
    else:
        domain, task = args.task.split("-", 1)
        raw = Raw([suite.load(domain, task, task_kwargs={"random": np.random.RandomState(s)}) for s in seeds])
        full_env, inner_env = DMCBatch(domain, task, seeds), DMCBatch(domain, task, seeds)
    full, inner = Full(full_env), Inner(inner_env)
    actions = full_env.action_spec.rand((args.steps,))  # [steps, N, A]
    np_actions = actions.double().numpy()
    runs = {"raw": (raw, np_actions), "full": (full, actions), "inner": (inner, actions)}
    if args.serial and not gym:

        def make() -> DMControlEnv:
            return DMControlEnv(domain, task)

        serial = SerialEnv(args.envs, make)
        serial.set_seed(0)
        runs["serial"] = (Full(serial), actions.double())

    # Interleaved chunks (the machine may be shared): per-chunk ratios to raw, medians reported.
    times: dict[str, list[float]] = {name: [] for name in runs}
    for begin in range(0, args.steps, args.chunk):
        for name, (run, acts) in runs.items():
            times[name].append(run(acts[begin : begin + args.chunk]))
    raw_t = times["raw"]
    us = 1e6 / args.steps
    print(f"{args.task}, N={args.envs}, {args.steps} batched steps in chunks of {args.chunk}")
    labels = {
        "raw": f"raw {'gymnasium' if gym else 'dm_control'} env.step loop",
        "full": f"{type(full_env).__name__} env.step + step_mdp",
        "inner": f"{type(full_env).__name__}._step alone",
        "serial": "SerialEnv(DMControlEnv) step+step_mdp",
    }
    for name, t in times.items():
        total = sum(t)
        print(
            f"{labels[name]:40s}: {total:7.3f} s ({total * us:8.1f} us/batched step), "
            f"median chunk ratio to raw {median_of(t, raw_t, lambda x, y: x / y):.3f}"
        )
    fixed = median_of(times["full"], times["inner"], lambda x, y: x - y) / args.chunk
    loop = median_of(times["inner"], raw_t, lambda x, y: x - y) / args.chunk / args.envs
    print(f"EnvBase.step + step_mdp overhead (median): {fixed * 1e6:.1f} us per batched step")
    print(
        f"{type(full_env).__name__}._step's overhead over raw (median): {loop * 1e6:.2f} us per sub-env step"
    )


def median_of(a: list[float], b: list[float], op) -> float:
    return statistics.median(op(x, y) for x, y in zip(a, b, strict=True))


if __name__ == "__main__":
    main()
