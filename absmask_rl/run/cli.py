"""The command line's answers before training: a bad group choice, key, type, value or
combination is one line and exit 2, before Hydra makes any directory and before torch is imported.

Choices are checked before anything is composed (:func:`unknown_choices`: ``distractors=foo``
names the allowed presets and the closest, instead of Hydra's multi-line
``MissingConfigException``); then each job's config is composed once and validated once
(:func:`config_errors`, through :func:`absmask_rl.run.config.compose`). The overrides are parsed
with Hydra's own ``OverridesParser``, so sweeps (``distractors=paper,ou``), ``+experiment=...`` and
quoting behave exactly as Hydra reads them.
"""

from __future__ import annotations

import difflib
import importlib.resources
import itertools
from collections.abc import Sequence
from pathlib import Path

from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import OverrideType
from omegaconf import DictConfig

from absmask_rl.run.jobs import is_multirun

LISTED = 20  # a group with more presets is summarised, not listed, in an error


SEARCHPATH = "hydra.searchpath"


def search_dirs(argv: Sequence[str]) -> list[Path]:
    """The config directories a ``hydra.searchpath=[file://dir, pkg://module]`` override of the
    command line adds (Hydra's own way to bring presets of your own; ``pkg://`` read through
    ``importlib.resources``)."""
    raw = [a.lstrip("+") for a in argv if a.lstrip("+").startswith(f"{SEARCHPATH}=")]
    try:
        entries = OverridesParser.create().parse_overrides(raw[-1:])[0].value() if raw else []
    except Exception:  # Hydra reports a malformed override itself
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
    extra, errors = search_dirs(argv), []
    for o in parsed:
        group = o.key_or_group
        if o.type == OverrideType.DEL or group.startswith("hydra") or not (Path(conf_dir) / group).is_dir():
            continue  # hydra/*: Hydra and its plugins add choices of their own (basic, joblib, ...)
        choices = available(conf_dir, group, extra)
        for value in list(o.sweep_string_iterator()) if o.is_sweep_override() else [o.value()]:
            if isinstance(value, str) and "${" not in value and value not in choices:
                close = difflib.get_close_matches(value, choices, n=3)
                hint = f" (did you mean {' or '.join(close)}?)" if close else ""
                listed = f"{len(choices)} presets, listed by python run.py --help"
                allowed = ", ".join(choices) if len(choices) <= LISTED else listed
                errors.append(f"{group}={value} is not a preset{hint}; allowed: {allowed}")
    return errors


MAX_JOBS = 16  # jobs of a sweep checked before it starts


def _distractor_keys(cfg: DictConfig, overrides: Sequence[str]) -> None:
    """A ``distractors.<key>=`` of the command line that neither the schema nor the chosen kinds
    declare (the group is open to the kinds' options, so Hydra would add it unread)."""
    from absmask_rl.envs.distractors.family import kind_spec
    from absmask_rl.run.config import ConfigError, DistractorsConfig

    d = cfg.distractors
    known = set(DistractorsConfig.__dataclass_fields__)
    for block in ("controllable", "uncontrollable"):
        known |= set(kind_spec(block, str(d[block])).options)
    for o in overrides:
        key = o.split("=", 1)[0]
        if key.startswith("distractors.") and key.removeprefix("distractors.") not in known:
            close = difflib.get_close_matches(key, [f"distractors.{k}" for k in sorted(known)], n=3)
            hint = f" (did you mean {' or '.join(close)}?)" if close else ""
            raise ConfigError(
                f"{key} is not a config key of distractors.controllable={d.controllable} or "
                f"uncontrollable={d.uncontrollable}{hint}; python run.py --cfg job lists every key"
            )


