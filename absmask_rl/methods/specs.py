"""What a method declares before anything is built: the schema of its config entry, the
algorithms it supports, the rules across its fields, its report label, and where its code is.

Why apart from the methods' code: ``run.py`` checks a config before torch is imported (torch
alone takes seconds to import), so a typo is answered at once and leaves nothing behind. A
built-in method's declaration is a :class:`MethodSpec` here whose ``entry_point`` names the
:class:`~absmask_rl.methods.base.Method` subclass that implements it (as Gymnasium's ``EnvSpec``
names its env class by a string); that subclass inherits the declaration. A plugin's method
declares the same class attributes on its own ``Method`` subclass and is its own spec.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from absmask_rl.modules.options import ACTIVATIONS

ALL_ALGORITHMS = ("sac", "td3", "ppo")
GATES = ("sigmoid", "stg")
GROUP_LASSO_SCALES = ("std", "standardised", "none")  # mask.scale: why, modules.group_lasso
ROUTINGS = {  # mask.mode -> loss -> the masks its gradient reaches (the paper's §4 variants)
    "critic": {"critic": ["critic"]},
    "actor": {"actor": ["actor"]},
    "shared": {"critic": ["shared"], "actor": ["shared"]},
    "separate": {"actor": ["actor"], "critic": ["critic"]},
}


def shown(value: object) -> str:
    """A config value as an error message shows it: as typed (a float field's ``-1`` read back as
    ``-1.0`` is shown ``-1``)."""
    if isinstance(value, float) and value.is_integer():
        return repr(int(value))
    return repr(list(value) if isinstance(value, (list, tuple)) else value)


@dataclass
class MethodConfig:
    """The schema every method's config entry (the ``mask`` group) extends: ``mode`` names the
    method in run directories, records and reports. A subclass adds its own typed fields; Hydra's
    OmegaConf checks types and unknown keys against it (:func:`absmask_rl.methods.typed_config`)."""

    mode: str = "none"


class MethodSpec:
    """A method's declaration (the full agent's, ``mask=none``, by default).

    ``name`` (the registry key, ``mask.mode``), ``Config`` (the dataclass schema of its config
    entry), ``algorithms`` (those it supports; the others are refused before anything is built,
    :meth:`check`, with ``requires`` saying why), ``label`` (what ``report.py`` calls its runs;
    ``None``: its mode), ``entry_point`` (``"module:Class"`` of its implementation; ``None``: this
    class is its own, as a plugin's ``Method`` subclass is).
    """

    name: ClassVar[str] = "none"
    Config: ClassVar[type] = MethodConfig
    algorithms: ClassVar[tuple[str, ...]] = ALL_ALGORITHMS
    requires: ClassVar[str] = ""  # why the other algorithms are refused
    label: ClassVar[str | None] = None  # report.py's label of its runs (None: its mode)
    entry_point: ClassVar[str | None] = None

    @classmethod
    def check(cls, config: Any, cfg: Any) -> None:
        """Raise ``ValueError`` (one line naming the key, the value and the rule) for a combination
        this method refuses; ``config`` is its typed entry, ``cfg`` the whole run config. The
        default refuses the algorithms not in :attr:`algorithms`, saying why (:attr:`requires`)."""
        algo = cfg.algo.name
        if algo not in cls.algorithms:
            names = " and ".join(a.upper() for a in cls.algorithms)
            why = f" ({cls.requires})" if cls.requires else ""
            raise ValueError(f"mask={config.mode!r} is invalid: is for {names}{why}, not algo={algo}")


def _below(value: float, low: float, strict: bool = True) -> bool:
    """Whether ``value`` breaks "a finite number > low" (``>= low`` when not ``strict``): NaN and
    inf are refused here as they are by ``run.py``'s own checks, where a bare comparison lets NaN pass."""
    return not math.isfinite(value) or (value <= low if strict else value < low)


def _optional_lr(group: str, lr: float | None) -> None:
    if lr is not None and _below(lr, 0):
        raise ValueError(f"{group}.lr={shown(lr)} is invalid: must be null or a finite number > 0")


class NoMaskSpec(MethodSpec):
    """``mask=none``: every input reaches both networks."""

    entry_point = "absmask_rl.methods.input_mask:NoMask"


@dataclass
class InputMaskConfig(MethodConfig):
    mode: str = "critic"
    temperature: float = 1.0  # alpha = sigmoid(temperature * phi), > 0
    init: float = 0.0  # initial phi (alpha = 0.5); stochastic gates: initial mu
    lr: float | None = None  # null: the lr of the optimizer that steps the mask
    gate: str = "sigmoid"  # sigmoid | stg
    sigma: float = 0.5  # stochastic gates' noise scale
    lam: float = 0.0  # stochastic gates' penalty weight


class InputMaskSpec(MethodSpec):
    """The paper's input mask in one of its :data:`ROUTINGS`."""

    name = "critic"
    Config = InputMaskConfig
    entry_point = "absmask_rl.methods.input_mask:InputMaskMethod"

    @classmethod
    def check(cls, config: InputMaskConfig, cfg: Any) -> None:
        super().check(config, cfg)
        if config.gate not in GATES:
            raise ValueError(f"mask.gate={shown(config.gate)} is invalid: must be one of {GATES}")
        if config.gate == "sigmoid":
            if _below(config.temperature, 0):
                raise ValueError(
                    f"mask.temperature={shown(config.temperature)} is invalid: must be a finite number > 0"
                )
        else:
            if cfg.algo.family != "off_policy":
                raise ValueError(
                    f"mask.gate={shown(config.gate)} is invalid: is for SAC and TD3 (their updates sample "
                    f"the gates and add the penalty), not algo={cfg.algo.name}"
                )
            if _below(config.sigma, 0):
                raise ValueError(f"mask.sigma={shown(config.sigma)} is invalid: must be a finite number > 0")
            if _below(config.lam, 0, strict=False):
                raise ValueError(f"mask.lam={shown(config.lam)} is invalid: must be a finite number >= 0")
        _optional_lr("mask", config.lr)


@dataclass
class MaDiConfig(MethodConfig):
    mode: str = "madi"
    hidden_sizes: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "relu"
    lr: float | None = None  # null: the critic's lr (MaDi's masker uses the critic's)


class MaDiSpec(MethodSpec):
    """MaDi's state-conditioned masker (Grooten et al. 2023), trained by a Q critic."""

    name = "madi"
    Config = MaDiConfig
    algorithms = ("sac", "td3")
    requires = "MaDi's masker is trained by a Q critic"
    entry_point = "absmask_rl.methods.madi:MaDi"

    @classmethod
    def check(cls, config: MaDiConfig, cfg: Any) -> None:
        super().check(config, cfg)
        if any(h <= 0 for h in config.hidden_sizes):
            raise ValueError(
                f"mask.hidden_sizes={shown(config.hidden_sizes)} is invalid: "
                "must be a list of positive integers"
            )
        if config.activation not in ACTIVATIONS:
            raise ValueError(
                f"mask.activation={shown(config.activation)} is invalid: must be one of {sorted(ACTIVATIONS)}"
            )
        _optional_lr("mask", config.lr)


@dataclass
class GroupLassoConfig(MethodConfig):
    mode: str = "group_lasso"
    lam: float = 1.0e-3  # weight of the column norms' sum (per network and seed), >= 0
    scale: str = "standardised"  # the nets read standardised inputs (measured on the first
    # update's batch) | std: raw inputs, each column weighted by its input's sd | none: unweighted


class GroupLassoSpec(MethodSpec):
    """Group lasso on the first layers' input columns."""

    name = "group_lasso"
    Config = GroupLassoConfig
    algorithms = ("sac", "td3")
    requires = "a term of their actor and critic losses"
    entry_point = "absmask_rl.methods.group_lasso:GroupLasso"

    @classmethod
    def check(cls, config: GroupLassoConfig, cfg: Any) -> None:
        super().check(config, cfg)
        if _below(config.lam, 0, strict=False):
            raise ValueError(f"mask.lam={shown(config.lam)} is invalid: must be a finite number >= 0")
        if config.scale not in GROUP_LASSO_SCALES:
            raise ValueError(
                f"mask.scale={shown(config.scale)} is invalid: must be one of {GROUP_LASSO_SCALES}"
            )


@dataclass
class DeepMDPConfig:
    """The ``aux`` group's schema (``name`` chooses the method, as ``mask.mode`` does)."""

    name: str = "deepmdp"
    latent_dim: int = 50
    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    model_hidden: int = 512
    encoder_lr: float = 1.0e-3
    model_lr: float = 1.0e-3
    model_weight_decay: float = 1.0e-7
    encoder_tau: float = 0.05


@dataclass
class DBCConfig(DeepMDPConfig):
    name: str = "dbc"
    bisim_coef: float = 5.0


class DeepMDPSpec(MethodSpec):
    """DeepMDP for states (``aux=deepmdp``): an encoder in front of both networks."""

    name = "deepmdp"
    Config = DeepMDPConfig
    algorithms = ("sac",)  # its critic trains the encoder
    entry_point = "absmask_rl.methods.auxiliary:LatentMethod"

    @classmethod
    def check(cls, config: DeepMDPConfig, cfg: Any) -> None:
        if cfg.algo.name not in cls.algorithms:
            raise ValueError(
                f"aux={cls.name!r} is invalid: is for SAC (its critic trains the encoder), "
                f"not algo={cfg.algo.name}"
            )
        if cfg.mask.mode != "none":
            raise ValueError(
                f"aux={cls.name!r} is invalid: brings its own encoder in front of both networks: "
                f"use mask=none, not mask={cfg.mask.mode}"
            )
        for key in ("latent_dim", "model_hidden"):
            if getattr(config, key) < 1:
                raise ValueError(
                    f"aux.{key}={shown(getattr(config, key))} is invalid: must be an integer >= 1"
                )
        if not config.hidden_sizes or any(h <= 0 for h in config.hidden_sizes):
            raise ValueError(
                f"aux.hidden_sizes={shown(config.hidden_sizes)} is invalid: must be a list of positive "
                "integers, not empty"
            )
        for key in ("encoder_lr", "model_lr"):
            if _below(getattr(config, key), 0):
                raise ValueError(
                    f"aux.{key}={shown(getattr(config, key))} is invalid: must be a finite number > 0"
                )
        if _below(config.model_weight_decay, 0, strict=False):
            raise ValueError(
                f"aux.model_weight_decay={shown(config.model_weight_decay)} is invalid: "
                "must be a finite number >= 0"
            )
        if not 0 < config.encoder_tau <= 1:
            raise ValueError(f"aux.encoder_tau={shown(config.encoder_tau)} is invalid: must be in (0, 1]")
        if _below(getattr(config, "bisim_coef", 0.0), 0, strict=False):
            raise ValueError(
                f"aux.bisim_coef={shown(config.bisim_coef)} is invalid: must be a finite number >= 0"
            )


class DBCSpec(DeepMDPSpec):
    """DBC for states (``aux=dbc``): DeepMDP's encoder with the bisimulation term."""

    name = "dbc"
    Config = DBCConfig
    entry_point = "absmask_rl.methods.auxiliary:DBC"


SPECS: dict[str, type[MethodSpec]] = {
    "none": NoMaskSpec,
    **{mode: InputMaskSpec for mode in ROUTINGS},
    "madi": MaDiSpec,
    "group_lasso": GroupLassoSpec,
}
AUX_SPECS: dict[str, type[MethodSpec]] = {"deepmdp": DeepMDPSpec, "dbc": DBCSpec}
