"""What a method declares before anything is built: its config dataclass IS its declaration.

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

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from absmask_rl.modules.options import ACTIVATIONS
from absmask_rl.modules.routing import ROUTINGS

GATES = ("sigmoid", "stg")
GROUP_LASSO_SCALES = ("std", "standardised", "none")  # mask.scale: why, methods.group_lasso


def shown(value: object) -> str:
    """A config value as an error message shows it: as typed (a float field's ``-1`` read back as
    ``-1.0`` is shown ``-1``)."""
    if isinstance(value, float) and value.is_integer():
        return repr(int(value))
    return repr(list(value) if isinstance(value, (list, tuple)) else value)


def _invalid(key: str, value: object, rule: str) -> ValueError:
    """The one-line error of a refused value: ``<key>=<value as typed> is invalid: <rule>``."""
    return ValueError(f"{key}={shown(value)} is invalid: {rule}")


def _below(value: float, low: float, strict: bool = True) -> bool:
    """Whether ``value`` breaks "a finite number > low" (``>= low`` when not ``strict``): NaN and
    inf are refused here as they are by ``run.py``'s own checks, where a bare comparison lets NaN pass."""
    return not math.isfinite(value) or (value <= low if strict else value < low)


def _finite(key: str, value: float, strict: bool = True) -> None:
    """Refuse ``key=value`` unless it is a finite number > 0 (``>= 0`` when not ``strict``)."""
    if _below(value, 0, strict):
        raise _invalid(key, value, f"must be a finite number {'>' if strict else '>='} 0")


def _optional_lr(group: str, lr: float | None) -> None:
    if lr is not None and _below(lr, 0):
        raise _invalid(f"{group}.lr", lr, "must be null or a finite number > 0")


