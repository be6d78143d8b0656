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
clipping (:func:`~absmask_rl.algos.agent.clip_grad_norm_per_seed`), and in the env the observation and return
statistics (:mod:`absmask_rl.envs.env`). The lr schedule is the same function of the
update count for every seed, and Adam is elementwise, so one optimizer serves the batch.
``batch_seeds=1`` is the same code with K = 1.

The method enters through the hooks of :attr:`PPOAgent.HOOKS`: what each network reads, its
parameter groups (they join the one Adam), what it adds to the actor and critic losses (added to
the one backward), and its setup, attach and after-step phases. PPO has no critic-only or
actor-only step, no actor-through-critic term and no gate sampling in its update, so a method that
overrides ``inside`` or the before-loss phases is refused for PPO when the run is built.

Minibatches: PPO's minibatches for a seed batch: each seed's own rollout, permuted by its own generator.

Hand-written because TorchRL's ``SamplerWithoutReplacement`` draws one permutation of the whole
storage: over a ``[K, T]`` rollout it would mix the seeds in each minibatch and give every seed
the same order. Here minibatch ``i`` is ``[K, T / n]``: for every seed ``k`` the ``i``-th slice of
a permutation of its ``T`` steps drawn from its generator, so seed ``k``'s minibatches are the
same alone or in any batch.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torch.optim import Adam
from torch.optim.lr_scheduler import LambdaLR
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives.value import GAE

from absmask_rl import compat
from absmask_rl.algos.agent import Agent, SeedHealth, adam_with_masks, step_optimizers, trainable
from absmask_rl.envs.env import ReturnScaling, observation_normalization
from absmask_rl.methods.base import AgentParts, Method, refuse_unheard
from absmask_rl.modules.networks import (
    SeedBatchedLogStd,
    SeedNoise,
    SeedNormal,
    algo_mlp,
    orthogonal_,
    prepend,
)
from absmask_rl.modules.routing import LOSSES

LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy")


@dataclass
class PPOAgent(Agent):
    """Everything a PPO update touches, for K seeds. ``policy`` acts (samples per seed) and is
    evaluated (its deterministic action, the mean: ``actor`` is ``policy``); ``optimizers`` holds
    the one Adam (``"adam"``), whose tensors all lead with the seed dimension."""

    HOOKS = frozenset(
        {"reads", "param_groups", "loss_terms", "scores", "on_setup", "on_attach", "on_after_step"}
    )
    policy: ProbabilisticActor
    critic: TensorDictSequential
    loss: compat.LogWeightPPOLoss
    advantage: GAE
    optimizers: dict[str, Adam]
    scheduler: LambdaLR
    seed_dims: dict[str, list[int]]
    method: Method
    max_grad_norm: float | None
    noise: SeedNoise
    minibatches: SeedMinibatches
    health: SeedHealth | None = None  # built from the K seeds and the device

    def __post_init__(self) -> None:
        self.actor = self.policy
        super().__post_init__()

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One minibatch step of the clipped PPO loss of every seed (``batch`` is ``[K, B]``); the
        lr schedule advances by one step. A seed whose loss or gradient is not finite is not
        stepped (:class:`~absmask_rl.algos.agent.SeedHealth`). Returns detached ``[K]``
        metrics."""
        k = self.n_seeds
        out = self.loss(batch)
        losses = {name: out[name].reshape(k, -1).mean(-1) for name in LOSS_KEYS if name in out.keys()}
        optimizer, dims = self.optimizers["adam"], self.seed_dims["adam"]
        optimizer.zero_grad(set_to_none=True)
        total = sum(losses.values())
        for name in LOSSES:  # a method's penalties (none of the paper's masks has one)
            added = self.method.loss_terms(name, batch)
            if name in added:
                total = total + added[name]
        total.sum().backward(inputs=[p for g in optimizer.param_groups for p in g["params"]])
        step_optimizers(self.health, total.detach(), [(optimizer, dims, True)], self.max_grad_norm)
        self.scheduler.step()
        self.method.on("after_step")
        self.health.hold()
        metrics = {name: v.detach() for name, v in losses.items()}
        if "loss_entropy" in losses:  # loss_entropy = -coeff * entropy, per sample
            metrics["entropy"] = -metrics["loss_entropy"] / self.loss.entropy_coeff
        # Each seed's clip fraction (TorchRL reports one for the whole minibatch), from the
        # log-weights the loss kept of this call.
        lw = self.loss.log_weights
        clipped = (lw.clamp(*compat.clip_bounds(self.loss)) != lw).to(lw.dtype)
        metrics["clip_fraction"] = clipped.reshape(lw.shape[0], -1).mean(-1)
        return TensorDict(metrics, batch_size=[k])

    def extra_state(self, k: int | None) -> dict:
        """The lr schedule's state (the same for every seed); a seed's slice also its minibatch
        generator's."""
        extra = {"scheduler": self.scheduler.state_dict()}
        return extra if k is None else {**extra, "minibatches": self.minibatches.seed_state(k)}

    def load_extra_state(self, states: list[dict]) -> None:
        self.scheduler.load_state_dict(states[0]["scheduler"])
        self.minibatches.load_seed_states([s["minibatches"] for s in states])


