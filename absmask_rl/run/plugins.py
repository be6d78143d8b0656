"""User code a config names: the ``plugins`` list and the classes named by import path.

``plugins: [my_pkg, ...]`` are imported before a config is validated, by ``run.py``,
``evaluate.py`` and ``report.py`` alike (each reads the list from the config it works on, a run
directory's ``config.yaml`` included), so code that registers itself (a method with
:func:`absmask_rl.methods.register_method`, a distractor kind with
:func:`absmask_rl.envs.distractor_kinds.register_kind`, a Gymnasium id with
``gymnasium.register``) is registered wherever the run is read. Classes named by import path
(``mask._target_``, ``distractors.uncontrollable: my_pkg.Kind``) are imported where they are used.

Where from: the installed packages and the current directory (as ``python -m`` imports from it),
so a plugin in the directory a run is started from needs no install. A plugin that cannot be
imported is one line (:class:`PluginError`) naming it and the import error.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Iterable


class PluginError(ImportError):
    """A plugin (or a class named by import path) that cannot be imported, in one line."""


def importable_from_cwd() -> None:
    """Put the current directory on ``sys.path`` (last, so it shadows no installed package)."""
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)


def load(plugins: Iterable[str] | None) -> list[str]:
    """Import every module of ``plugins`` (``None``: none); returns their names."""
    importable_from_cwd()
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
                f"plugin {name!r} cannot be imported ({type(e).__name__}: {e}); "
                "it must be importable from the current directory or the installed packages"
            ) from e
    return names