class Declaration:
    """What every method's config class declares beside its fields (the class attributes) and
    its identity (:attr:`identity`: the name its runs are filed and labelled under)."""

    target: ClassVar[str | None] = None  # "module:Class" of the implementation; None: a plugin's
    algorithms: ClassVar[tuple[str, ...] | None] = None  # those it supports; None: any, a plugin's too
    requires: ClassVar[str] = ""  # why the other algorithms are refused
    label: ClassVar[str | None] = None  # report.py's label of its runs (None: its identity)
    group: ClassVar[str] = "mask"  # the config group of its entry (mask | aux)

    @property
    def identity(self) -> str:
        return self.mode

    def check(self, cfg: Any) -> None:
        """Raise ``ValueError`` (one line naming the key, the value and the rule) for a combination
        this method refuses; ``cfg`` is the whole run config. The default refuses the algorithms
        not in :attr:`algorithms`, saying why (:attr:`requires`)."""
        algo = cfg.algo.name
        if self.algorithms is not None and algo not in self.algorithms:
            names = " and ".join(a.upper() for a in self.algorithms)
            why = f" ({self.requires})" if self.requires else ""
            raise ValueError(
                f"{self.group}={self.identity!r} is invalid: is for {names}{why}, not algo={algo}"
            )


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
    (``mode``, its identity: ``mask=critic|actor|separate|shared``), or stochastic gates
    (``mask=stg``, ``gate: stg``) routed as ``routing`` says (null: ``critic``). One identity per
    method: ``stg`` runs are filed and labelled as ``stg``, never under the sigmoid mask of their
    routing."""

    mode: str = "critic"
    routing: str | None = None  # mask=stg: critic (null) | actor | separate | shared
    temperature: float = 1.0  # alpha = sigmoid(temperature * phi), > 0
    init: float = 0.0  # initial phi (alpha = 0.5); stochastic gates: initial mu
    lr: float | None = None  # null: the lr of the optimizer that steps the mask
    gate: str = "sigmoid"  # sigmoid | stg
    sigma: float = 0.5  # stochastic gates' noise scale
    lam: float = 0.0  # stochastic gates' penalty weight

    target: ClassVar[str] = "absmask_rl.methods.masks:InputMaskMethod"

    @property
    def route(self) -> str:
        """The routing of the gates: the mode itself, or ``mask=stg``'s ``routing``."""
        return self.mode if self.mode in ROUTINGS else self.routing or "critic"

    def check(self, cfg: Any) -> None:
        super().check(cfg)
        if self.gate not in GATES:
            raise _invalid("mask.gate", self.gate, f"must be one of {GATES}")
        stochastic = self.mode == "stg"
        if stochastic != (self.gate == "stg"):
            raise ValueError(
                f"mask.gate={shown(self.gate)} is invalid for mask={self.mode}: stochastic gates are "
                "mask=stg (mask.routing=critic|actor|separate|shared), the sigmoid masks "
                "mask=critic|actor|separate|shared"
            )
        if self.routing is not None and (not stochastic or self.routing not in ROUTINGS):
            rule = (
                f"must be one of {tuple(ROUTINGS)}"
                if stochastic
                else "is for mask=stg (a mask's mode is its routing)"
            )
            raise _invalid("mask.routing", self.routing, rule)
        if self.gate == "sigmoid":
            _finite("mask.temperature", self.temperature)
            for key in ("sigma", "lam"):  # the stochastic gates' own: no sigmoid mask reads them
                value, default = getattr(self, key), type(self).__dataclass_fields__[key].default
                if value != default:
                    rule = f"is for mask=stg (stochastic gates); mask={self.mode} would ignore it"
                    raise _invalid(f"mask.{key}", value, rule)
        else:
            if cfg.algo.family != "off_policy":
                raise ValueError(
                    f"mask.gate={shown(self.gate)} is invalid: is for SAC and TD3 (their updates sample "
                    f"the gates and add the penalty), not algo={cfg.algo.name}"
                )
            _finite("mask.sigma", self.sigma)
            _finite("mask.lam", self.lam, strict=False)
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
            raise _invalid("mask.hidden_sizes", self.hidden_sizes, "must be a list of positive integers")
        if self.activation not in ACTIVATIONS:
            raise _invalid("mask.activation", self.activation, f"must be one of {sorted(ACTIVATIONS)}")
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
        _finite("mask.lam", self.lam, strict=False)
        if self.scale not in GROUP_LASSO_SCALES:
            raise _invalid("mask.scale", self.scale, f"must be one of {GROUP_LASSO_SCALES}")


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
    algorithms: ClassVar[tuple[str, ...]] = ("sac",)
    requires: ClassVar[str] = "its critic trains the encoder"
    group: ClassVar[str] = "aux"

    @property
    def identity(self) -> str:
        return self.name

    def check(self, cfg: Any) -> None:
        super().check(cfg)
        if cfg.mask.mode != "none":
            raise ValueError(
                f"aux={self.name!r} is invalid: brings its own encoder in front of both networks: "
                f"use mask=none, not mask={cfg.mask.mode}"
            )
        for key in ("latent_dim", "model_hidden"):
            if getattr(self, key) < 1:
                raise _invalid(f"aux.{key}", getattr(self, key), "must be an integer >= 1")
        if not self.hidden_sizes or any(h <= 0 for h in self.hidden_sizes):
            rule = "must be a list of positive integers, not empty"
            raise _invalid("aux.hidden_sizes", self.hidden_sizes, rule)
        for key in ("encoder_lr", "model_lr"):
            _finite(f"aux.{key}", getattr(self, key))
        _finite("aux.model_weight_decay", self.model_weight_decay, strict=False)
        if not 0 < self.encoder_tau <= 1:
            raise _invalid("aux.encoder_tau", self.encoder_tau, "must be in (0, 1]")
        _finite("aux.bisim_coef", getattr(self, "bisim_coef", 0.0), strict=False)


@dataclass
class DBCConfig(DeepMDPConfig):
    """DBC for states (``aux=dbc``): DeepMDP's encoder with the bisimulation term."""

    name: str = "dbc"
    bisim_coef: float = 5.0

    target: ClassVar[str] = "absmask_rl.methods.latent:DBC"


BUILT_IN: dict[str, type[MethodConfig]] = {
    "none": MethodConfig,
    **{mode: InputMaskConfig for mode in (*ROUTINGS, "stg")},
    "madi": MaDiConfig,
    "group_lasso": GroupLassoConfig,
}
AUX_BUILT_IN: dict[str, type[Declaration]] = {"deepmdp": DeepMDPConfig, "dbc": DBCConfig}
