"""Group lasso on the first layers' input columns (``mask=group_lasso``, GL): no gate, a sparsity
prior on the weights instead (the penalty's maths and why a subgradient through Adam:
:mod:`absmask_rl.modules.group_lasso`).

Through the protocol: :meth:`GroupLasso.attach` finds the actor's and the Q nets' first-layer
weights among the TorchRL loss's functional parameters (the tensors the optimizers step) and adds
``lam * sum_j ||W[:, j]||_2`` to the loss that trains each; the relevance scores are the column
norms over the largest, per network.
"""

from __future__ import annotations

from torch import nn

from absmask_rl.methods.base import Method
from absmask_rl.methods.specs import GroupLassoConfig, GroupLassoSpec
from absmask_rl.modules import group_lasso


class GroupLasso(GroupLassoSpec, Method):
    def __init__(self, config: GroupLassoConfig, context) -> None:
        super().__init__(config, context)
        self._penalties = {}

    def attach(self, loss: nn.Module) -> None:
        n, lam = self.context.n_inputs, self.config.lam
        actor = group_lasso.first_layer_weight(loss.actor_network_params)
        critic = group_lasso.first_layer_weight(loss.qvalue_network_params)
        self._penalties = {
            "actor": lambda: group_lasso.penalty(actor, n, lam),
            "critic": lambda: group_lasso.penalty(critic, n, lam),
        }
        self.relevance = {
            "actor": lambda: group_lasso.relevance(actor, n),
            "critic": lambda: group_lasso.relevance(critic, n),
        }

    def penalty(self, loss: str):
        return self._penalties[loss]() if loss in self._penalties else None
