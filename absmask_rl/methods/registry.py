"""Methods by name, and the one way a run's config chooses one.

``mask.mode`` names a registered method (:data:`METHODS`; a plugin registers its own with
:func:`register_method` when imported, ``plugins: [my_pkg]``), or ``mask._target_`` names a
:class:`~absmask_rl.methods.base.Method` subclass by its import path, as Hydra's ``_target_``
names a class (``mask: {_target_: my_pkg.masks.L1Gate, mode: l1, lam: 0.01}``). The ``aux`` group
chooses the auxiliary-loss baselines the same way (``aux.name``). A method's config entry is
checked against its ``Config`` dataclass by OmegaConf (types, unknown keys), then by its
:meth:`~absmask_rl.methods.base.Method.check` (rules across fields and the algorithm).
"""

from __future__ import annotations

import difflib
import importlib
import re
from dataclasses import fields
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from absmask_rl.methods.auxiliary import DBC, LatentMethod
from absmask_rl.methods.base import Method, MethodContext
from absmask_rl.methods.group_lasso import GroupLasso
from absmask_rl.methods.input_mask import ROUTINGS, InputMaskMethod, NoMask
from absmask_rl.methods.madi import MaDi

METHODS: dict[str, type[Method]] = {"none": NoMask, **{mode: InputMaskMethod for mode in ROUTINGS}}
METHODS.update({"madi": MaDi, "group_lasso": GroupLasso})
AUX_METHODS: dict[str, type[Method]] = {"deepmdp": LatentMethod, "dbc": DBC}
TARGET = "_target_"


class MethodError(ValueError):
    """A method that cannot be found or a config entry it refuses (one line)."""


def register_method(name: str, cls: type[Method]) -> type[Method]:
    """Make ``mask.mode=<name>`` choose ``cls`` (a plugin calls this when imported)."""
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise TypeError(f"register_method({name!r}, ...) needs a Method subclass, got {cls!r}")
    METHODS[name] = cls
    return cls


def _resolve_target(path: str) -> type[Method]:
    module, _, attr = path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as e:
        raise MethodError(
            f"mask._target_={path!r} cannot be imported ({type(e).__name__}: {e}); it must be "
            "importable from the current directory or the installed packages"
        ) from None
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise MethodError(f"mask._target_={path!r} is not a subclass of absmask_rl.methods.Method")
    return cls


def method_entry(cfg: DictConfig) -> tuple[type[Method], str]:
    """The method a run config chooses and the group its entry is in (``mask`` or ``aux``)."""
    aux = OmegaConf.select(cfg, "aux.name", default="none")
    if aux not in (None, "none"):
        if aux not in AUX_METHODS:
            raise MethodError(
                f"aux={aux!r} is not an auxiliary-loss method; allowed: none, {', '.join(AUX_METHODS)}"
            )
        return AUX_METHODS[aux], "aux"
    target = cfg.mask.get(TARGET)
    if target is not None:
        return _resolve_target(str(target)), "mask"
    mode = cfg.mask.get("mode")
    if mode not in METHODS:
        raise MethodError(
            f"mask.mode={mode!r} is not a method; allowed: {', '.join(sorted(METHODS))} (or a class "
            "named by mask._target_, or one a plugin registers: plugins=[my_pkg])"
        )
    return METHODS[mode], "mask"


def typed_config(schema: type, node: DictConfig, group: str) -> Any:
    """``node`` checked against the dataclass ``schema`` by OmegaConf and converted to it: a wrong
    type or an unknown key is one line naming the key (``mask.temperature='abc' is invalid: ...``).
    ``_target_`` is Hydra's and left out."""
    values = {k: v for k, v in OmegaConf.to_container(node, resolve=True).items() if k != TARGET}
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), values)
    except OmegaConfBaseException as e:
        key = str(getattr(e, "full_key", "") or "")
        base = re.split(r"[.\[]", key)[0]
        names = [f.name for f in fields(schema)]
        if base not in names:
            close = difflib.get_close_matches(base, names, n=1)
            hint = f" (did you mean {group}.{close[0]}?)" if close else ""
            chosen = values.get("name", values.get("mode"))
            raise MethodError(
                f"{group}.{key} is not a key of {group}={chosen}{hint}; allowed: {', '.join(names)}"
            ) from None
        expected = next(f.type for f in fields(schema) if f.name == base)
        raise MethodError(
            f"{group}.{base}={values.get(base)!r} is invalid: must be {_type_name(expected)}"
        ) from None
    return OmegaConf.to_object(merged)


def _type_name(annotation: object) -> str:
    text = str(annotation).replace("typing.", "")
    names = {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string"}
    for name, words in names.items():
        if text == name:
            return words
        if text in (f"{name} | None", f"Optional[{name}]"):
            return f"null or {words}"
    if text.startswith(("list", "List")):
        return (
            "a list of "
            + names.get(text[text.find("[") + 1 : -1], "values").removeprefix("an ").removeprefix("a ")
            + "s"
        )
    return f"of type {text}"


def checked_method(cfg: DictConfig) -> tuple[type[Method], Any]:
    """The chosen method's class and typed config, after its own checks (raises
    :class:`MethodError` with one line)."""
    cls, group = method_entry(cfg)
    config = typed_config(cls.Config, cfg[group], group)
    try:
        cls.check(config, cfg)
    except ValueError as e:
        raise MethodError(str(e)) from None
    return cls, config


def make_method(cfg: DictConfig, context: MethodContext) -> Method:
    """The run config's method for ``context`` (its inputs, seeds and device)."""
    cls, config = checked_method(cfg)
    return cls(config, context)


def method_label(mask: DictConfig) -> str:
    """A ``mask`` entry's report label: its method class's ``label``, else its ``mode``."""
    mode = str(mask.get("mode"))
    target = mask.get(TARGET)
    try:
        cls = _resolve_target(str(target)) if target is not None else METHODS.get(mode)
    except MethodError:
        cls = None
    return getattr(cls, "label", None) or mode
