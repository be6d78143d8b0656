"""Group lasso on the first layers' input columns (``mask=group_lasso``, GL): no gate, a sparsity
prior on the weights instead (the penalty's maths, why a subgradient through Adam and why the
inputs are standardised: :mod:`absmask_rl.modules.group_lasso`).

Through the protocol: :meth:`GroupLasso.attach` finds the actor's and the Q nets' first-layer
weights among the TorchRL loss's functional parameters (the tensors the optimizers step) and adds
``lam * sum_j ||W[:, j]||_2`` to the loss that trains each; the relevance scores are the column
norms over the largest, per network. By default (``mask.scale=standardised``) the actor and the
critics read standardised inputs: one
:class:`~absmask_rl.modules.group_lasso.StandardisedInput` view, measured by
:meth:`GroupLasso.before_critic` on the first update's batch (per seed: a seed's units never see
another's inputs), then fixed and checkpointed with its flag. Under ``mask.scale=std`` the
networks read raw inputs, ``before_critic`` measures ``sd_j`` on every update's batch, and the
penalty and scores weight column ``j`` by it; the last batch's ``sd`` is checkpointed, so a
resumed run records the scores it would have.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from absmask_rl.methods.base import Method
from absmask_rl.methods.specs import GroupLassoConfig, GroupLassoSpec
from absmask_rl.modules import group_lasso

SCALE = "input_scale"  # its entry in the method's state
STANDARDISED = "standardised_input"


class GroupLasso(GroupLassoSpec, Method):
    def __init__(self, config: GroupLassoConfig, context) -> None:
        super().__init__(config, context)
        self._penalties = {}
        scaled = config.scale == "std"  # ones until the first batch: the unweighted scores
        shape = (context.n_seeds, context.n_inputs)
        self.scale = torch.ones(shape, device=context.device) if scaled else None
        self.inputs = None
        self.measured = False  # a Python flag: no host sync on the update's hot path
        if config.scale == "standardised":
            self.inputs = group_lasso.StandardisedInput(*shape, device=context.device)
            self.actor_view = self.critic_view = self.inputs

    def attach(self, loss: nn.Module) -> None:
        n, lam = self.context.n_inputs, self.config.lam
        actor = group_lasso.first_layer_weight(loss.actor_network_params)
        critic = group_lasso.first_layer_weight(loss.qvalue_network_params)
        self._penalties = {
            "actor": lambda: group_lasso.penalty(actor, n, lam, self.scale),
            "critic": lambda: group_lasso.penalty(critic, n, lam, self.scale),
        }
        self.relevance = {
            "actor": lambda: group_lasso.relevance(actor, n, self.scale),
            "critic": lambda: group_lasso.relevance(critic, n, self.scale),
        }

    def before_critic(self, batch: TensorDictBase) -> None:
        if self.scale is not None:
            self.scale.copy_(group_lasso.input_scale(batch.get("observation")))  # in place: live state
        elif self.inputs is not None and not self.measured:
            self.inputs.measure(batch.get("observation"))
            self.measured = True

    def penalty(self, loss: str):
        return self._penalties[loss]() if loss in self._penalties else None

    def _moments(self) -> dict[str, Tensor]:
        measured = torch.full((self.inputs.mean.shape[0],), self.measured, device=self.inputs.mean.device)
        return {"mean": self.inputs.mean, "sd": self.inputs.sd, "measured": measured}

    def state_dict(self) -> dict[str, dict[str, Tensor]]:
        if self.inputs is not None:
            return {STANDARDISED: self._moments()}
        return {} if self.scale is None else {SCALE: {"sd": self.scale}}

    def seed_state_dict(self, k: int) -> dict[str, dict[str, Tensor]]:
        state = self.state_dict()
        return {
            name: {key: t[k : k + 1].clone() for key, t in entry.items()} for name, entry in state.items()
        }

    def load_state_dict(self, state: Mapping[str, Mapping[str, Tensor]]) -> None:
        if self.scale is not None:
            self.scale.copy_(state[SCALE]["sd"])
        if self.inputs is not None:
            entry = state[STANDARDISED]
            self.inputs.mean.copy_(entry["mean"])
            self.inputs.sd.copy_(entry["sd"])
            self.measured = bool(entry["measured"].all())  # once, at load: not on the hot path
