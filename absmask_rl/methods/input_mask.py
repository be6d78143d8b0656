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

from absmask_rl.methods.base import Method, MethodContext, routed_views
from absmask_rl.methods.specs import ROUTINGS, InputMaskConfig, InputMaskSpec, NoMaskSpec
from absmask_rl.modules.mask import InputMask, StochasticGates


class NoMask(NoMaskSpec, Method):
    """``mask=none``: every input reaches both networks (the protocol's defaults)."""


class InputMaskMethod(InputMaskSpec, Method):
    """One learnable gate per (seed, input), routed as ``mode`` says (:data:`ROUTINGS`)."""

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
