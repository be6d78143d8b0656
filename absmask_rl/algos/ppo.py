"""PPO with the input mask, through TorchRL's ``ClipPPOLoss`` and ``GAE`` (Appendix C.2), for a
batch of K independent seeds at once.

Separate 64-64 Tanh actor and critic with orthogonal initialisation, a state-independent log-std
Gaussian policy whose sampled action is clipped to the bounds by the env (the agent keeps the
sample for its log-probability), one Adam for everything with the lr annealed linearly to 0 over
the whole budget. One backward of the summed PPO loss trains every mask: the routing of §4 is
entirely in which view is detached (``mask=shared``, the paper's PPO default, trains one mask
through both terms; there is no actor-through-critic term in PPO to keep out).

Seed batching, as SAC's and TD3's (:mod:`absmask_rl.algos.sac`): seed-batched networks and
log-std, a ``[K, T]`` rollout and ``[K, B]`` minibatches, TorchRL's ``ClipPPOLoss`` with
``reduction="none"``, each seed's loss its own mean over ``B``, their sum backpropagated once. What
TorchRL would share across the batch is kept per seed: advantage standardisation
(``normalize_advantage_exclude_dims=(0,)``), the policy's sampling noise (:class:`SeedNormal`,
each seed's exploration stream), minibatch permutations (:class:`SeedMinibatches`), gradient
clipping (:func:`clip_grad_norm_per_seed`), and in the env the observation and return
statistics (:mod:`absmask_rl.envs.env`). The lr schedule is the same function of the
update count for every seed, and Adam is elementwise, so one optimizer serves the batch.
``batch_seeds=1`` is the same code with K = 1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import Tensor, nn
from torch.optim import Adam
from torch.optim.lr_scheduler import LambdaLR
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from absmask_rl.algos import seed_state
from absmask_rl.algos.divergence import SeedHealth, per_seed_grad_norms
from absmask_rl.algos.minibatches import SeedMinibatches
from absmask_rl.algos.optimizers import adam_with_masks, clip_grad_norm_per_seed, trainable
from absmask_rl.envs.env import ReturnScaling, observation_normalization
from absmask_rl.methods.base import AgentParts, Method
from absmask_rl.modules.networks import activation_class, prepend
from absmask_rl.modules.seed_batched import SeedBatchedLogStd, SeedBatchedMLP, orthogonal_
from absmask_rl.modules.seed_noise import SeedNoise, SeedNormal

LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy")


class SeedBatchedClipPPOLoss(ClipPPOLoss):
    """TorchRL's ``ClipPPOLoss``, unchanged, that also gives each seed's clip fraction: TorchRL
    reports one fraction for the whole minibatch, so the log-weights of the latest call are kept
    (until the next) and :meth:`seed_clip_fraction` reduces them per seed."""

    _log_weights: Tensor | None = None

    def _log_weight(self, tensordict: TensorDictBase, adv_shape: torch.Size):
        out = super()._log_weight(tensordict, adv_shape)
        self._log_weights = out[0].detach()
        return out

    def seed_clip_fraction(self) -> Tensor:
        lw = self._log_weights
        clipped = (lw.clamp(*self._clip_bounds) != lw).to(lw.dtype)
        return clipped.reshape(lw.shape[0], -1).mean(-1)


@dataclass
class PPOAgent:
    """Everything a PPO update touches, for K seeds. ``policy`` acts (samples per seed) and is
    evaluated (its deterministic action, the mean); ``params`` are the optimizer's tensors in its
    order, ``seed_dims`` their seed dimensions (all 0)."""

    policy: ProbabilisticActor
    critic: TensorDictSequential
    loss: SeedBatchedClipPPOLoss
    advantage: GAE
    optimizer: Adam
    scheduler: LambdaLR
    params: list[Tensor]
    seed_dims: list[int]
    method: Method
    max_grad_norm: float | None
    noise: SeedNoise
    minibatches: SeedMinibatches
    health: SeedHealth | None = None  # built from the K seeds and the device

    def __post_init__(self) -> None:
        if self.health is None:
            self.health = SeedHealth(self.n_seeds, self.params[0].device)

    @property
    def n_seeds(self) -> int:
        return self.noise.n_seeds

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One minibatch step of the clipped PPO loss of every seed (``batch`` is ``[K, B]``); the
        lr schedule advances by one step. A seed whose loss or gradient is not finite is not
        stepped (:class:`~absmask_rl.algos.divergence.SeedHealth`). Returns detached ``[K]``
        metrics."""
        k = self.n_seeds
        out = self.loss(batch)
        losses = {name: out[name].reshape(k, -1).mean(-1) for name in LOSS_KEYS if name in out.keys()}
        self.optimizer.zero_grad(set_to_none=True)
        total = sum(losses.values())
        for name in ("actor", "critic"):  # a method's penalties (none of the paper's masks has one)
            penalty = self.method.penalty(name)
            if penalty is not None:
                total = total + penalty
        total.sum().backward(inputs=self.params)
        if self.max_grad_norm is not None:
            norm = clip_grad_norm_per_seed(self.params, self.seed_dims, self.max_grad_norm)
        else:
            norm = per_seed_grad_norms(self.params, self.seed_dims, k)
        self.health.guard(total.detach(), [norm], [(self.optimizer, self.seed_dims)])  # no step if diverged
        self.optimizer.step()
        self.scheduler.step()
        self.health.hold()
        metrics = {name: v.detach() for name, v in losses.items()}
        if "loss_entropy" in losses:  # loss_entropy = -coeff * entropy, per sample
            metrics["entropy"] = -metrics["loss_entropy"] / self.loss.entropy_coeff
        metrics["clip_fraction"] = self.loss.seed_clip_fraction()
        return TensorDict(metrics, batch_size=[k])

    def freeze(self, k: int, info: dict) -> None:
        """Seed ``k`` diverged: its state stops changing (:mod:`absmask_rl.algos.divergence`)."""
        seed_state.freeze(self, k, info, {"adam": self.optimizer}, {"adam": self.seed_dims})

    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "masks": self.method.state_dict(),
            "optimizers": {"adam": self.optimizer.state_dict()},
            "scheduler": self.scheduler.state_dict(),
        }

    def seed_state_dict(self, k: int) -> dict:
        """Seed ``k``'s state, as the same agent run alone would hold it (every seed-batched
        tensor leads with the seed dimension; the schedule's state is the same for every seed)."""
        return {
            "loss": seed_state.loss_state(self.loss.state_dict(), k),
            "masks": self.method.seed_state_dict(k),
            "optimizers": {"adam": seed_state.optimizer_state(self.optimizer, self.seed_dims, k)},
            "scheduler": self.scheduler.state_dict(),
            "minibatches": self.minibatches.seed_state(k),
            "diverged": self.health.seed_state(k),
        }

    def load_seed_state_dicts(self, states: list[dict]) -> None:
        self.loss.load_state_dict(seed_state.join_loss_states([s["loss"] for s in states]))
        seed_state.load_mask_states(self.method, states)
        adam = [s["optimizers"]["adam"] for s in states]
        self.optimizer.load_state_dict(seed_state.join_optimizer_states(adam, self.seed_dims))
        self.scheduler.load_state_dict(states[0]["scheduler"])
        self.minibatches.load_seed_states([s["minibatches"] for s in states])
        seed_state.refreeze(self, states)


