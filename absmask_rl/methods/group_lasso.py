"""Group lasso on the first layers' input columns (``mask=group_lasso``, GL): no gate, a sparsity
prior on the weights instead (the penalty's maths, why a subgradient through Adam and why each
column is weighted by its input's scale: :mod:`absmask_rl.modules.group_lasso`).

Through the protocol: :meth:`GroupLasso.attach` finds the actor's and the Q nets' first-layer
weights among the TorchRL loss's functional parameters (the tensors the optimizers step) and adds
``lam * sum_j sd_j ||W[:, j]||_2`` to the loss that trains each; :meth:`GroupLasso.before_critic`
measures ``sd_j`` on the update's batch (per seed: a seed's penalty never sees another's inputs);
the relevance scores are the weighted column norms over the largest, per network. The last
batch's ``sd`` is checkpointed, so a resumed run records the scores it would have.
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


class GroupLasso(GroupLassoSpec, Method):
    def __init__(self, config: GroupLassoConfig, context) -> None:
        super().__init__(config, context)
        self._penalties = {}
        scaled = config.scale == "std"  # ones until the first batch: the unweighted scores
        shape = (context.n_seeds, context.n_inputs)
        self.scale = torch.ones(shape, device=context.device) if scaled else None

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

    def penalty(self, loss: str):
        return self._penalties[loss]() if loss in self._penalties else None

    def state_dict(self) -> dict[str, dict[str, Tensor]]:
        return {} if self.scale is None else {SCALE: {"sd": self.scale}}

    def seed_state_dict(self, k: int) -> dict[str, dict[str, Tensor]]:
        return {} if self.scale is None else {SCALE: {"sd": self.scale[k : k + 1].clone()}}

    def load_state_dict(self, state: Mapping[str, Mapping[str, Tensor]]) -> None:
        if self.scale is not None and SCALE in state:  # a checkpoint from before: ones
            self.scale.copy_(state[SCALE]["sd"])
