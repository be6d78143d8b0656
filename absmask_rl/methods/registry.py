"""Methods by name, and the one way a run's config chooses one.

``mask.mode`` names a method (:data:`METHODS`; a plugin registers its own with
:func:`register_method` when imported, ``plugins: [my_pkg]``), or ``mask._target_`` names a
:class:`~absmask_rl.methods.base.Method` subclass by its import path, as Hydra's ``_target_``
names a class (``mask: {_target_: my_pkg.masks.L1Gate, mode: l1, lam: 0.01}``). The ``aux`` group
chooses the auxiliary-loss baselines the same way (``aux.name``). A method's config entry is
checked against its ``Config`` dataclass by OmegaConf (types, unknown keys), then by its
:meth:`~absmask_rl.methods.configs.Declaration.check` (rules across fields and the algorithm).
A built-in's implementation is imported only when a run builds it (its config's ``target``), so a
config is checked before torch is imported.
"""

from __future__ import annotations

import difflib
import importlib
import re
from dataclasses import fields
from typing import TYPE_CHECKING, Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

if TYPE_CHECKING:
    from absmask_rl.methods.base import Method, MethodContext


from absmask_rl.methods.configs import AUX_BUILT_IN, BUILT_IN, Declaration

# name -> its declaration (its config class); a registered plugin's implementation beside it.
METHODS: dict[str, type[Declaration]] = dict(BUILT_IN)
AUX_METHODS: dict[str, type[Declaration]] = dict(AUX_BUILT_IN)
REGISTERED: dict[str, type[Method]] = {}
TARGET = "_target_"


class MethodError(ValueError):
    """A method that cannot be found or a config entry it refuses (one line)."""


def register_method(name: str, cls: type[Method]) -> type[Method]:
    """Make ``mask.mode=<name>`` choose ``cls`` (a plugin calls this when imported)."""
    from absmask_rl.methods.base import Method  # a plugin's method imports torch anyway

    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise TypeError(f"register_method({name!r}, ...) needs a Method subclass, got {cls!r}")
    METHODS[name], REGISTERED[name] = cls.Config, cls
    return cls


def _resolve_target(path: str) -> type[Method]:
    from absmask_rl.methods.base import Method

    module, _, attr = path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as e:
        raise MethodError(
            f"mask._target_={path!r} cannot be imported ({type(e).__name__}: {e}); install its package "
            "or put its directory on PYTHONPATH (the current directory and a run's directory are never "
            "searched)"
        ) from None
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise MethodError(f"mask._target_={path!r} is not a subclass of absmask_rl.methods.Method")
    return cls


def method_entry(cfg: DictConfig) -> tuple[type[Declaration], str]:
    """The declaration (config class) of the method a run config chooses and the group its entry
    is in (``mask`` or ``aux``)."""
    aux = OmegaConf.select(cfg, "aux.name", default="none")
    if aux not in (None, "none"):
        if aux not in AUX_METHODS:
            raise MethodError(
                f"aux={aux!r} is not an auxiliary-loss method; allowed: none, {', '.join(AUX_METHODS)}"
            )
        return AUX_METHODS[aux], "aux"
    target = cfg.mask.get(TARGET)
    if target is not None:
        return _resolve_target(str(target)).Config, "mask"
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


def checked_method(cfg: DictConfig) -> tuple[type[Declaration], Any]:
    """The chosen method's declaration and typed config, after its own checks (raises
    :class:`MethodError` with one line); nothing of the method's code is imported for a built-in."""
    declaration, group = method_entry(cfg)
    config = typed_config(declaration, cfg[group], group)
    try:
        config.check(cfg)
    except ValueError as e:
        raise MethodError(str(e)) from None
    return declaration, config


def make_method(cfg: DictConfig, context: MethodContext) -> Method:
    """The run config's method for ``context`` (its inputs, seeds and device)."""
    _, config = checked_method(cfg)
    return implementation(cfg)(config, context)


def implementation(cfg: DictConfig) -> type[Method]:
    """The :class:`~absmask_rl.methods.base.Method` subclass the run config chooses: the class
    ``mask._target_`` names, a registered plugin's, or a built-in's (its config's ``target``,
    imported now)."""
    declaration, group = method_entry(cfg)
    target = cfg.mask.get(TARGET) if group == "mask" else None
    if target is not None:
        return _resolve_target(str(target))
    registered = REGISTERED.get(str(cfg.mask.get("mode"))) if group == "mask" else None
    if registered is not None:
        return registered
    module, _, attr = declaration.target.partition(":")
    return getattr(importlib.import_module(module), attr)


def method_label(mask: DictConfig) -> str:
    """A ``mask`` entry's report label: its declaration's ``label``, else its identity (``mode``).
    A class named by import path that cannot be imported raises :class:`MethodError` (its label
    is the class's to say)."""
    mode = str(mask.get("mode"))
    target = mask.get(TARGET)
    declaration = _resolve_target(str(target)).Config if target is not None else METHODS.get(mode)
    return getattr(declaration, "label", None) or mode
