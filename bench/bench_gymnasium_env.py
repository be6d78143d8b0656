"""Steps per second of ``absmask_rl/Distracted-v0`` (the Gymnasium env) against raw dm_control and
against the stack's own env for one seed (goal: the Gymnasium env within 1.3x of raw per step).

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_gymnasium_env.py [--task cheetah-run]
        [--distractors paper] [--n 20 20] [--steps 3000]

Four single envs, stepped with the same pre-drawn uniform random actions in interleaved chunks
(the machine may be shared), each reset when its episode ends: raw ``suite.load`` ``env.step``
(``gymnasium.make`` for a Gymnasium id) seeded as the Gymnasium env seeds its task (the same
trajectory, so the same physics cost), the Gymnasium env through ``gymnasium.make`` (its default
wrappers included) and its ``unwrapped`` env, and the stack's ``make_env`` with one sub-env (a
training run's env, :func:`absmask_rl.run.train.build_envs`' arguments) through TorchRL's
``env.step`` + ``step_mdp``. Prints the total and median-chunk rates, their ratios to raw, and
the CPU (``lscpu``'s model name, ``torch.backends.cpu.get_cpu_capability()``).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium
import numpy as np
import torch
from dm_control import suite
from torchrl.envs.utils import step_mdp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import absmask_rl  # noqa: E402
from absmask_rl.envs.distractors.family import distractor_family  # noqa: E402
from absmask_rl.envs.env import make_env  # noqa: E402
from absmask_rl.envs.tasks import task_spec  # noqa: E402
from absmask_rl.run.seeding import derive_seeds  # noqa: E402

Stepper = Callable[[np.ndarray], float]


def cpu_name() -> str:
    """``lscpu``'s model name (``/proc/cpuinfo``'s where lscpu is missing)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def gymnasium_stepper(env: gymnasium.Env, seed: int | None) -> Stepper:
    env.reset(seed=seed)

    def run(actions: np.ndarray) -> float:
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return time.perf_counter() - start

    return run


def dm_control_stepper(domain: str, task: str, seed: int) -> Stepper:
    """Seeded and reset as the Gymnasium env's task for ``reset(seed=seed)`` (its construction
    reset, then the first episode's), so both step the same trajectory: the same physics cost.
    dm_control restarts an episode itself when stepped after its end."""
    env = suite.load(
        domain, task, task_kwargs={"random": np.random.RandomState(derive_seeds(seed).train_env)}
    )
    env.reset()
    env.reset()

    def run(actions: np.ndarray) -> float:
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        return time.perf_counter() - start

    return run


def stack_stepper(task: str, distractors: str, n: tuple[int, int], seed: int) -> Stepper:
    """The stack's env of one training seed; its ended episodes reset as a collector resets them."""
    family, _, _ = distractor_family(distractors, {})
    s = derive_seeds(seed)
    env = make_env(
        task_spec(task),
        *n,
        [s.train_env],
        [s.generator("train_distractors")],
        [s.generator("train_noise")],
        family,
        world_generators=[s.generator("world")],
    )
    state = {"td": env.reset()}

    def run(actions: np.ndarray) -> float:
        td = state["td"]
        start = time.perf_counter()
        for a in torch.from_numpy(actions).unsqueeze(1):
            td.set("action", a)
            td = step_mdp(env.step(td))
            if td["done"].any():
                td = env.reset()
        state["td"] = td
        return time.perf_counter() - start

    return run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--distractors", default="paper")
    parser.add_argument("--n", type=int, nargs=2, default=(20, 20), metavar=("N_CON", "N_UNC"))
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--chunk", type=int, default=250, help="steps per interleaved measurement")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    gymnasium.register_envs(absmask_rl)
    kwargs = {"task": args.task, "distractors": args.distractors}
    kwargs.update(n_controllable=args.n[0], n_uncontrollable=args.n[1])
    env = gymnasium.make("absmask_rl/Distracted-v0", **kwargs)
    spec = env.unwrapped.task_spec
    if spec.backend == "dmc":
        raw_name, raw = "raw dm_control suite.load", dm_control_stepper(spec.domain, spec.task, args.seed)
    else:
        raw_name = "raw gymnasium.make"
        raw_env = gymnasium.make(spec.id, disable_env_checker=True)
        raw_env.reset(seed=derive_seeds(args.seed).train_env)  # as the Gymnasium env's task is reset
        raw = gymnasium_stepper(raw_env, None)
    runs = {
        raw_name: raw,
        "Distracted-v0 via gymnasium.make": gymnasium_stepper(env, args.seed),
        "Distracted-v0 .unwrapped": gymnasium_stepper(
            gymnasium.make("absmask_rl/Distracted-v0", **kwargs).unwrapped, args.seed
        ),
        "stack make_env, 1 sub-env (TorchRL)": stack_stepper(
            args.task, args.distractors, tuple(args.n), args.seed
        ),
    }
    space = env.action_space
    actions = np.random.default_rng(args.seed).uniform(space.low, space.high, (args.steps, *space.shape))
    actions = actions.astype(np.float32)
    times: dict[str, list[float]] = {name: [] for name in runs}
    for begin in range(0, args.steps, args.chunk):
        for name, run in runs.items():
            times[name].append(run(actions[begin : begin + args.chunk]))

    print(f"CPU: {cpu_name()}, torch CPU capability {torch.backends.cpu.get_cpu_capability()}")
    print(
        f"{args.task}, distractors={args.distractors} ({args.n[0]} + {args.n[1]}), {args.steps} steps "
        f"in chunks of {args.chunk}"
    )
    print(f"{'env':38s} {'steps/s':>9s} {'us/step':>8s} {'x raw (median chunk)':>21s}")
    raw_t = times[raw_name]
    for name, t in times.items():
        rate = args.steps / sum(t)
        ratio = statistics.median(x / y for x, y in zip(t, raw_t, strict=True))
        print(f"{name:38s} {rate:9.0f} {1e6 / rate:8.1f} {ratio:21.2f}")


if __name__ == "__main__":
    main()
