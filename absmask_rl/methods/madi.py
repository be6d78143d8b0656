"""MaDi (Grooten et al. 2023), the paper's -M baseline, for states: ``mask=madi``.

A state-conditioned mask ``M(s) * s`` (:class:`~absmask_rl.modules.madi.Masker`), trained by the
critic loss only, as in MaDi; the actor acts on ``M(s).detach() * s``; the critics, their targets
and the actor all apply the same current masker. Its parameters are the ``"madi"`` mask's, stepped
by the critic's Adam (a parameter group of their own when ``mask.lr`` differs from the critic's).
Its recorded ``alpha`` is the mean gate over the states it gated, with their spread beside it
(:class:`~absmask_rl.modules.madi.GateRecord`, kept by the actor's view).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from absmask_rl.methods.base import Method, MethodConfig, MethodContext, shown
from absmask_rl.modules.madi import NAME, WINDOWS, GateRecord, Masker, MaskerInput
from absmask_rl.modules.networks import ACTIVATIONS, activation_class


@dataclass
class MaDiConfig(MethodConfig):
    mode: str = NAME
    hidden_sizes: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "relu"
    lr: float | None = None  # null: the critic's lr (MaDi's masker uses the critic's)


class MaDi(Method):
    name = NAME
    Config = MaDiConfig
    algorithms = ("sac", "td3")
    requires = "MaDi's masker is trained by a Q critic"

    def __init__(self, config: MaDiConfig, context: MethodContext) -> None:
        super().__init__(config, context)
        n = context.n_inputs
        act = activation_class(config.activation)
        masker = Masker(n, config.hidden_sizes, act, context.generators, context.device)
        self.masks = {NAME: masker}
        records = {w: GateRecord(masker.n_seeds, n) for w in WINDOWS}
        self.actor_view = MaskerInput(masker, True, records)
        self.critic_view = MaskerInput(masker, detach=False)
        self.trained_by = {"critic": [NAME]}

    @classmethod
    def check(cls, config: MaDiConfig, cfg) -> None:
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
        if config.lr is not None and config.lr <= 0:
            raise ValueError(f"mask.lr={shown(config.lr)} is invalid: must be null or a number > 0")
