"""Methods by name, and the one way a run's config chooses one.

``mask.mode`` names a method (:data:`METHODS`; a plugin registers its own with
:func:`register_method` when imported, ``plugins: [my_pkg]``), or ``mask._target_`` names a
:class:`~absmask_rl.methods.base.Method` subclass by its import path, as Hydra's ``_target_``
names a class (``mask: {_target_: my_pkg.masks.L1Gate, mode: l1, lam: 0.01}``). The ``aux`` group
chooses the auxiliary-loss baselines the same way (``aux.name``). A method's config entry is
checked against its ``Config`` dataclass by OmegaConf (types, unknown keys), then by its
:meth:`~absmask_rl.methods.registry.Declaration.check` (rules across fields and the algorithm).
A built-in's implementation is imported only when a run builds it (its config's ``target``), so a
config is checked before torch is imported.

What a method declares before anything is built: its config dataclass IS its declaration.

A method's ``Config`` (the ``mask`` group's schema, or the ``aux`` group's) carries, beside its
typed fields, the class attributes that say what the method is: ``target`` (``"module:Class"`` of
its implementation, a :class:`~absmask_rl.methods.base.Method` subclass that points back with
``Config = ...``), ``algorithms`` (those it supports), ``requires`` (why the others are refused),
``label`` (what ``report.py`` calls its runs; ``None``: its identity) and :meth:`MethodConfig.check`
(its rules across fields and the algorithm). There is one declaration per method, no twin.

Why torch-free: ``run.py`` checks a config before torch is imported (torch alone takes seconds
to import), so a typo is answered at once and leaves nothing behind; the implementation is
imported only when a run builds it (:func:`implementation`).
"""

from __future__ import annotations

import difflib
import importlib
import math
import re
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, ClassVar

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from absmask_rl.modules.options import ACTIVATIONS
from absmask_rl.modules.routing import ROUTINGS

if TYPE_CHECKING:
    from absmask_rl.methods.base import Method, MethodContext


ALL_ALGORITHMS = ("sac", "td3", "ppo")
GATES = ("sigmoid", "stg")
GROUP_LASSO_SCALES = ("std", "standardised", "none")  # mask.scale: why, methods.group_lasso


def shown(value: object) -> str:
    """A config value as an error message shows it: as typed (a float field's ``-1`` read back as
    ``-1.0`` is shown ``-1``)."""
    if isinstance(value, float) and value.is_integer():
        return repr(int(value))
    return repr(list(value) if isinstance(value, (list, tuple)) else value)


def _below(value: float, low: float, strict: bool = True) -> bool:
    """Whether ``value`` breaks "a finite number > low" (``>= low`` when not ``strict``): NaN and
    inf are refused here as they are by ``run.py``'s own checks, where a bare comparison lets NaN pass."""
    return not math.isfinite(value) or (value <= low if strict else value < low)


def _optional_lr(group: str, lr: float | None) -> None:
    if lr is not None and _below(lr, 0):
        raise ValueError(f"{group}.lr={shown(lr)} is invalid: must be null or a finite number > 0")


class Declaration:
    """What every method's config class declares beside its fields (the class attributes) and
    its identity (:attr:`identity`: the name its runs are filed and labelled under)."""

    target: ClassVar[str | None] = None  # "module:Class" of the implementation; None: a plugin's
    algorithms: ClassVar[tuple[str, ...]] = ALL_ALGORITHMS
    requires: ClassVar[str] = ""  # why the other algorithms are refused
    label: ClassVar[str | None] = None  # report.py's label of its runs (None: its identity)

    @property
    def identity(self) -> str:
        return self.mode

    def check(self, cfg: Any) -> None:
        """Raise ``ValueError`` (one line naming the key, the value and the rule) for a combination
        this method refuses; ``cfg`` is the whole run config. The default refuses the algorithms
        not in :attr:`algorithms`, saying why (:attr:`requires`)."""
        algo = cfg.algo.name
        if algo not in self.algorithms:
            names = " and ".join(a.upper() for a in self.algorithms)
            why = f" ({self.requires})" if self.requires else ""
            raise ValueError(f"mask={self.identity!r} is invalid: is for {names}{why}, not algo={algo}")


