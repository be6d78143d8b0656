"""Measurement helpers shared by the benchmark scripts: interleaved A/B timing and real agents."""

from __future__ import annotations

import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from absmask_rl.envs.env import make_env  # noqa: E402
from absmask_rl.envs.tasks import TaskSpec  # noqa: E402
from absmask_rl.loops.replay import add_steps, make_replay_buffer  # noqa: E402
from absmask_rl.run.config import register_schemas  # noqa: E402
from absmask_rl.run.seeding import derive_seeds  # noqa: E402
from absmask_rl.run.train import (  # noqa: E402
    build_agent,
    build_envs,
    build_experiment,
    build_method,
    flush_subnormals,
    run_experiment,
)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere): every
    benchmark table names its machine, the development machines differ from day to day."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def compose_config(overrides: list[str]) -> DictConfig:
    register_schemas()  # as run.py does: the schemas the presets start from
    flush_subnormals()  # as run.py does before it builds an agent
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        return compose(config_name="config", overrides=overrides)


def task_spec(cfg: DictConfig) -> TaskSpec:
    return TaskSpec(cfg.task.domain, cfg.task.task, cfg.task.velocity_scale)


def timed(fn: Callable[[], None], n: int) -> float:
    """Calls per second of ``fn`` over ``n`` calls (after one warm-up call)."""
    fn()
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - start)


def update_rate(agent, batches) -> float:
    """Updates per second of ``agent`` over ``batches``."""
    start = time.perf_counter()
    for b in batches:
        agent.update(b)
    return len(batches) / (time.perf_counter() - start)


def interleaved(a: Callable[[], float], b: Callable[[], float], repeats: int) -> tuple[float, float, float]:
    """Median rate of ``a``, of ``b``, and the median of the per-repeat ratios a / b."""
    ra, rb = [], []
    for _ in range(repeats):
        ra.append(a())
        rb.append(b())
    ratios = [x / y for x, y in zip(ra, rb, strict=True)]
    return statistics.median(ra), statistics.median(rb), statistics.median(ratios)


def build_env(task: TaskSpec, n_distractors: int, seed: int = 0):
    s = derive_seeds(seed)
    return make_env(
        task,
        n_distractors,
        n_distractors,
        [s.train_env],
        [s.generator("train_distractors")],
        [s.generator("train_noise")],
    )


def agent_and_batches(algo: str, mode: str, task: str, frames: int = 2000, n_seeds: int = 1, overrides=()):
    """A real agent of ``n_seeds`` seeds built as ``run.py`` builds it, and a callable giving one
    training batch (``[K, batch_size]`` for SAC and TD3)."""
    cfg = compose_config(
        [f"algo={algo}", f"mask={mode}", f"task={task}", "eval=training", "logger=none", *overrides]
    )
    seeds = [derive_seeds(s) for s in range(n_seeds)]
    torch.manual_seed(seeds[0].torch)
    env, _ = build_envs(cfg, seeds, [s.generator("eval_distractors") for s in seeds])
    masks = build_method(cfg, env.observation_spec["observation"].shape[-1], seeds)
    agent = build_agent(cfg, masks, env, seeds)
    if algo != "ppo":
        agent.policy.warmup = False
    with torch.no_grad():
        data = env.rollout(frames, agent.policy, break_when_any_done=False)
    if algo == "ppo":
        with torch.no_grad():
            data = agent.advantage(data)[0]
        size = cfg.algo.frames_per_batch // cfg.algo.num_minibatches
        return agent, lambda: data[torch.randint(0, frames, (size,))]
    replay_dir = Path(tempfile.mkdtemp()) / "replay"
    buffer = make_replay_buffer(cfg.algo, frames, [s.generator("replay") for s in seeds], replay_dir)
    add_steps(buffer, data)
    return agent, buffer.sample


def end_to_end(algo: str, task: str, frames: int, warmup: int = 1000) -> float:
    """Frames/s of a whole run with ``mask=critic`` (build, collector, replay, updates, logging):
    off-policy runs collect ``warmup`` random frames then ``frames`` frames with one update each;
    PPO collects ``frames`` frames."""
    overrides = [f"algo={algo}", "mask=critic", f"task={task}", "logger=none", "eval=training"]
    if algo == "ppo":
        overrides += [f"total_frames={frames}"]
    else:
        overrides += [f"total_frames={frames + warmup}", f"algo.learning_starts={warmup}"]
    cfg = compose_config(overrides)
    with tempfile.TemporaryDirectory() as d:
        exp = build_experiment(cfg, Path(d))
        start = time.perf_counter()
        run_experiment(exp)
        return cfg.total_frames / (time.perf_counter() - start)
