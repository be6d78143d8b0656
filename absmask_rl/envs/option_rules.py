"""The rules on the task and distractor options, for every entry that takes them: ``run.py``
(:func:`absmask_rl.run.config.validate`) and the Gymnasium env ``absmask_rl/Distracted-v0``
(:mod:`absmask_rl.interop.gymnasium_env`) call the same functions before they build anything, so
a value one refuses the other refuses too, with the same one line (``<key>=<value> is invalid:
<rule>``).

Why here, in the lowest layer: both entries sit above ``envs`` (``run`` may not be imported by it).
It imports no torch, so ``run.py`` still answers a bad value before torch's own seconds of import.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping

from absmask_rl.envs.distractor_family import DistractorFamily, structure_of

# One distractor input's bytes in one env: about 180 measured on the Gymnasium env (its label,
# parameters, state and observation slot; cartpole-balance, 10**6 inputs), plus a linear kind's row
# of W for up to 21 actions (humanoid's).
INPUT_BYTES = 300
RANGES = (("weight_low", "weight_high"), ("bias_low", "bias_high"), ("mean_low", "mean_high"))


def require(ok: bool, key: str, value: object, rule: str) -> None:
    """``ValueError`` ``"<key>=<value!r> is invalid: <rule>"`` unless ``ok``."""
    if not ok:
        raise ValueError(f"{key}={value!r} is invalid: {rule}")


def is_integer(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: object) -> bool:
    """A finite real number (not a bool): NaN and infinities make a run diverge or never end."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def available_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` (Linux), else ``None`` (not checked)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def distractor_bytes(n_controllable: int, n_uncontrollable: int) -> int:
    """About what one env's distractor inputs hold in memory."""
    return INPUT_BYTES * (n_controllable + n_uncontrollable)


def check_task_options(task: Mapping[str, object], prefix: str = "task.") -> None:
    """The episode length and velocity scale of a task config, where it has them (``prefix``: how
    the keys are named in the message, ``task.`` for ``run.py``, none for the env's keywords)."""
    if "velocity_scale" in task:
        v = task["velocity_scale"]
        require(is_number(v) and v > 0, f"{prefix}velocity_scale", v, "must be a finite number > 0")
    v = task.get("time_limit")
    require(
        v is None or is_number(v) and v > 0, f"{prefix}time_limit", v, "must be null or a finite number > 0"
    )
    v = task.get("max_episode_steps")
    require(
        v is None or is_integer(v) and v > 0,
        f"{prefix}max_episode_steps",
        v,
        "must be null or an integer > 0",
    )


def _check_memory(n_con: int, n_unc: int) -> None:
    """A count too large for this machine is refused now, not after minutes of building."""
    need, available = distractor_bytes(n_con, n_unc), available_bytes()
    if available is None or need <= available:
        return
    key, value = ("n_controllable", n_con) if n_con >= n_unc else ("n_uncontrollable", n_unc)
    require(
        False,
        f"distractors.{key}",
        value,
        f"{n_con + n_unc} distractor inputs need about {need / 1e9:.1f} GB per env ({INPUT_BYTES} bytes "
        f"each), this machine has {available / 1e9:.1f} GB available",
    )


def check_distractors(d: Mapping[str, object]) -> DistractorFamily:
    """The family a ``distractors`` config describes (``conf/distractors/`` keys, resolved), or
    ``ValueError`` on its first bad value: counts, their memory, the kinds and their options."""
    counts = [d.get(key) for key in ("n_controllable", "n_uncontrollable")]
    for key, value in zip(("n_controllable", "n_uncontrollable"), counts, strict=True):
        require(is_integer(value) and value >= 0, f"distractors.{key}", value, "must be an integer >= 0")
    n_con, n_unc = counts
    _check_memory(n_con, n_unc)
    st = structure_of(d)
    require(
        isinstance(st["projection"], bool),
        "distractors.projection",
        st["projection"],
        "must be true or false",
    )
    c = st["reward_coupling"]
    require(is_number(c), "distractors.reward_coupling", c, "must be a finite number (0: off)")
    family = DistractorFamily.from_config(d)  # the kinds exist; their options are finite numbers
    if c != 0:
        require(
            n_unc > 0,
            "distractors.reward_coupling",
            c,
            "reward coupling needs uncontrollable inputs: distractors.n_uncontrollable > 0",
        )
    _check_kind_options(family.options)
    if family.uncontrollable == "noisy_tv":
        from dm_control import suite

        tv = (str(family.options["tv_domain"]), str(family.options["tv_task"]))
        require(
            tv in suite.ALL_TASKS,
            "distractors.tv_domain/tv_task",
            "-".join(tv),
            "is not a dm_control suite task (dm_control.suite.ALL_TASKS), e.g. humanoid-run, dog-run",
        )
    return family


def _check_kind_options(options: Mapping[str, object]) -> None:
    """The rules that compare the options' values (``options`` may hold keys the kinds do not read,
    a preset's defaults: they are held to the same rules)."""
    for low, high in (*RANGES, ("theta_low", "theta_high")):
        if low in options and options.get(high) is not None:
            for key in (low, high):
                require(
                    is_number(options[key]), f"distractors.{key}", options[key], "must be a finite number"
                )
            lo, hi = options[low], options[high]
            require(lo <= hi, f"distractors.{low}", lo, f"must be <= distractors.{high}={hi}")
    for key in ("delta", "sigma", "weight_scale"):
        if key in options:
            v = options[key]
            require(is_number(v) and v >= 0, f"distractors.{key}", v, "must be a number >= 0")
    for key in ("theta_low", "theta_high"):
        if key in options:
            v = options[key]
            require(
                is_number(v) and 0 < v <= 1, f"distractors.{key}", v, "must be in (0, 1] (theta = 1: i.i.d.)"
            )
    if "rho" in options:
        v = options["rho"]
        require(is_number(v) and 0 <= v < 1, "distractors.rho", v, "must be in [0, 1)")
    if "gain" in options:
        require(is_number(options["gain"]), "distractors.gain", options["gain"], "must be a number")
    if "marginal_frames" in options:
        v = options["marginal_frames"]
        require(is_integer(v) and v >= 1, "distractors.marginal_frames", v, "must be an integer >= 1")
