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

from dataclasses import fields
from typing import Any

from hydra.utils import get_class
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
    try:
        cls = get_class(path)
    except Exception as e:  # Hydra's message names the module it could not import
        raise MethodError(f"mask._target_={path!r} cannot be imported: {e}".splitlines()[0]) from None
    if not issubclass(cls, Method):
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


def typed_config(cls: type[Method], node: DictConfig, group: str) -> Any:
    """``node`` checked against ``cls.Config`` by OmegaConf and converted to that dataclass: a
    wrong type or an unknown key is one line naming the key (``mask.temperature=abc ...``)."""
    values = {k: v for k, v in OmegaConf.to_container(node, resolve=True).items() if k != TARGET}
    schema = OmegaConf.structured(cls.Config)
    try:
        merged = OmegaConf.merge(schema, values)
    except OmegaConfBaseException as e:
        key = f"{group}.{e.full_key}" if getattr(e, "full_key", None) else group
        if "Key '" in str(e) and "not in" in str(e):
            allowed = ", ".join(f.name for f in fields(cls.Config))
            raise MethodError(f"{key} is not a key of {cls.__name__}'s config; allowed: {allowed}") from None
        value = values.get(str(getattr(e, "full_key", "")).split(".")[0], "?")
        first = str(e).splitlines()[0]
        raise MethodError(f"{key}={value!r} is invalid: {first}") from None
    return OmegaConf.to_object(merged)


def checked_method(cfg: DictConfig) -> tuple[type[Method], Any]:
    """The chosen method's class and typed config, after its own checks (raises
    :class:`MethodError` with one line)."""
    cls, group = method_entry(cfg)
    config = typed_config(cls, cfg[group], group)
    try:
        cls.check(config, cfg)
    except ValueError as e:
        raise MethodError(str(e)) from None
    return cls, config


def make_method(cfg: DictConfig, context: MethodContext) -> Method:
    """The run config's method for ``context`` (its inputs, seeds and device)."""
    cls, config = checked_method(cfg)
    return cls(config, context)
