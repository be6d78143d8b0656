"""PPO with the input mask, through TorchRL's ``ClipPPOLoss`` and ``GAE`` (Appendix C.2).

Separate 64-64 Tanh actor and critic with orthogonal initialisation, a state-independent log-std
Gaussian policy whose sampled action is clipped to the bounds by the env (the agent keeps the
sample for its log-probability), one Adam for everything with the lr annealed linearly to 0 over
the whole budget. One backward of the summed PPO loss trains every mask: the routing of §4 is
entirely in which view is detached (``mask=shared``, the paper's PPO default, trains one mask
through both terms; there is no actor-through-critic term in PPO to keep out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule, TensorDictSequential
from torch import Tensor, nn
from torch.nn.utils import clip_grad_norm_
from torch.optim import Adam
from torch.optim.lr_scheduler import LambdaLR
from torchrl.envs import EnvBase
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from absmask_rl.algos.optimizers import adam_with_masks, trainable
from absmask_rl.envs.normalization import ReturnScaling, observation_normalization
from absmask_rl.modules.mask import MaskRouting
from absmask_rl.modules.networks import activation_class, prepend

LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy")


@dataclass
class PPOAgent:
    policy: ProbabilisticActor
    critic: TensorDictSequential
    loss: ClipPPOLoss
    advantage: GAE
    optimizer: Adam
    scheduler: LambdaLR
    params: list[Tensor]
    masks: MaskRouting
    max_grad_norm: float | None

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One minibatch step of the clipped PPO loss; the lr schedule advances by one step."""
        losses = self.loss(batch)
        total = sum(losses[k] for k in LOSS_KEYS if k in losses.keys())
        self.optimizer.zero_grad(set_to_none=True)
        total.backward(inputs=self.params)
        if self.max_grad_norm is not None:
            clip_grad_norm_(self.params, self.max_grad_norm)
        self.optimizer.step()
        self.scheduler.step()
        # [1]: the metrics of a batch of one seed, as the off-policy agents return them.
        return losses.select(*LOSS_KEYS, "entropy", "clip_fraction", strict=False).detach().unsqueeze(0)

    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "masks": self.masks.state_dict(),
            "optimizers": {"adam": self.optimizer.state_dict()},
            "scheduler": self.scheduler.state_dict(),
        }

    def seed_state_dict(self, k: int) -> dict:
        """The state of seed ``k`` (``k = 0``: a PPO job trains one seed)."""
        if k != 0:
            raise IndexError(f"a PPO job trains one seed, there is no seed index {k}")
        return self.state_dict()

    def load_seed_state_dicts(self, states: list[dict]) -> None:
        (state,) = states
        self.loss.load_state_dict(state["loss"])
        self.masks.load_state_dict(state["masks"])
        self.optimizer.load_state_dict(state["optimizers"]["adam"])
        self.scheduler.load_state_dict(state["scheduler"])


def orthogonal_mlp(
    in_features: int, out_features: int, algo: DictConfig, last_std: float, device: str
) -> MLP:
    """Tanh MLP with orthogonal weights (gain sqrt 2; ``last_std`` for the output layer), zero bias."""
    net = MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=list(algo.hidden_sizes),
        activation_class=activation_class(algo.activation),
        device=device,
    )
    layers = [m for m in net.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(layers):
        nn.init.orthogonal_(layer.weight, gain=last_std if i == len(layers) - 1 else math.sqrt(2))
        nn.init.zeros_(layer.bias)
    return net


def make_ppo(algo: DictConfig, masks: MaskRouting, env: EnvBase, device: str, total_frames: int) -> PPOAgent:
    """PPO of Appendix C.2 for ``env``'s observation and action specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched.to(device)
    action_dim = action_spec.shape[-1]
    actor_body = TensorDictModule(
        nn.Sequential(
            orthogonal_mlp(obs_dim, action_dim, algo, 0.01, device),
            AddStateIndependentNormalScale(action_dim, init_value=algo.init_log_std, device=device),
        ),
        in_keys=[masks.actor_in_key],
        out_keys=["loc", "scale"],
    )
    policy = ProbabilisticActor(
        prepend(masks.actor_module(), actor_body),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=IndependentNormal,
        return_log_prob=True,
        default_interaction_type="random",
    )
    critic = prepend(
        masks.critic_module(),
        ValueOperator(orthogonal_mlp(obs_dim, 1, algo, 1.0, device), in_keys=[masks.critic_in_key]),
    )
    loss = ClipPPOLoss(
        policy,
        critic,
        clip_epsilon=algo.clip_epsilon,
        clip_value=algo.clip_value,
        entropy_bonus=algo.entropy_coeff > 0,
        entropy_coeff=algo.entropy_coeff,  # explicit: None would mean 0.01 in TorchRL 0.15
        critic_coeff=algo.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=algo.normalize_advantage,
    )
    advantage = GAE(gamma=algo.gamma, lmbda=algo.gae_lambda, value_network=critic, average_gae=False)
    masks_params = [m.phi for m in masks.masks.values()]
    params = trainable(loss.actor_network_params) + trainable(loss.critic_network_params)
    optimizer = adam_with_masks(params, algo.lr, masks_params, masks.lr)
    total_updates = num_rollouts(total_frames, algo.frames_per_batch) * algo.epochs * algo.num_minibatches
    anneal = (lambda step: max(0.0, 1.0 - step / total_updates)) if algo.anneal_lr else (lambda step: 1.0)
    scheduler = LambdaLR(optimizer, anneal)
    return PPOAgent(
        policy,
        critic,
        loss,
        advantage,
        optimizer,
        scheduler,
        params + masks_params,
        masks,
        algo.max_grad_norm,
    )


def num_rollouts(total_frames: int, frames_per_batch: int) -> int:
    """Rollouts in the budget (the collector rounds ``total_frames`` up to whole rollouts)."""
    return -(-total_frames // frames_per_batch)


def env_options(algo: DictConfig, evaluation: bool = False) -> dict:
    """PPO's env options (``make_env`` keywords): normalisation before the distractors, action
    clipping, return scaling. The evaluation env gets its own observation normaliser, loaded with
    the training statistics before each evaluation, and no reward scaling."""
    relevant = observation_normalization(algo.obs_clip) if algo.normalize_observations else []
    reward = (
        [ReturnScaling(algo.gamma, algo.reward_clip)] if algo.normalize_rewards and not evaluation else []
    )
    return {"relevant_transforms": relevant, "clip_actions": True, "reward_transforms": reward}
