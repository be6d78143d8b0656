"""Env step cost of every distractor family relative to ``paper`` (goal: within 1.1x, but for
``noisy_tv``, which pays a second physics step).

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_distractor_families.py [--envs 1 10]

For each family and sub-env count (1: a training env of one seed; 10: an evaluation env's
episodes), the same ``make_env`` the trainer builds (20 + 20 distractors) is stepped with random
actions through TorchRL's ``env.step`` + ``step_mdp``, in interleaved rounds (paper, then each
family, repeated ``--rounds`` times), and the median seconds per batched step are compared with
``paper``'s of the same round. ``none`` (no distractors) is listed as the floor.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torchrl.envs.utils import step_mdp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from absmask_rl.envs.distractors.family import DistractorFamily  # noqa: E402
from absmask_rl.envs.env import make_env  # noqa: E402
from absmask_rl.envs.tasks import TaskSpec  # noqa: E402
from absmask_rl.run.seeding import derive_seeds  # noqa: E402

CONF = Path(__file__).resolve().parents[1] / "conf"
FAMILIES = ["none", "paper"] + sorted(
    p.stem for p in (CONF / "distractors").glob("*.yaml") if p.stem not in ("none", "paper")
)


def preset(name: str) -> tuple[DistractorFamily, int, int]:
    d = OmegaConf.load(CONF / "distractors" / f"{name}.yaml")
    for parent in [p for p in d.pop("defaults", []) if p != "_self_"]:
        d = OmegaConf.merge(OmegaConf.load(CONF / "distractors" / f"{parent}.yaml"), d)
    d = OmegaConf.to_container(d)
    return DistractorFamily.from_config(d), d["n_controllable"], d["n_uncontrollable"]


def build(name: str, task: TaskSpec, envs: int):
    family, n_con, n_unc = preset(name)
    s = derive_seeds(0)
    return make_env(
        task,
        n_con,
        n_unc,
        [s.train_env],
        [s.generator("train_distractors")],
        [s.generator("train_noise")],
        family,
        envs_per_seed=envs,
        world_generators=[s.generator("world")],
    )


def seconds_per_step(env, steps: int) -> float:
    td = env.reset()
    actions = [env.action_spec.rand() for _ in range(steps)]
    start = time.perf_counter()
    for a in actions:
        td = step_mdp(env.step(td.set("action", a)))
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 10])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    domain, task_name = args.task.split("-", 1)
    task = TaskSpec(domain, task_name, 20.0 if args.task == "cheetah-run" else 1.0)
    torch.set_num_threads(1)
    print(f"task {args.task}, {args.steps} steps x {args.rounds} rounds, torch threads 1")
    print(f"{'family':<18}" + "".join(f"{f'{n} env(s): us/step':>22}{'x paper':>9}" for n in args.envs))
    results: dict[tuple[str, int], list[float]] = {}
    for n in args.envs:
        envs = {name: build(name, task, n) for name in FAMILIES}
        for env in envs.values():
            seconds_per_step(env, 20)  # warm-up
        for _ in range(args.rounds):
            for name, env in envs.items():
                results.setdefault((name, n), []).append(seconds_per_step(env, args.steps))
    for name in FAMILIES:
        row = f"{name:<18}"
        for n in args.envs:
            ratios = [a / b for a, b in zip(results[(name, n)], results[("paper", n)], strict=True)]
            row += f"{statistics.median(results[(name, n)]) * 1e6:>22.0f}{statistics.median(ratios):>9.2f}"
        print(row)


if __name__ == "__main__":
    main()
