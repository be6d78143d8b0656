"""TD3 with the input mask, through TorchRL's ``TD3Loss`` (Appendix C.3), for a batch of K
independent seeds at once.

``TD3Agent.update`` is Fujimoto et al.'s schedule: the critics every update; the actor *and* the
target networks every ``policy_delay``-th update, the actor loss computed with the freshly updated
critic. Each backward is restricted to the parameters its loss trains, so a mask trained by one
loss never receives the other's gradient; with ``mask=shared`` the mask's own optimizer steps it
once per update, after both losses, on the sum of their gradients (the critic's every update,
the actor's on the actor's updates; :mod:`absmask_rl.algos.optimizers`).

Seed batching works as for SAC (see :mod:`absmask_rl.algos.sac`): seed-batched networks, a
``[K, B]`` replay batch, ``TD3Loss(reduction="none")`` and one backward of the per-seed means.
Exploration noise is drawn per seed (:class:`GaussianActionNoise`), and so is the target-policy
smoothing noise (:class:`SmoothingNoise`, the actor's last module, which the target actor applies
inside ``TD3Loss.value_loss``; TorchRL's own draw there is scaled by ``policy_noise=0``). The
rest of the target computation, its clamping to the bounds included, is TorchRL's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import Tensor
from torch.optim import Adam
from torchrl.envs import EnvBase
from torchrl.modules import TanhModule
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from absmask_rl.algos import seed_state
from absmask_rl.algos.divergence import SeedHealth, per_seed_grad_norms
from absmask_rl.algos.optimizers import (
    MASK_OPTIMIZER,
    actor_critic_optimizers,
    clip_grad_norm_per_seed,
    trainable,
)
from absmask_rl.algos.precision import Precision
from absmask_rl.algos.q_ensemble import ensemble_call
from absmask_rl.methods.base import AgentParts, Method
from absmask_rl.modules.networks import activation_class, make_q_networks, prepend
from absmask_rl.modules.seed_batched import SeedBatchedMLP
from absmask_rl.modules.seed_noise import GaussianActionNoise, SeedNoise, SmoothingNoise, WarmupPolicy


class SeedBatchedTD3Loss(TD3Loss):
    """TorchRL's ``TD3Loss`` with its Q ensemble evaluated by one batched call
    (:mod:`absmask_rl.algos.q_ensemble`), not ``vmap``; otherwise unchanged."""

    def _make_vmap(self) -> None:
        super()._make_vmap()
        self._vmap_qvalue_network00 = ensemble_call(self.qvalue_network, True, self._vmap_qvalue_network00)


@dataclass
class TD3Agent:
    """``policy`` acts in the training env (uniform warm-up, then the actor plus exploration
    noise); ``actor`` is the deterministic policy that is evaluated."""

    policy: WarmupPolicy
    actor: TensorDictSequential
    loss: SeedBatchedTD3Loss
    target_updater: SoftUpdate
    optimizers: dict[str, Adam]
    trained: dict[str, list[Tensor]]
    seed_dims: dict[str, list[int]]
    method: Method
    policy_delay: int
    max_grad_norm: float | None
    noise: SeedNoise
    smoothing: SmoothingNoise
    precision: Precision = field(default_factory=Precision)
    updates: int = 0
    last_actor_loss: Tensor | None = None
    health: SeedHealth | None = None  # built from the K seeds and the device

    def __post_init__(self) -> None:
        if self.health is None:
            self.health = SeedHealth(self.n_seeds, self.policy.low.device)

    @property
    def n_seeds(self) -> int:
        return self.noise.n_seeds

    def _clip_and_step(self, name: str, losses: Tensor) -> None:
        """Clip per seed, zero the gradients of a seed whose ``losses`` (``[K]``) or gradients
        are not finite (:class:`~absmask_rl.algos.divergence.SeedHealth`), step."""
        optimizer = self.optimizers[name]
        params, dims = [p for g in optimizer.param_groups for p in g["params"]], self.seed_dims[name]
        if self.max_grad_norm is not None:
            norm = clip_grad_norm_per_seed(params, dims, self.max_grad_norm)
        else:
            norm = per_seed_grad_norms(params, dims, self.n_seeds)
        self.health.guard(losses, [norm], [(optimizer, dims)])
        optimizer.step()

    def _step(self, name: str, loss: Tensor) -> Tensor:
        """``loss`` is ``[K, B]``: each seed's mean (plus the penalty of the stochastic gates it
        trains), summed, one backward; returns the ``[K]`` means."""
        per_seed = loss.float().mean(-1)
        penalty = self.method.penalty(name)
        if penalty is not None:
            per_seed = per_seed + penalty
        self.optimizers[name].zero_grad(set_to_none=True)
        per_seed.sum().backward(inputs=self.trained[name])
        self._clip_and_step(name, per_seed.detach())
        return per_seed.detach()

    def update_critic(self, batch: TensorDictBase) -> Tensor:
        params = ("target_actor_network_params", "target_qvalue_network_params", "qvalue_network_params")
        shape = (*batch.batch_size, self.policy.low.shape[-1])
        with self.smoothing.drawn(shape, batch.device), self.precision.autocast(self.loss, params):
            loss, _ = self.loss.value_loss(batch)
        return self._step("critic", loss)

    def update_actor(self, batch: TensorDictBase) -> Tensor:
        """The actor loss sees the critic, mask included, as a fixed function."""
        params = ("actor_network_params", "qvalue_network_params")
        with self.precision.autocast(self.loss, params), self.method.critic_fixed():
            loss, _ = self.loss.actor_loss(batch)
        return self._step("actor", loss)

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One critic step; every ``policy_delay``-th call also an actor step and a target update."""
        self.updates += 1
        actor_step = self.updates % self.policy_delay == 0
        shared = self.optimizers.get(MASK_OPTIMIZER)
        if shared is not None:
            shared.zero_grad(set_to_none=True)
        with self.method.recording("train"):  # a state-conditioned mask's gates of the batch
            with self.method.sampled(self.noise):
                self.method.before_critic(batch)
                loss_qvalue = self.update_critic(batch)
            if actor_step:
                with self.method.sampled(self.noise):
                    self.method.before_actor(batch)
                    self.last_actor_loss = self.update_actor(batch)
        if shared is not None:  # the shared mask: once, on the sum of this update's gradients
            self._clip_and_step(MASK_OPTIMIZER, loss_qvalue)
        if actor_step:
            self.target_updater.step()
        elif self.last_actor_loss is None:
            self.last_actor_loss = torch.zeros_like(loss_qvalue)  # on the loss's device
        self.health.hold()
        # loss_actor: the most recent actor loss (the actor is not updated at every call).
        return TensorDict(
            loss_qvalue=loss_qvalue, loss_actor=self.last_actor_loss, batch_size=loss_qvalue.shape
        )

    def freeze(self, k: int, info: dict) -> None:
        """Seed ``k`` diverged: its state stops changing (:mod:`absmask_rl.algos.divergence`)."""
        seed_state.freeze(self, k, info)

    def state_dict(self) -> dict:
        return {**seed_state.agent_state(self), "updates": self.updates}

    def seed_state_dict(self, k: int) -> dict:
        """Seed ``k``'s part of :meth:`state_dict`, as the same agent run alone would hold it."""
        last = None if self.last_actor_loss is None else self.last_actor_loss[k : k + 1].clone()
        return {**seed_state.agent_state(self, k), "updates": self.updates, "last_actor_loss": last}

    def load_seed_state_dicts(self, states: list[dict]) -> None:
        """Seed ``k`` from ``states[k]`` (what :meth:`seed_state_dict` gave)."""
        seed_state.load_agent_state(self, states)
        self.updates = states[0]["updates"]
        last = [s["last_actor_loss"] for s in states]
        self.last_actor_loss = None if last[0] is None else torch.cat(last)