@dataclass
class MethodConfig(Declaration):
    """The schema every ``mask`` entry extends, and the full agent's (``mask=none``: every input
    reaches both networks). ``mode`` is the method's identity: the name its runs are filed
    (``${mask.mode}`` in the run directory) and labelled under. A subclass adds its own typed
    fields; OmegaConf checks types and unknown keys against it
    (:func:`absmask_rl.methods.registry.typed_config`)."""

    mode: str = "none"

    target: ClassVar[str | None] = "absmask_rl.methods.base:Method"


@dataclass
class InputMaskConfig(MethodConfig):
    """The paper's input mask in one of the routings of :data:`absmask_rl.modules.routing.ROUTINGS`
    (``mode``), with sigmoid gates or stochastic gates (``gate``)."""

    mode: str = "critic"
    temperature: float = 1.0  # alpha = sigmoid(temperature * phi), > 0
    init: float = 0.0  # initial phi (alpha = 0.5); stochastic gates: initial mu
    lr: float | None = None  # null: the lr of the optimizer that steps the mask
    gate: str = "sigmoid"  # sigmoid | stg
    sigma: float = 0.5  # stochastic gates' noise scale
    lam: float = 0.0  # stochastic gates' penalty weight

    target: ClassVar[str] = "absmask_rl.methods.masks:InputMaskMethod"

    def check(self, cfg: Any) -> None:
        super().check(cfg)
        if self.gate not in GATES:
            raise ValueError(f"mask.gate={shown(self.gate)} is invalid: must be one of {GATES}")
        if self.gate == "sigmoid":
            if _below(self.temperature, 0):
                raise ValueError(
                    f"mask.temperature={shown(self.temperature)} is invalid: must be a finite number > 0"
                )
        else:
            if cfg.algo.family != "off_policy":
                raise ValueError(
                    f"mask.gate={shown(self.gate)} is invalid: is for SAC and TD3 (their updates sample "
                    f"the gates and add the penalty), not algo={cfg.algo.name}"
                )
            if _below(self.sigma, 0):
                raise ValueError(f"mask.sigma={shown(self.sigma)} is invalid: must be a finite number > 0")
            if _below(self.lam, 0, strict=False):
                raise ValueError(f"mask.lam={shown(self.lam)} is invalid: must be a finite number >= 0")
        _optional_lr("mask", self.lr)


@dataclass
class MaDiConfig(MethodConfig):
    """MaDi's state-conditioned masker (Grooten et al. 2023), trained by a Q critic."""

    mode: str = "madi"
    hidden_sizes: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "relu"
    lr: float | None = None  # null: the critic's lr (MaDi's masker uses the critic's)

    target: ClassVar[str] = "absmask_rl.methods.masks:MaDi"
    algorithms: ClassVar[tuple[str, ...]] = ("sac", "td3")
    requires: ClassVar[str] = "MaDi's masker is trained by a Q critic"

    def check(self, cfg: Any) -> None:
        super().check(cfg)
        if any(h <= 0 for h in self.hidden_sizes):
            raise ValueError(
                f"mask.hidden_sizes={shown(self.hidden_sizes)} is invalid: "
                "must be a list of positive integers"
            )
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"mask.activation={shown(self.activation)} is invalid: must be one of {sorted(ACTIVATIONS)}"
            )
        _optional_lr("mask", self.lr)


@dataclass
class GroupLassoConfig(MethodConfig):
    """Group lasso on the first layers' input columns."""

    mode: str = "group_lasso"
    lam: float = 1.0e-3  # weight of the column norms' sum (per network and seed), >= 0
    scale: str = "standardised"  # the nets read standardised inputs (measured on the first
    # update's batch) | std: raw inputs, each column weighted by its input's sd | none: unweighted

    target: ClassVar[str] = "absmask_rl.methods.masks:GroupLasso"
    algorithms: ClassVar[tuple[str, ...]] = ("sac", "td3")
    requires: ClassVar[str] = "a term of their actor and critic losses"

    def check(self, cfg: Any) -> None:
        super().check(cfg)
        if _below(self.lam, 0, strict=False):
            raise ValueError(f"mask.lam={shown(self.lam)} is invalid: must be a finite number >= 0")
        if self.scale not in GROUP_LASSO_SCALES:
            raise ValueError(
                f"mask.scale={shown(self.scale)} is invalid: must be one of {GROUP_LASSO_SCALES}"
            )


