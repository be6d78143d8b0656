"""MaDi (Grooten et al. 2023), the paper's -M baseline, for states: ``mask=madi``.

A state-conditioned mask ``M(s) * s`` (:class:`~absmask_rl.modules.madi.Masker`), trained by the
critic loss only, as in MaDi; the actor acts on ``M(s).detach() * s``; the critics, their targets
and the actor all apply the same current masker. Its parameters are the ``"madi"`` mask's, stepped
by the critic's Adam (a parameter group of their own when ``mask.lr`` differs from the critic's).
Its recorded ``alpha`` is the mean gate over the states it gated, with their spread beside it
(:class:`~absmask_rl.modules.madi.GateRecord`, kept by the actor's view).
"""

from __future__ import annotations

from absmask_rl.methods.base import Method, MethodContext
from absmask_rl.methods.specs import MaDiConfig, MaDiSpec
from absmask_rl.modules.madi import NAME, WINDOWS, GateRecord, Masker, MaskerInput
from absmask_rl.modules.networks import activation_class


class MaDi(MaDiSpec, Method):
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
