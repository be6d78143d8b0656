"""Group choices on the command line checked before Hydra composes anything: ``distractors=foo``
is one line naming the allowed presets (and the closest), exit 2, instead of Hydra's multi-line
``MissingConfigException`` and exit 1.

Why by hand: Hydra reports an unknown choice only while composing, inside ``hydra.main``, in its
own format. The overrides are parsed with Hydra's own ``OverridesParser``, so sweeps
(``distractors=paper,ou``), ``+experiment=...`` and quoting behave exactly as Hydra reads them.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from pathlib import Path

from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import OverrideType

from absmask_rl.envs.tasks import GENERIC_GYM_HINT

LISTED = 20  # a group with more presets is summarised, not listed, in an error


def available(conf_dir: Path, group: str) -> list[str]:
    """The presets of config group ``group`` (``conf/<group>/*.yaml`` and those registered with
    Hydra's ConfigStore, e.g. every task name), sorted."""
    names = {p.stem for p in (Path(conf_dir) / group).glob("*.yaml")}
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
        choices = available(conf_dir, group)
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
