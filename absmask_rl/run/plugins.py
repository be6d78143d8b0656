"""User code a config names: the ``plugins`` list and the classes named by import path.

``plugins: [my_pkg, ...]`` are imported before a config is validated, by ``run.py``,
``evaluate.py`` and ``report.py`` alike (each reads the list from the config it works on, a run
directory's ``config.yaml`` included), so code that registers itself (a method with
:func:`absmask_rl.methods.register_method`, a distractor kind with
:func:`absmask_rl.envs.distractors.kinds.register_kind`, a Gymnasium id with
``gymnasium.register``) is registered wherever the run is read. Classes named by import path
(``mask._target_``, ``distractors.uncontrollable: my_pkg.Kind``) are imported where they are used.

Where from: the import path the user's environment gives, i.e. the installed packages
(``pip install -e .`` of the user's project) and ``PYTHONPATH``. Nothing here puts the current
directory or a run's directory on ``sys.path``: a run directory is data, often downloaded from
someone else, and its ``config.yaml`` names these modules, so importing them from where the run
lies (or from where a tool is started, often inside it) would run the data's code. A plugin that
cannot be imported is one line (:class:`PluginError`) naming it, the import error and
:data:`HOW_TO_IMPORT`.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable

HOW_TO_IMPORT = (
    "install its package (pip install -e <its project>) or put its directory on PYTHONPATH "
    "(PYTHONPATH=<dir> python ...); the current directory and a run's directory are never searched"
)


class PluginError(ImportError):
    """A plugin (or a class named by import path) that cannot be imported, in one line."""


def load(plugins: Iterable[str] | None) -> list[str]:
    """Import every module of ``plugins`` (``None``: none) from the installed packages and
    ``PYTHONPATH``; returns their names."""
    if isinstance(plugins, str) or not all(isinstance(p, str) and p for p in plugins or []):
        raise PluginError(
            f"plugins={plugins!r} is invalid: must be a list of module names, e.g. plugins=[my_pkg]"
        )
    names = list(plugins or [])
    for name in names:
        try:
            importlib.import_module(name)
        except Exception as e:  # a plugin's own error is the user's to see, in one line
            raise PluginError(
                f"plugin {name!r} cannot be imported ({type(e).__name__}: {e}); {HOW_TO_IMPORT}"
            ) from e
    return names
