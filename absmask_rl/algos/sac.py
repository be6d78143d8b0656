"""Soft Actor-Critic with the input mask, through TorchRL's ``SACLoss`` (Appendix C.1).

``make_sac`` builds networks, loss, target updater and optimizers from ``cfg.algo``;
``SACAgent.update`` is one gradient step of each loss on one replay batch. Each loss's backward is
restricted to the parameters it trains (``backward(inputs=...)``), which is how the mask's gradient
routing of §4 is enforced: in ``mask=critic`` the actor loss, whose ``Q(alpha * s, pi(s))`` term
would otherwise reach the mask, leaves it untouched.
"""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import DictConfig
from tensordict import TensorDictBase
from torch import Tensor
from torch.nn.utils import clip_grad_norm_
from torch.optim import Adam
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from absmask_rl.algos.optimizers import adam_with_masks, trainable
from absmask_rl.modules.mask import MaskRouting
from absmask_rl.modules.networks import make_gaussian_actor, make_q_networks


@dataclass
class SACAgent:
    """Everything one SAC update touches; ``policy`` is the (masked) actor used to act."""

    policy: ProbabilisticActor
    loss: SACLoss
    target_updater: SoftUpdate
    optimizers: dict[str, Adam]
    trained: dict[str, list[Tensor]]
    masks: MaskRouting
    max_grad_norm: float | None

    LOSS_KEYS = {"critic": "loss_qvalue", "actor": "loss_actor", "alpha": "loss_alpha"}
    CLIPPED = ("critic", "actor")

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One step of critic, actor and entropy coefficient on ``batch``; returns detached metrics."""
        losses = self.loss(batch)
        for optimizer in self.optimizers.values():
            optimizer.zero_grad(set_to_none=True)
        # All backwards before any step: the actor loss reads (detached views of) the critic params.
        for name, key in self.LOSS_KEYS.items():
            losses[key].backward(inputs=self.trained[name])
        for name, optimizer in self.optimizers.items():
            if self.max_grad_norm is not None and name in self.CLIPPED:
                clip_grad_norm_([p for g in optimizer.param_groups for p in g["params"]], self.max_grad_norm)
            optimizer.step()
        self.target_updater.step()
        return losses.detach()

    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "masks": self.masks.state_dict(),
            "optimizers": {k: v.state_dict() for k, v in self.optimizers.items()},
        }


def make_sac(algo: DictConfig, masks: MaskRouting, env: EnvBase, device: str) -> SACAgent:
    """SAC of Appendix C.1 for ``env``'s observation and action specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched.to(device)
    policy = make_gaussian_actor(
        obs_dim,
        action_spec,
        algo.hidden_sizes,
        algo.activation,
        masks.actor_in_key,
        masks.actor_module(),
        device=device,
    )
    q_nets = make_q_networks(
        obs_dim, action_spec.shape[-1], algo, masks.critic_in_key, masks.critic_module(), device
    )
    loss = SACLoss(
        policy,
        q_nets,
        num_qvalue_nets=algo.num_q_nets,
        loss_function="l2",
        alpha_init=algo.alpha_init,
        target_entropy=algo.target_entropy,
        action_spec=action_spec,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=algo.gamma)
    target_updater = SoftUpdate(loss, tau=algo.tau)

    actor_params = trainable(loss.actor_network_params)
    critic_params = trainable(loss.qvalue_network_params)
    # One forward, all backwards, then all steps (as TorchRL's SAC example): a mask trained by both
    # losses (mask=shared) gets the sum of both gradients and is stepped once, by the critic optimizer.
    critic_masks = masks.trained_parameters("critic")
    actor_masks = [p for p in masks.trained_parameters("actor") if all(p is not q for q in critic_masks)]
    optimizers = {
        "critic": adam_with_masks(critic_params, algo.critic_lr, critic_masks, masks.lr),
        "actor": adam_with_masks(actor_params, algo.actor_lr, actor_masks, masks.lr),
        "alpha": Adam([loss.log_alpha], lr=algo.alpha_lr, foreach=True),
    }
    trained = {
        "critic": critic_params + masks.trained_parameters("critic"),
        "actor": actor_params + masks.trained_parameters("actor"),
        "alpha": [loss.log_alpha],
    }
    return SACAgent(policy, loss, target_updater, optimizers, trained, masks, algo.max_grad_norm)
