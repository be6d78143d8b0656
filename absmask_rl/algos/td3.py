"""TD3 with the input mask, through TorchRL's ``TD3Loss`` (Appendix C.3).

``TD3Agent.update`` is Fujimoto et al.'s schedule: the critics every update; the actor *and* the
target networks every ``policy_delay``-th update, the actor loss computed with the freshly updated
critic. Each backward is restricted to the parameters its loss trains, so a mask trained by one
loss never receives the other's gradient; with ``mask=shared`` the mask is in both optimizers and
each loss steps it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import Tensor
from torch.nn.utils import clip_grad_norm_
from torch.optim import Adam
from torchrl.envs import EnvBase
from torchrl.modules import MLP, AdditiveGaussianModule, TanhModule
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from absmask_rl.algos.optimizers import adam_with_masks, trainable
from absmask_rl.modules.mask import MaskRouting
from absmask_rl.modules.networks import activation_class, make_q_networks, prepend


@dataclass
class TD3Agent:
    """``policy`` adds exploration noise; under ``ExplorationType.DETERMINISTIC`` it is the bare actor."""

    policy: TensorDictSequential
    loss: TD3Loss
    target_updater: SoftUpdate
    optimizers: dict[str, Adam]
    trained: dict[str, list[Tensor]]
    masks: MaskRouting
    policy_delay: int
    max_grad_norm: float | None
    updates: int = 0
    last_actor_loss: Tensor | None = None

    def _step(self, name: str, loss: Tensor) -> None:
        optimizer = self.optimizers[name]
        optimizer.zero_grad(set_to_none=True)
        loss.backward(inputs=self.trained[name])
        if self.max_grad_norm is not None:
            clip_grad_norm_([p for g in optimizer.param_groups for p in g["params"]], self.max_grad_norm)
        optimizer.step()

    def update_critic(self, batch: TensorDictBase) -> Tensor:
        loss, _ = self.loss.value_loss(batch)
        self._step("critic", loss)
        return loss.detach()

    def update_actor(self, batch: TensorDictBase) -> Tensor:
        loss, _ = self.loss.actor_loss(batch)
        self._step("actor", loss)
        return loss.detach()

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One critic step; every ``policy_delay``-th call also an actor step and a target update."""
        self.updates += 1
        loss_qvalue = self.update_critic(batch)
        if self.updates % self.policy_delay == 0:
            self.last_actor_loss = self.update_actor(batch)
            self.target_updater.step()
        elif self.last_actor_loss is None:
            self.last_actor_loss = torch.zeros_like(loss_qvalue)  # on the loss's device
        # loss_actor: the most recent actor loss (the actor is not updated at every call).
        return TensorDict(loss_qvalue=loss_qvalue, loss_actor=self.last_actor_loss)

    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "masks": self.masks.state_dict(),
            "optimizers": {k: v.state_dict() for k, v in self.optimizers.items()},
            "updates": self.updates,
        }


def make_deterministic_actor(
    obs_dim: int, action_spec, algo: DictConfig, in_key: str, mask: TensorDictModuleBase | None, device: str
) -> TensorDictSequential:
    """``a = tanh(MLP(s))`` scaled to the action bounds."""
    net = MLP(
        in_features=obs_dim,
        out_features=action_spec.shape[-1],
        num_cells=list(algo.hidden_sizes),
        activation_class=activation_class(algo.activation),
        device=device,
    )
    return prepend(
        mask,
        TensorDictModule(net, in_keys=[in_key], out_keys=["param"]),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec),
    )


def make_td3(algo: DictConfig, masks: MaskRouting, env: EnvBase, device: str) -> TD3Agent:
    """TD3 of Appendix C.3 for ``env``'s observation and action specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched.to(device)
    actor = make_deterministic_actor(
        obs_dim, action_spec, algo, masks.actor_in_key, masks.actor_module(), device
    )
    q_nets = make_q_networks(
        obs_dim, action_spec.shape[-1], algo, masks.critic_in_key, masks.critic_module(), device
    )
    loss = TD3Loss(
        actor,
        q_nets,
        action_spec=action_spec,
        num_qvalue_nets=algo.num_q_nets,
        policy_noise=algo.target_noise,
        noise_clip=algo.target_noise_clip,
        loss_function="l2",
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=algo.gamma)
    target_updater = SoftUpdate(loss, tau=algo.tau)
    exploration = AdditiveGaussianModule(
        action_spec,
        sigma_init=algo.exploration_noise,
        sigma_end=algo.exploration_noise,
        annealing_num_steps=1,
        safe=True,
        device=device,
    )
    policy = TensorDictSequential(actor, exploration)

    actor_params = trainable(loss.actor_network_params)
    critic_params = trainable(loss.qvalue_network_params)
    critic_masks, actor_masks = masks.trained_parameters("critic"), masks.trained_parameters("actor")
    optimizers = {
        "critic": adam_with_masks(critic_params, algo.critic_lr, critic_masks, masks.lr),
        "actor": adam_with_masks(actor_params, algo.actor_lr, actor_masks, masks.lr),
    }
    trained = {"critic": critic_params + critic_masks, "actor": actor_params + actor_masks}
    return TD3Agent(
        policy, loss, target_updater, optimizers, trained, masks, algo.policy_delay, algo.max_grad_norm
    )