def job_error(job: Sequence[str], conf_dir: Path) -> str | None:
    """The first error of one job's config: composed once (Hydra's compose API, before Hydra makes
    any directory), its plugins imported, validated once; ``None`` if it passes or Hydra cannot
    compose it (Hydra then says why itself)."""
    from absmask_rl.run.config import ConfigError, compose, validate  # after the choices: a bad one is faster
    from absmask_rl.run.jobs import PluginError, load_plugins

    overrides = [a for a in job if "=" in a and not a.startswith("-")]
    kept = [a for a in overrides if not a.lstrip("+~").startswith("hydra.") or SEARCHPATH in a]
    try:
        cfg = compose(conf_dir, kept)
        load_plugins(cfg.plugins)  # what they register is validated like the built-ins
        _distractor_keys(cfg, kept)
        validate(cfg)
    except (ConfigError, PluginError) as e:
        return str(e)
    except Exception:  # a composition error: Hydra reports it itself, in its own words
        return None
    return None


def help_text(argv: Sequence[str], conf_dir: Path) -> str | None:
    """``run.py --help``: the header and footer of ``conf/hydra/help/absmask.yaml`` around every
    config group's presets (those of a ``hydra.searchpath`` override too), as Hydra's help template
    prints them; ``None`` when the command line asks for no help, or overrides ``hydra.help``
    (left to Hydra). Listed from the config tree (:func:`available`), not by Hydra's
    ``format_config_groups``, which composes a repository per group and deep-copies the
    ConfigStore for each: over a second of CPU for these groups."""
    if not {"--help", "-h"} & set(argv) or any(a.lstrip("+~").startswith("hydra.help") for a in argv):
        return None
    from omegaconf import OmegaConf

    text = OmegaConf.load(Path(conf_dir) / "hydra" / "help" / "absmask.yaml")
    extra = search_dirs(argv)
    dirs = {p.name for d in (Path(conf_dir), *extra) if d.is_dir() for p in d.iterdir() if p.is_dir()}
    listing = "\n".join(f"{g}: {', '.join(available(conf_dir, g, extra))}" for g in sorted(dirs - {"hydra"}))
    return f"{text.header}\n== Config groups (group=option) ==\n\n{listing}\n\n\n{text.footer}\n"


INFO_FLAGS = ("--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i", "--shell-completion", "-sc")


def config_errors(argv: Sequence[str], conf_dir: Path) -> list[str]:
    """The one-line errors of the command line's config, checked before Hydra makes a directory,
    so a rejected config leaves nothing behind. A single run: its config's first error. A sweep
    (``-m``): an empty sweep; a key no job has; or the errors when every job checked (up to
    :data:`MAX_JOBS`) is refused: a sweep where only some jobs are refused runs, those jobs
    failing alone. Nothing for ``--help``, ``--cfg``..."""
    if any(a.split("=")[0] in INFO_FLAGS for a in argv):
        return []
    if not is_multirun(argv):
        return [e for e in [job_error(argv, conf_dir)] if e]
    jobs, empty = sweep_jobs(argv)
    if empty:
        return [f"the sweep has no job: {' '.join(empty)} expands to no value"]
    groups = [a.split("=", 1)[0] for a in argv if "," in a]
    swept = {g for g in groups if (Path(conf_dir) / g.lstrip("+")).is_dir()}  # group choices swept
    errors = {}
    for job in jobs:
        error = job_error(job, conf_dir)
        if error and "is not a config key" in error and swept:
            choices = " ".join(o for o in job if o.split("=", 1)[0] in swept)
            error = error.replace(" is not a config key", f" is not a config key with {choices}", 1)
        errors[error] = errors.get(error, 0) + 1
    unknown = sorted(e for e in errors if e and "is not a config key" in e)
    if unknown or (jobs and None not in errors):
        return unknown or sorted(errors)
    return []


def sweep_jobs(argv: Sequence[str]) -> tuple[list[list[str]], list[str]]:
    """The jobs of a ``-m`` command line as Hydra's basic sweeper expands them (every combination
    of the sweep overrides, the others in each, up to :data:`MAX_JOBS`), and the sweep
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
    return [list(c) for c in itertools.islice(itertools.product(*axes), MAX_JOBS)], empty
