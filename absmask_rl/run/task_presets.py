"""The ``task`` group's presets beyond ``conf/task/*.yaml``: every dm_control suite task and the
Gymnasium MuJoCo v5 ids, registered with Hydra's ConfigStore (:func:`register`) so that
``task=quadruped-run`` composes, and ``python run.py --help`` and shell completion list them.

Why not YAML files: the names follow the installed dm_control's ``suite.ALL_TASKS``, so they are
generated from it rather than kept in sync by hand (:func:`absmask_rl.envs.task_names.presets`).
"""

from __future__ import annotations

from pathlib import Path

from hydra.core.config_store import ConfigStore

from absmask_rl.envs.task_names import presets


def register(conf_dir: Path) -> None:
    """Register every task name without a YAML preset in ``conf_dir/task`` (those keep theirs)."""
    yaml = {p.stem for p in (Path(conf_dir) / "task").glob("*.yaml")}
    store = ConfigStore.instance()
    for name, node in presets(skip=sorted(yaml)).items():
        store.store(group="task", name=name, node=node)
