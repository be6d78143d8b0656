"""Group choices on the command line checked before Hydra composes anything: ``distractors=foo``
is one line naming the allowed presets (and the closest), exit 2, instead of Hydra's multi-line
``MissingConfigException`` and exit 1.

Why by hand: Hydra reports an unknown choice only while composing, inside ``hydra.main``, in its
own format. The overrides are parsed with Hydra's own ``OverridesParser``, so sweeps
(``distractors=paper,ou``), ``+experiment=...`` and quoting behave exactly as Hydra reads them.
"""

from __future__ import annotations

import difflib
import importlib.resources
import itertools
from collections.abc import Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import OverrideType
from omegaconf import OmegaConf

from absmask_rl.envs.tasks import GENERIC_GYM_HINT

LISTED = 20  # a group with more presets is summarised, not listed, in an error


SEARCHPATH = "hydra.searchpath"


def search_dirs(argv: Sequence[str]) -> list[Path]:
    """The config directories a ``hydra.searchpath=[file://dir, pkg://module]`` override of the
    command line adds (Hydra's own way to bring presets of your own; ``pkg://`` read through
    ``importlib.resources``)."""
    raw = [a for a in argv if a.lstrip("+").startswith(f"{SEARCHPATH}=")]
    if not raw:
        return []
    try:
        (override,) = OverridesParser.create().parse_overrides([raw[-1].lstrip("+")])
        entries = override.value()
    except Exception:
        return []
    dirs = []
    for entry in entries if isinstance(entries, list) else [entries]:
        entry = str(entry)
        if entry.startswith("file://"):
            dirs.append(Path(entry.removeprefix("file://")))
        elif entry.startswith("pkg://"):
            package = entry.removeprefix("pkg://").replace("/", ".")
            try:
                dirs.append(Path(str(importlib.resources.files(package))))
            except (ImportError, TypeError):
                continue  # Hydra says so itself
    return dirs


def available(conf_dir: Path, group: str, extra_dirs: Sequence[Path] = ()) -> list[str]:
    """The presets of config group ``group`` (``conf/<group>/*.yaml``, those of the search path's
    ``extra_dirs`` and those registered with Hydra's ConfigStore, e.g. every task name), sorted."""
    names = {p.stem for d in (Path(conf_dir), *extra_dirs) for p in (Path(d) / group).glob("*.yaml")}
    try:
        names |= {n.removesuffix(".yaml") for n in ConfigStore.instance().list(group)}
    except OSError:  # ConfigStore.list: no such group
        pass
    return sorted(names)


def unknown_choices(argv: Sequence[str], conf_dir: Path) -> list[str]:
    """One message per command-line choice of a config group of ``conf_dir`` that has no preset
    (the project's own groups; ``hydra/...`` is left to Hydra)."""
    overrides = [a for a in argv if "=" in a and not a.startswith("-")]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception:  # Hydra reports a malformed override itself, with its grammar's message
        return []
    extra = search_dirs(argv)
    errors = []
    for override in parsed:
        group = override.key_or_group
        if (
            override.type == OverrideType.DEL
            or group.startswith("hydra")
            or not (Path(conf_dir) / group).is_dir()
        ):
            continue  # hydra/*: Hydra and its plugins add choices of their own (basic, joblib, ...)
        values = (
            list(override.sweep_string_iterator()) if override.is_sweep_override() else [override.value()]
        )
        choices = available(conf_dir, group, extra)
        for value in values:
            if isinstance(value, str) and "${" not in value and value not in choices:
                close = difflib.get_close_matches(value, choices, n=3)
                hint = f" (did you mean {' or '.join(close)}?)" if close else ""
                allowed = (
                    ", ".join(choices)
                    if len(choices) <= LISTED
                    else f"{len(choices)} presets, listed by python run.py --help"
                )
                errors.append(f"{group}={value} is not a preset{hint}; allowed: {allowed}")
    return errors


def missing_values(argv: Sequence[str]) -> list[str]:
    """One message per choice that needs a value the command line does not give: ``task=gym``
    without ``task.id=`` (Hydra would report it as a missing ``hydra.run.dir``)."""
    overrides = [a.lstrip("+") for a in argv if "=" in a and not a.startswith("-")]
    if "task=gym" in overrides and not any(a.startswith("task.id=") for a in overrides):
        return [f"task.id is missing: {GENERIC_GYM_HINT}"]
    return []


MAX_COMPOSITIONS = 16  # group-choice combinations of a sweep checked for unknown keys