@dataclass
class DeepMDPConfig(Declaration):
    """DeepMDP for states (``aux=deepmdp``): an encoder in front of both networks. The ``aux``
    group's schema: ``name`` is its identity, as ``mask.mode`` is a mask's (``mode`` is not a key
    of this group)."""

    name: str = "deepmdp"
    latent_dim: int = 50
    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    model_hidden: int = 512
    encoder_lr: float = 1.0e-3
    model_lr: float = 1.0e-3
    model_weight_decay: float = 1.0e-7
    encoder_tau: float = 0.05

    target: ClassVar[str] = "absmask_rl.methods.latent:LatentMethod"
    algorithms: ClassVar[tuple[str, ...]] = ("sac",)  # its critic trains the encoder

    @property
    def identity(self) -> str:
        return self.name

    def check(self, cfg: Any) -> None:
        if cfg.algo.name not in self.algorithms:
            raise ValueError(
                f"aux={self.name!r} is invalid: is for SAC (its critic trains the encoder), "
                f"not algo={cfg.algo.name}"
            )
        if cfg.mask.mode != "none":
            raise ValueError(
                f"aux={self.name!r} is invalid: brings its own encoder in front of both networks: "
                f"use mask=none, not mask={cfg.mask.mode}"
            )
        for key in ("latent_dim", "model_hidden"):
            if getattr(self, key) < 1:
                raise ValueError(f"aux.{key}={shown(getattr(self, key))} is invalid: must be an integer >= 1")
        if not self.hidden_sizes or any(h <= 0 for h in self.hidden_sizes):
            raise ValueError(
                f"aux.hidden_sizes={shown(self.hidden_sizes)} is invalid: must be a list of positive "
                "integers, not empty"
            )
        for key in ("encoder_lr", "model_lr"):
            if _below(getattr(self, key), 0):
                raise ValueError(
                    f"aux.{key}={shown(getattr(self, key))} is invalid: must be a finite number > 0"
                )
        if _below(self.model_weight_decay, 0, strict=False):
            raise ValueError(
                f"aux.model_weight_decay={shown(self.model_weight_decay)} is invalid: "
                "must be a finite number >= 0"
            )
        if not 0 < self.encoder_tau <= 1:
            raise ValueError(f"aux.encoder_tau={shown(self.encoder_tau)} is invalid: must be in (0, 1]")
        if _below(getattr(self, "bisim_coef", 0.0), 0, strict=False):
            raise ValueError(
                f"aux.bisim_coef={shown(self.bisim_coef)} is invalid: must be a finite number >= 0"
            )


@dataclass
class DBCConfig(DeepMDPConfig):
    """DBC for states (``aux=dbc``): DeepMDP's encoder with the bisimulation term."""

    name: str = "dbc"
    bisim_coef: float = 5.0

    target: ClassVar[str] = "absmask_rl.methods.latent:DBC"


BUILT_IN: dict[str, type[MethodConfig]] = {
    "none": MethodConfig,
    **{mode: InputMaskConfig for mode in ROUTINGS},
    "madi": MaDiConfig,
    "group_lasso": GroupLassoConfig,
}
AUX_BUILT_IN: dict[str, type[Declaration]] = {"deepmdp": DeepMDPConfig, "dbc": DBCConfig}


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
    """A ``mask`` entry's report label: its declaration's ``label``, else its identity (``mode``)."""
    mode = str(mask.get("mode"))
    target = mask.get(TARGET)
    try:
        declaration = _resolve_target(str(target)).Config if target is not None else METHODS.get(mode)
    except MethodError:
        declaration = None
    return getattr(declaration, "label", None) or mode
