"""What a job will hold in memory, estimated from its config before anything is built, so that a
``batch_seeds`` (or an evaluation) too large for this machine is refused in one line instead of
building for minutes while memory climbs.

Per seed: its sub-envs (one training env, ``eval.episodes`` evaluation envs), each about
:data:`ENV_BYTES` (measured: 12.6 MB per dm_control env on cheetah-run and humanoid-run alike,
mostly MuJoCo's ``mjData`` arena) and its distractor inputs'
:func:`~absmask_rl.envs.distractors.family.distractor_bytes` (the estimate that refuses a distractor
count too large for one env on its own), plus its networks with their gradients, target copies
and Adam moments (a few MB at the paper's sizes). The replay buffer is memory-mapped on disk
(TorchRL's ``LazyMemmapStorage``) and counts here only through the page cache, which the kernel
gives back, so it is left out. No torch: this runs before torch is imported."""

from __future__ import annotations

from absmask_rl.envs.distractors.family import available_bytes, distractor_bytes

ENV_BYTES = 13_000_000  # one dm_control sub-env (12.6 MB measured, the paper's 40 distractors with it)
TASK_INPUTS = 100  # an upper bound of a task's own inputs (the obs size is known only once built)
ACTIONS = 21  # humanoid's, an upper bound of the action size
FLOAT = 4


def _mlp(sizes: list[int]) -> int:
    return sum(i * o + o for i, o in zip(sizes[:-1], sizes[1:], strict=True))


def _envs(cfg) -> int:
    """A seed's sub-envs: its training env and its evaluation env's."""
    return 1 + (int(cfg.eval.episodes) if cfg.eval.source == "eval_env" else 0)


def estimate(cfg) -> tuple[int, int]:
    """``(bytes per seed, bytes of the job)`` for the job ``cfg`` describes."""
    d, a = cfg.distractors, cfg.algo
    envs = _envs(cfg)
    counts = int(d.n_controllable), int(d.n_uncontrollable)
    obs = TASK_INPUTS + sum(counts)
    hidden = [int(h) for h in a.hidden_sizes]
    actor = _mlp([obs, *hidden, 2 * ACTIONS])
    critic = _mlp([obs + ACTIONS, *hidden, 1]) * int(a.get("num_q_nets", 1))
    networks = FLOAT * (4 * actor + 5 * critic)  # weights, gradients, two Adam moments; targets
    per_seed = envs * (ENV_BYTES + distractor_bytes(*counts)) + networks
    return per_seed, per_seed * int(cfg.batch_seeds)


def too_large(cfg) -> str | None:
    """The one line that refuses a job larger than this machine's available memory, or ``None``."""
    available = available_bytes()
    per_seed, total = estimate(cfg)
    if available is None or total <= available:
        return None
    k = int(cfg.batch_seeds)
    fits = max(1, available // per_seed)
    return (
        f"batch_seeds={k} needs about {total / 1e9:.1f} GB ({per_seed / 1e6:.0f} MB per seed: "
        f"{_envs(cfg)} env{'s' if _envs(cfg) > 1 else ''} and its networks), "
        f"this machine has {available / 1e9:.1f} GB available: at most batch_seeds={fits} here "
        "(sweep over seed= for more)"
    )
