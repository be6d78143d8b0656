"""The paper's input mask (§4), its four routings, and the full agent: ``mask=none|critic|actor|
separate|shared``, with the sigmoid gates of the paper or stochastic gates (``mask=stg``).

- ``none``: no mask (the "Full" baseline, -D; the oracle, -O, with ``distractors=none``).
- ``critic``: one mask, trained by the critic loss; the actor sees it detached (-C).
- ``actor``: one mask, trained by the actor loss; the critics see it detached (-A).
- ``separate``: an actor mask and a critic mask, each trained by its own loss (-AC).
- ``shared``: one mask trained by both losses (the ablation that degenerates for SAC, §5.2).

``gate=sigmoid``: ``alpha = sigmoid(temperature * phi)`` (:class:`InputMask`); ``gate=stg``:
stochastic gates of ``sigma`` with ``lam`` times their expected number of open gates added to the
loss that trains them (:class:`StochasticGates`, SAC and TD3: their updates sample the gates).
"""

from __future__ import annotations

from dataclasses import dataclass

from absmask_rl.methods.base import Method, MethodConfig, MethodContext, routed_views, shown
from absmask_rl.modules.mask import InputMask, StochasticGates

GATES = ("sigmoid", "stg")
ROUTINGS = {  # mode -> loss -> the masks its gradient reaches
    "critic": {"critic": ["critic"]},
    "actor": {"actor": ["actor"]},
    "shared": {"critic": ["shared"], "actor": ["shared"]},
    "separate": {"actor": ["actor"], "critic": ["critic"]},
}


class NoMask(Method):
    """``mask=none``: every input reaches both networks (the protocol's defaults)."""

    name = "none"


@dataclass
class InputMaskConfig(MethodConfig):
    mode: str = "critic"
    temperature: float = 1.0  # alpha = sigmoid(temperature * phi), > 0
    init: float = 0.0  # initial phi (alpha = 0.5); stochastic gates: initial mu
    lr: float | None = None  # null: the lr of the optimizer that steps the mask
    gate: str = "sigmoid"  # sigmoid | stg
    sigma: float = 0.5  # stochastic gates' noise scale
    lam: float = 0.0  # stochastic gates' penalty weight


class InputMaskMethod(Method):
    """One learnable gate per (seed, input), routed as ``mode`` says (:data:`ROUTINGS`)."""

    name = "critic"
    Config = InputMaskConfig

    def __init__(self, config: InputMaskConfig, context: MethodContext) -> None:
        super().__init__(config, context)
        routing = ROUTINGS[config.mode]
        names = ["actor", "critic"] if config.mode == "separate" else [config.mode]
        self.masks = {name: self._new_mask() for name in names}
        self.trained_by = {loss: list(masks) for loss, masks in routing.items()}
        actor, critic = ("actor", "critic") if config.mode == "separate" else (names[0], names[0])
        self.actor_view, self.critic_view = routed_views(self.masks, self.trained_by, actor, critic)

    def _new_mask(self) -> InputMask:
        c, ctx = self.config, self.context
        if c.gate == "stg":
            return StochasticGates(ctx.n_inputs, c.sigma, c.lam, c.init, ctx.n_seeds).to(ctx.device)
        return InputMask(ctx.n_inputs, c.temperature, c.init, ctx.n_seeds).to(ctx.device)

    @classmethod
    def check(cls, config: InputMaskConfig, cfg) -> None:
        super().check(config, cfg)
        if config.gate not in GATES:
            raise ValueError(f"mask.gate={shown(config.gate)} is invalid: must be one of {GATES}")
        if config.gate == "sigmoid":
            if config.temperature <= 0:
                raise ValueError(
                    f"mask.temperature={shown(config.temperature)} is invalid: must be a number > 0"
                )
        else:
            if cfg.algo.family != "off_policy":
                raise ValueError(
                    f"mask.gate={shown(config.gate)} is invalid: is for SAC and TD3 (their updates sample "
                    f"the gates and add the penalty), not algo={cfg.algo.name}"
                )
            if config.sigma <= 0:
                raise ValueError(f"mask.sigma={shown(config.sigma)} is invalid: must be a number > 0")
            if config.lam < 0:
                raise ValueError(f"mask.lam={shown(config.lam)} is invalid: must be a number >= 0")
        if config.lr is not None and config.lr <= 0:
            raise ValueError(f"mask.lr={shown(config.lr)} is invalid: must be null or a number > 0")