def orthogonal_mlp(
    in_features: int,
    out_features: int,
    algo: DictConfig,
    last_gain: float,
    generators: Sequence[torch.Generator],
    device: str,
) -> SeedBatchedMLP:
    """One Tanh MLP per seed with orthogonal weights (gain sqrt 2; ``last_gain`` for the output
    layer) from each seed's generator, and zero biases."""
    net = SeedBatchedMLP(
        in_features, out_features, algo.hidden_sizes, activation_class(algo.activation), generators, device
    )
    return orthogonal_(net, last_gain, generators)


def make_ppo(
    algo: DictConfig,
    method: Method,
    env: EnvBase,
    device: str,
    total_frames: int,
    init: Sequence[torch.Generator],
    noise: SeedNoise,
    minibatch_generators: Sequence[torch.Generator],
) -> PPOAgent:
    """PPO of Appendix C.2 for ``env``'s observation and action specs, one agent per seed:
    weights from ``init`` (actor, then critic), sampling noise from ``noise``, minibatch
    permutations from ``minibatch_generators`` (one of each per seed)."""
    n_seeds = len(init)
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched.to(device)
    action_dim = action_spec.shape[-1]
    method.setup(AgentParts(obs_dim, action_dim, init, noise, None, algo.gamma, device))
    obs_dim = method.input_dim(obs_dim)
    actor_body = TensorDictModule(
        nn.Sequential(
            orthogonal_mlp(obs_dim, action_dim, algo, 0.01, init, device),
            SeedBatchedLogStd(n_seeds, action_dim, algo.init_log_std, device),
        ),
        in_keys=[method.actor_in_key],
        out_keys=["loc", "scale"],
    )
    policy = ProbabilisticActor(
        prepend(method.actor_module(), actor_body),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=SeedNormal,
        distribution_kwargs={"noise": noise},
        return_log_prob=True,
        default_interaction_type="random",
    )
    critic = prepend(
        method.critic_module(),
        ValueOperator(orthogonal_mlp(obs_dim, 1, algo, 1.0, init, device), in_keys=[method.critic_in_key]),
    )
    loss = SeedBatchedClipPPOLoss(
        policy,
        critic,
        clip_epsilon=algo.clip_epsilon,
        clip_value=algo.clip_value,
        entropy_bonus=algo.entropy_coeff > 0,
        entropy_coeff=algo.entropy_coeff,  # explicit: None would mean 0.01 in TorchRL 0.15
        critic_coeff=algo.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=algo.normalize_advantage,
        normalize_advantage_exclude_dims=(0,),  # per seed: the minibatch is [K, B]
        reduction="none",
    )
    advantage = GAE(gamma=algo.gamma, lmbda=algo.gae_lambda, value_network=critic, average_gae=False)
    method.attach(loss)
    mask_params = [p for m in method.masks.values() for p in m.parameters()]
    params = trainable(loss.actor_network_params) + trainable(loss.critic_network_params)
    optimizer = adam_with_masks(params, algo.lr, mask_params, method.lr)
    total_updates = num_rollouts(total_frames, algo.frames_per_batch) * algo.epochs * algo.num_minibatches
    anneal = (lambda step: max(0.0, 1.0 - step / total_updates)) if algo.anneal_lr else (lambda step: 1.0)
    scheduler = LambdaLR(optimizer, anneal)
    all_params = [p for g in optimizer.param_groups for p in g["params"]]
    return PPOAgent(
        policy,
        critic,
        loss,
        advantage,
        optimizer,
        scheduler,
        all_params,
        [0] * len(all_params),  # every PPO tensor leads with the seed dimension
        method,
        algo.max_grad_norm,
        noise,
        SeedMinibatches(minibatch_generators, algo.num_minibatches),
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