class SeedMinibatches:
    """``epoch(rollout)`` yields ``num_minibatches`` minibatches of every seed, without replacement."""

    def __init__(self, generators: Sequence[torch.Generator], num_minibatches: int) -> None:
        self.generators = list(generators)
        self.num_minibatches = num_minibatches

    def epoch(self, rollout: TensorDictBase) -> Iterator[TensorDictBase]:
        k, t = rollout.shape
        if k != len(self.generators):
            raise ValueError(
                f"a rollout of {len(self.generators)} seeds is [K, T], got {list(rollout.shape)}"
            )
        size = t // self.num_minibatches
        perms = torch.stack([torch.randperm(t, generator=g) for g in self.generators])
        flat = (perms + t * torch.arange(k).unsqueeze(1)).to(rollout.device)
        steps = rollout.reshape(-1)
        for i in range(self.num_minibatches):
            yield steps[flat[:, i * size : (i + 1) * size].reshape(-1)].reshape(k, size)

    def seed_state(self, k: int) -> torch.Tensor:
        return self.generators[k].get_state()

    def load_seed_states(self, states: Sequence[torch.Tensor]) -> None:
        for g, s in zip(self.generators, states, strict=True):
            g.set_state(s)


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
    weights from ``init`` (actor, then critic: Tanh MLPs with orthogonal weights, gain sqrt 2,
    :func:`~absmask_rl.modules.networks.orthogonal_`; PPO refuses ``algo.layer_norm``), sampling
    noise from ``noise``, minibatch permutations from ``minibatch_generators`` (one of each per
    seed)."""
    refuse_unheard(method, PPOAgent, "ppo")
    n_seeds = len(init)
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched.to(device)
    action_dim = action_spec.shape[-1]
    method.on("setup", AgentParts(obs_dim, action_dim, init, noise, None, algo.gamma, device))
    reads = method.reads("actor", obs_dim)
    actor_body = TensorDictModule(
        nn.Sequential(
            orthogonal_(algo_mlp(algo, reads.dim, action_dim, init, device), 0.01, init),
            SeedBatchedLogStd(n_seeds, action_dim, algo.init_log_std, device),
        ),
        in_keys=[reads.key],
        out_keys=["loc", "scale"],
    )
    policy = ProbabilisticActor(
        prepend(reads.module, actor_body),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=SeedNormal,
        distribution_kwargs={"noise": noise},
        return_log_prob=True,
        default_interaction_type="random",
    )
    reads = method.reads("critic", obs_dim)
    critic = prepend(
        reads.module,
        ValueOperator(
            orthogonal_(algo_mlp(algo, reads.dim, 1, init, device), 1.0, init), in_keys=[reads.key]
        ),
    )
    loss = compat.LogWeightPPOLoss(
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
    method.on("attach", loss)
    groups = method.param_groups()
    if set(groups) - set(LOSSES):
        raise ValueError(
            f"mask={method.name!r} is invalid for algo=ppo: its parameter groups "
            f"{sorted(set(groups) - set(LOSSES))} need an optimizer of their own, which PPO's one Adam is not"
        )
    mask_params = []  # each mask once, in the order of the losses that train it
    for group in (g for name in LOSSES for g in groups.get(name, [])):
        mask_params += [p for p in group["params"] if all(p is not q for q in mask_params)]
    mask_lr = next((g["lr"] for gs in groups.values() for g in gs if "lr" in g), None)
    params = trainable(loss.actor_network_params) + trainable(loss.critic_network_params)
    optimizer = adam_with_masks(params, algo.lr, mask_params, mask_lr)
    rollouts = -(-total_frames // algo.frames_per_batch)  # the collector rounds up to whole rollouts
    total_updates = rollouts * algo.epochs * algo.num_minibatches
    anneal = (lambda step: max(0.0, 1.0 - step / total_updates)) if algo.anneal_lr else (lambda step: 1.0)
    scheduler = LambdaLR(optimizer, anneal)
    n_params = sum(len(g["params"]) for g in optimizer.param_groups)
    return PPOAgent(
        policy,
        critic,
        loss,
        advantage,
        {"adam": optimizer},
        scheduler,
        {"adam": [0] * n_params},  # every PPO tensor leads with the seed dimension
        method,
        algo.max_grad_norm,
        noise,
        SeedMinibatches(minibatch_generators, algo.num_minibatches),
    )


def env_options(algo: DictConfig, evaluation: bool = False) -> dict:
    """PPO's env options (``make_env`` keywords): normalisation before the distractors, action
    clipping, return scaling. The evaluation env gets its own observation normaliser, loaded with
    the training statistics before each evaluation, and no reward scaling."""
    relevant = observation_normalization(algo.obs_clip) if algo.normalize_observations else []
    reward = (
        [ReturnScaling(algo.gamma, algo.reward_clip)] if algo.normalize_rewards and not evaluation else []
    )
    return {"relevant_transforms": relevant, "clip_actions": True, "reward_transforms": reward}
