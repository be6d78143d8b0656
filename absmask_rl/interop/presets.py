"""The ``task`` and ``distractors`` presets of ``run.py``, read without Hydra: what
``task=<name> distractors=<family>`` means, for code that builds the envs outside a run.

Why not Hydra's ``compose``: it needs a global initialisation (``initialize_config_dir``) that a
user's own Hydra app may hold, and it is slow to start. A preset of these two groups only lists
other presets of its group in ``defaults`` (``[paper, _self_]``), so merging them in that order
with OmegaConf, the library Hydra composes with, gives the same values (the tests compare them
with Hydra's composition).
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from pathlib import Path

import gymnasium
from omegaconf import OmegaConf

from absmask_rl.envs.distractor_family import STRUCTURE, DistractorFamily
from absmask_rl.envs.kind_specs import kind_spec
from absmask_rl.envs.option_rules import check_distractors, check_task_options
from absmask_rl.envs.task_names import GENERIC_GYM, MUJOCO_V5, presets
from absmask_rl.envs.tasks import TaskSpec

COUNTS = ("n_controllable", "n_uncontrollable")


def conf_root() -> Path:
    """Where the presets are: the wheel's copy of ``conf/`` (``absmask_rl/_conf``, mapped there by
    pyproject.toml's package-dir) in an installed wheel, else the repository's own ``conf/`` (a
    checkout, or an editable install of one). The copy is looked for first because a wheel's
    ``site-packages/conf`` would be whatever other distribution put a ``conf`` there."""
    package = Path(__file__).resolve().parents[1]
    packaged = package / "_conf"
    return packaged if packaged.is_dir() else package.parent / "conf"


CONF = conf_root()


def _group_dir(group: str) -> Path:
    folder = CONF / group
    if not folder.is_dir():
        raise FileNotFoundError(
            f"{folder} is missing: the presets are read from the repository's conf/ in a checkout "
            "and from absmask_rl/_conf in an installed wheel (reinstall the package)"
        )
    return folder


def preset_names(group: str) -> list[str]:
    """The YAML presets of ``conf/<group>/``."""
    return sorted(p.stem for p in _group_dir(group).glob("*.yaml"))


def _compose(group: str, name: str, seen: tuple[str, ...] = ()) -> dict:
    """``conf/<group>/<name>.yaml`` merged over its ``defaults`` (presets of the same group; an
    absent ``_self_`` comes last, as in Hydra 1.1+)."""
    if name in seen:
        raise ValueError(f"conf/{group}/{name}.yaml: its defaults include itself ({' -> '.join(seen)})")
    node = OmegaConf.load(_group_dir(group) / f"{name}.yaml")
    defaults = list(node.pop("defaults", []) or [])
    if "_self_" not in defaults:
        defaults.append("_self_")
    merged = OmegaConf.create({})
    for entry in defaults:
        if entry == "_self_":
            merged = OmegaConf.merge(merged, node)
        elif isinstance(entry, str) and "/" not in entry and "@" not in entry:
            merged = OmegaConf.merge(merged, _compose(group, entry, (*seen, name)))
        else:
            raise ValueError(f"conf/{group}/{name}.yaml: default {entry!r} is not a preset of {group}/")
    return OmegaConf.to_container(merged, resolve=True)


def distractor_preset(name: str) -> dict:
    """The ``distractors`` config of ``distractors=<name>`` (``ValueError``: no such preset)."""
    names = preset_names("distractors")
    if name not in names:
        close = difflib.get_close_matches(str(name), names, n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise ValueError(f"distractors={name!r} is not a distractor family{hint}; allowed: {names}")
    return _compose("distractors", name)


def family_options(preset: Mapping[str, object]) -> list[str]:
    """The keys of a ``distractors`` preset a caller may change: the counts, the options the two
    blocks' kinds read and, where the family has one, its ``reward_coupling``. The other keys
    (which kinds, the projection) are what the family is."""
    st = {k: preset.get(k, v) for k, v in STRUCTURE.items()}
    keys = set(COUNTS)
    for block in ("controllable", "uncontrollable"):
        keys |= set(kind_spec(block, str(st[block])).options)
    if float(st["reward_coupling"]) != 0:
        keys.add("reward_coupling")
    return sorted(keys)


def distractor_family(name: str, overrides: Mapping[str, object]) -> tuple[DistractorFamily, int, int]:
    """The family ``distractors=<name>`` with ``overrides`` (``ValueError`` for a key the family
    does not read, or a value ``run.py`` refuses: :func:`~absmask_rl.envs.option_rules.check_distractors`),
    and its ``n_controllable``, ``n_uncontrollable``."""
    preset = distractor_preset(name)
    allowed = family_options(preset)
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise ValueError(f"distractors={name!r} has no option {', '.join(unknown)}; allowed: {allowed}")
    config = {**preset, **overrides}
    return check_distractors(config), config["n_controllable"], config["n_uncontrollable"]


def _gym_task_id(name: str) -> bool:
    bare = name.rpartition(":")[2]
    return ":" in name or bare in gymnasium.registry


def task_spec(name: str, time_limit: float | None = None, max_episode_steps: int | None = None) -> TaskSpec:
    """The task ``task=<name>`` of ``run.py`` (its YAML preset where ``conf/task/`` has one, with
    the released code's velocity scale; else the generated one), or any registered Gymnasium id
    with a continuous ``Box`` action space (``task=gym task.id=<id>``). ``time_limit`` (seconds,
    dm_control) and ``max_episode_steps`` (Gymnasium) override the task's episode length as
    ``task.time_limit`` and ``task.max_episode_steps`` do, under the same rules
    (:func:`~absmask_rl.envs.option_rules.check_task_options`). ``ValueError`` for anything else."""
    name = str(name)
    yaml = preset_names("task")
    generated = presets(skip=yaml)
    if name in yaml:
        config = _compose("task", name)
    elif name in generated and name != GENERIC_GYM:
        config = generated[name]
    elif name != GENERIC_GYM and _gym_task_id(name):
        config = {"name": name, "id": name, "backend": "gym", "max_episode_steps": None, "kwargs": {}}
    else:
        close = difflib.get_close_matches(name, [*yaml, *(n for n in generated if n != GENERIC_GYM)], n=3)
        hint = f" (closest: {', '.join(close)})" if close else ""
        raise ValueError(
            f"task={name!r} is not a task{hint}; allowed: a dm_control suite task <domain>-<task> "
            f"(cheetah-run), a Gymnasium MuJoCo v5 id ({', '.join(MUJOCO_V5[:3])}, ...) or any "
            "registered Gymnasium id with a continuous Box action space"
        )
    if str(config.get("id", "")).split(":")[-1].startswith("absmask_rl/"):
        raise ValueError(f"task={name!r} is this env itself; name the task it should distract")
    backend = config.get("backend", "dmc")
    for key, value, on in (
        ("time_limit", time_limit, "dmc"),
        ("max_episode_steps", max_episode_steps, "gym"),
    ):
        if value is not None and backend != on:
            other = "max_episode_steps" if key == "time_limit" else "time_limit"
            raise ValueError(
                f"{key}={value!r} is for {on} tasks; task={name!r} is a {backend} task: use {other}"
            )
    lengths = {"time_limit": time_limit, "max_episode_steps": max_episode_steps}
    check_task_options({**config, **{k: v for k, v in lengths.items() if v is not None}}, prefix="")
    if time_limit is not None:
        config["time_limit"] = float(time_limit)
    if max_episode_steps is not None:
        config["max_episode_steps"] = int(max_episode_steps)
    spec = TaskSpec.from_config(config)
    try:
        spec.check()
    except ValueError as e:  # the stack's words name run.py's keys
        words = str(e).replace("set task.time_limit", "pass time_limit")
        raise ValueError(
            words.replace("set task.max_episode_steps", "register it with max_episode_steps")
        ) from None
    return spec
