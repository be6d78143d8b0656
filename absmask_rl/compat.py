"""Every private name of TorchRL, tensordict, dm_control and torch this package uses, in one place.

Why a module of its own: ``torchrl==0.15.*`` is pinned, and a private name can change meaning in
any release without a deprecation. Each name used here is looked up once, at import, with the
signature we rely on; if a library changed it, importing this module fails in one line naming
the library, its version and the name (:class:`CompatError`), before any run starts, instead of
a result that silently differs. Nothing outside this module touches a private name of those
libraries (``tests/test_compat.py`` scans the package for them).

Each entry says why public API does not do the job.
"""

from __future__ import annotations

import inspect
from importlib.metadata import version
from typing import Any


class CompatError(ImportError):
    """A private name this package relies on is gone or has another signature."""


def checked(owner: Any, name: str, library: str, params: tuple[str, ...] | None = None) -> Any:
    """``owner.name`` (looked up on the class, not an instance), checked to exist and, with
    ``params``, to take those parameters first, in that order (``self`` not counted)."""
    where = f"{getattr(owner, '__module__', '')}.{getattr(owner, '__qualname__', owner)}".strip(".")
    try:
        obj = inspect.getattr_static(owner, name)
    except AttributeError:
        raise CompatError(
            f"{library} {version(library)} has no {where}.{name}, which absmask-rl relies on "
            "(absmask_rl/compat.py); install the version pyproject.toml pins"
        ) from None
    if params is not None:
        func = obj.fget if isinstance(obj, property) else getattr(obj, "__func__", obj)
        got = tuple(p for p in inspect.signature(func).parameters if p != "self")
        if got[: len(params)] != params:
            raise CompatError(
                f"{library} {version(library)}: {where}.{name} takes {got}, absmask-rl relies on "
                f"{params} (absmask_rl/compat.py); install the version pyproject.toml pins"
            )
    return obj