def _flat_keys(node: object, prefix: str = "") -> list[str]:
    if isinstance(node, dict):
        return [k for key, v in node.items() for k in _flat_keys(v, f"{prefix}{key}.")] + [prefix[:-1]]
    return [prefix[:-1]]


def unknown_keys(argv: Sequence[str], conf_dir: Path) -> list[str]:
    """One message per ``key=value`` of the command line whose key the composed config does not
    have (Hydra would say so in seven lines, exit 1, and suggest ``+key``, which then adds it
    unchecked), with the closest keys. The config is composed with the command line's group
    choices (every combination of a sweep's, up to ``MAX_COMPOSITIONS``), so a key that only one
    algorithm has is checked against that algorithm. ``+key=`` and ``++key=`` (adding a key on
    purpose) and ``hydra.*`` are left to Hydra."""
    overrides = [a for a in argv if "=" in a and not a.startswith("-")]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception:
        return []
    choices, values = [], []
    for raw, o in zip(overrides, parsed, strict=True):
        key = o.key_or_group
        if key.startswith("hydra") or o.type == OverrideType.DEL:
            continue
        if (Path(conf_dir) / key).is_dir() or o.type == OverrideType.ADD and "." not in key:
            options = list(o.sweep_string_iterator()) if o.is_sweep_override() else [raw.split("=", 1)[1]]
            choices.append([f"{raw.split('=', 1)[0]}={v}" for v in options])
        elif o.type == OverrideType.CHANGE:
            values.append((raw, key))
    if not values:
        return []
    searchpath = [a.lstrip("+") for a in overrides if a.lstrip("+").startswith(f"{SEARCHPATH}=")]
    unknown: dict[str, tuple[list[str], list[str]]] = {}
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(Path(conf_dir).resolve()), version_base=None):
            for combination in itertools.islice(itertools.product(*choices), MAX_COMPOSITIONS):
                try:
                    cfg = compose(config_name="config", overrides=[*searchpath, *combination])
                except Exception:  # Hydra reports a composition error itself
                    return []
                keys = _flat_keys(OmegaConf.to_container(cfg, resolve=False))
                for raw, key in values:
                    if key not in keys and raw not in unknown:
                        close = difflib.get_close_matches(key, keys, n=3)
                        unknown[raw] = (close, list(combination) if any(len(c) > 1 for c in choices) else [])
    finally:
        GlobalHydra.instance().clear()
    return [
        f"{raw.split('=', 1)[0]} is not a config key"
        + (f" with {' '.join(combination)}" if combination else "")
        + (f" (did you mean {' or '.join(close)}?)" if close else "")
        + "; python run.py --cfg job lists every key"
        for raw, (close, combination) in unknown.items()
    ]


INFO_FLAGS = ("--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i", "--shell-completion", "-sc")


def composed(argv: Sequence[str], conf_dir: Path):
    """The config ``run.py`` would run with for the command line ``argv`` (a single run: no
    ``-m``), composed by Hydra's compose API before Hydra makes any directory; ``None`` if Hydra
    cannot compose it (Hydra then says why itself)."""
    overrides = [a for a in argv if "=" in a and not a.startswith("-")]
    kept = [a for a in overrides if not a.lstrip("+~").startswith("hydra.") or SEARCHPATH in a]
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(Path(conf_dir).resolve()), version_base=None):
            return compose(config_name="config", overrides=kept)
    except Exception:
        return None
    finally:
        GlobalHydra.instance().clear()


def sweep_jobs(argv: Sequence[str]) -> tuple[list[list[str]], list[str]]:
    """The jobs of a ``-m`` command line as Hydra's basic sweeper expands them (every combination
    of the sweep overrides, the others in each, up to ``MAX_COMPOSITIONS``), and the sweep
    overrides that expand to no value at all (``seed=range(0)``: a sweep of no job). A sweep that
    cannot be listed (``interval(...)``: a range an optimising sweeper samples, Optuna's) gives no
    jobs: they are known only once the sweeper runs, and each is checked then."""
    overrides = [a for a in argv if "=" in a and not a.startswith("-")]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception:
        return [], []
    axes, empty = [], []
    for raw, o in zip(overrides, parsed, strict=True):
        key = raw.split("=", 1)[0]
        if o.is_sweep_override() and not (o.is_choice_sweep() or o.is_range_sweep()):
            return [], []
        values = list(o.sweep_string_iterator()) if o.is_sweep_override() else [raw.split("=", 1)[1]]
        if not values:
            empty.append(raw)
        axes.append([f"{key}={v}" for v in values])
    return [list(c) for c in itertools.islice(itertools.product(*axes), MAX_COMPOSITIONS)], empty
