"""TD3 with the input mask, through TorchRL's ``TD3Loss`` (Appendix C.3), for a batch of K
independent seeds at once.

``TD3Agent.update`` is Fujimoto et al.'s schedule: the critics every update; the actor *and* the
target networks every ``policy_delay``-th update, the actor loss computed with the freshly updated
critic. Each backward is restricted to the parameters its loss trains, so a mask trained by one
loss never receives the other's gradient; with ``mask=shared`` the mask's own optimizer steps it
once per update, after both losses, on the sum of their gradients (the critic's every update,
the actor's on the actor's updates; :func:`absmask_rl.algos.agent.actor_critic_optimizers`). A
method's own losses (``loss_terms("aux")``, its ``param_groups`` beyond the networks') get a
backward and a step of their own after the critic's; ``on("after_step")`` follows the update's
steps, as in SAC.

Seed batching works as for SAC (see :mod:`absmask_rl.algos.sac`): seed-batched networks, a
``[K, B]`` replay batch, ``TD3Loss(reduction="none")`` and one backward of the per-seed means.
Exploration noise is drawn per seed (:class:`GaussianActionNoise`), and so is the target-policy
smoothing noise (:class:`SmoothingNoise`, the actor's last module, which the target actor applies
inside ``TD3Loss.value_loss``; TorchRL's own draw there is scaled by ``policy_noise=0``). The
rest of the target computation, its clamping to the bounds included, is TorchRL's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import Tensor
from torch.optim import Adam
from torchrl.envs import EnvBase
from torchrl.modules import TanhModule
from torchrl.objectives import SoftUpdate, TD3Loss

from absmask_rl.algos.agent import (
    MASK_OPTIMIZER,
    Agent,
    BatchedQEnsemble,
    Precision,
    SeedHealth,
    build_off_policy,
    step_optimizers,
)
from absmask_rl.methods.base import AUX_LOSS, HOOKS, Method
from absmask_rl.modules.networks import (
    GaussianActionNoise,
    SeedNoise,
    SmoothingNoise,
    WarmupPolicy,
    algo_mlp,
    prepend,
)


class SeedBatchedTD3Loss(BatchedQEnsemble, TD3Loss):
    """TorchRL's ``TD3Loss`` with its Q ensemble evaluated by one batched call
    (:func:`absmask_rl.algos.agent.ensemble_call`), not ``vmap``; otherwise unchanged."""


@dataclass
class TD3Agent(Agent):
    """``policy`` acts in the training env (uniform warm-up, then the actor plus exploration
    noise); ``actor`` is the deterministic policy that is evaluated."""

    HOOKS = frozenset(HOOKS)  # every hook of the method protocol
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
    health: SeedHealth | None = None  # built from the K seeds and the device (Agent.__post_init__)

    def _clip_and_step(self, name: str, losses: Tensor) -> None:
        """Clip per seed, guard (``losses``: ``[K]``), step optimizer ``name``."""
        step_optimizers(
            self.health, losses, [(self.optimizers[name], self.seed_dims[name], True)], self.max_grad_norm
        )

    def _backward_and_step(self, name: str, per_seed: Tensor) -> Tensor:
        """``per_seed`` is ``[K]``: summed, one backward restricted to what ``name`` trains, then
        its step; returns it detached."""
        self.optimizers[name].zero_grad(set_to_none=True)
        per_seed.sum().backward(inputs=self.trained[name])
        self._clip_and_step(name, per_seed.detach())
        return per_seed.detach()

    def _loss_step(self, name: str, loss: Tensor, batch: TensorDictBase) -> Tensor:
        """``loss`` is ``[K, B]``: each seed's mean plus the method's term for it (the penalty of
        the stochastic gates it trains), then :meth:`_backward_and_step`; returns the ``[K]`` means."""
        per_seed = loss.float().mean(-1)
        added = self.method.loss_terms(name, batch)
        if name in added:
            per_seed = per_seed + added[name]
        return self._backward_and_step(name, per_seed)

    def update_critic(self, batch: TensorDictBase) -> Tensor:
        params = ("target_actor_network_params", "target_qvalue_network_params", "qvalue_network_params")
        shape = (*batch.batch_size, self.policy.low.shape[-1])
        with self.smoothing.drawn(shape, batch.device), self.precision.autocast(self.loss, params):
            loss, _ = self.loss.value_loss(batch)
        return self._loss_step("critic", loss, batch)

    def update_actor(self, batch: TensorDictBase) -> Tensor:
        """The actor loss sees the critic, mask included, as a fixed function."""
        params = ("actor_network_params", "qvalue_network_params")
        with self.precision.autocast(self.loss, params), self.method.inside("critic_fixed"):
            loss, _ = self.loss.actor_loss(batch)
        return self._loss_step("actor", loss, batch)

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One critic step; every ``policy_delay``-th call also an actor step and a target update."""
        self.updates += 1
        actor_step = self.updates % self.policy_delay == 0
        shared = self.optimizers.get(MASK_OPTIMIZER)
        if shared is not None:
            shared.zero_grad(set_to_none=True)
        with self.method.inside("recording", "train"):  # a state-conditioned mask's gates of the batch
            with self.method.inside("sampled", self.noise):
                self.method.on("before_critic", batch)
                loss_qvalue = self.update_critic(batch)
            aux = self.method.loss_terms(AUX_LOSS, batch)
            if AUX_LOSS in aux:  # the method's own loss: its own backward and step
                self._backward_and_step(AUX_LOSS, aux[AUX_LOSS])
            if actor_step:
                with self.method.inside("sampled", self.noise):
                    self.method.on("before_actor", batch)
                    self.last_actor_loss = self.update_actor(batch)
        if shared is not None:  # the shared mask: once, on the sum of this update's gradients
            self._clip_and_step(MASK_OPTIMIZER, loss_qvalue)
        if actor_step:
            self.target_updater.step()
        elif self.last_actor_loss is None:
            self.last_actor_loss = torch.zeros_like(loss_qvalue)  # on the loss's device
        self.method.on("after_step")
        self.health.hold()
        # loss_actor: the most recent actor loss (the actor is not updated at every call).
        metrics = TensorDict(
            loss_qvalue=loss_qvalue, loss_actor=self.last_actor_loss, batch_size=loss_qvalue.shape
        )
        for name, value in aux.items():
            metrics.set(f"loss_{name}", value.detach())
        return metrics

    def extra_state(self, k: int | None) -> dict:
        """The update count; a seed's slice also the most recent actor loss."""
        if k is None:
            return {"updates": self.updates}
        last = None if self.last_actor_loss is None else self.last_actor_loss[k : k + 1].clone()
        return {"updates": self.updates, "last_actor_loss": last}

    def load_extra_state(self, states: list[dict]) -> None:
        self.updates = states[0]["updates"]
        last = [s["last_actor_loss"] for s in states]
        self.last_actor_loss = None if last[0] is None else torch.cat(last)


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
    action_spec = env.action_spec_unbatched.to(device)
    precision = precision or Precision()
    smoothing = SmoothingNoise(algo.target_noise, algo.target_noise_clip, noise)

    def make_actor(reads):
        """``a = tanh(MLP(s))`` scaled to the action bounds (then ``smoothing``, the identity but in
        the target computation)."""
        net = algo_mlp(algo, reads.dim, action_spec.shape[-1], init_generators, device)
        return prepend(
            reads.module,
            TensorDictModule(net, in_keys=[reads.key], out_keys=["param"]),
            TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec),
            smoothing,
        )

    def make_loss(actor, q_nets):
        return SeedBatchedTD3Loss(
            actor,
            q_nets,
            action_spec=action_spec,
            num_qvalue_nets=algo.num_q_nets,
            policy_noise=0.0,  # drawn per seed by ``smoothing`` instead
            noise_clip=algo.target_noise_clip,
            loss_function="l2",
            reduction="none",
        )

    actor, loss, target_updater, optimizers, seed_dims, trained = build_off_policy(
        TD3Agent,
        algo,
        method,
        env,
        action_spec,
        device,
        init_generators,
        noise,
        precision,
        make_actor,
        make_loss,
    )
    low, high = action_spec.space.low, action_spec.space.high
    exploring = TensorDictSequential(actor, GaussianActionNoise(algo.exploration_noise, low, high, noise))
    policy = WarmupPolicy(exploring, low, high, noise)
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