def make_deterministic_actor(
    obs_dim: int,
    action_spec,
    algo: DictConfig,
    in_key: str,
    mask: TensorDictModuleBase | None,
    generators: Sequence[torch.Generator],
    device: str,
    smoothing: SmoothingNoise | None = None,
) -> TensorDictSequential:
    """``a = tanh(MLP(s))`` scaled to the action bounds (then ``smoothing``, the identity but
    in the target computation)."""
    net = SeedBatchedMLP(
        obs_dim,
        action_spec.shape[-1],
        algo.hidden_sizes,
        activation_class(algo.activation),
        generators,
        device,
        algo.get("layer_norm", False),
    )
    return prepend(
        mask,
        TensorDictModule(net, in_keys=[in_key], out_keys=["param"]),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec),
        *([smoothing] if smoothing is not None else []),
    )


def make_td3(
    algo: DictConfig,
    method: Method,
    env: EnvBase,
    device: str,
    init_generators: list[torch.Generator],
    noise: SeedNoise,
    precision: Precision | None = None,
) -> TD3Agent:
    """TD3 of Appendix C.3 for ``env``'s observation and action specs, one agent per generator of
    ``init_generators``, with ``method`` in front of its networks."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched.to(device)
    precision = precision or Precision()
    parts = AgentParts(obs_dim, action_spec.shape[-1], init_generators, noise, precision, algo.gamma, device)
    method.setup(parts)
    obs_dim = method.input_dim(obs_dim)
    smoothing = SmoothingNoise(algo.target_noise, algo.target_noise_clip, noise)
    actor = make_deterministic_actor(
        obs_dim,
        action_spec,
        algo,
        method.actor_in_key,
        method.actor_module(),
        init_generators,
        device,
        smoothing,
    )
    q_nets = make_q_networks(
        obs_dim,
        action_spec.shape[-1],
        algo,
        method.critic_in_key,
        method.critic_module(),
        init_generators,
        device,
    )
    loss = SeedBatchedTD3Loss(
        actor,
        q_nets,
        action_spec=action_spec,
        num_qvalue_nets=algo.num_q_nets,
        policy_noise=0.0,  # drawn per seed by ``smoothing`` instead
        noise_clip=algo.target_noise_clip,
        loss_function="l2",
        reduction="none",
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=algo.gamma)
    target_updater = SoftUpdate(loss, tau=algo.tau)
    method.attach(loss)
    low, high = action_spec.space.low, action_spec.space.high
    exploring = TensorDictSequential(actor, GaussianActionNoise(algo.exploration_noise, low, high, noise))
    policy = WarmupPolicy(exploring, low, high, noise)

    networks = {
        "critic": (trainable(loss.qvalue_network_params), 1, algo.critic_lr),
        "actor": (trainable(loss.actor_network_params), 0, algo.actor_lr),
    }
    optimizers, seed_dims, trained = actor_critic_optimizers(networks, method)
    return TD3Agent(
        policy,
        actor,
        loss,
        target_updater,
        optimizers,
        trained,
        seed_dims,
        method,
        algo.policy_delay,
        algo.max_grad_norm,
        noise,
        smoothing,
        precision,
    )
