"""Soft Actor-Critic with the input mask, through TorchRL's ``SACLoss`` (Appendix C.1), for a
batch of K independent seeds at once.

``make_sac`` builds networks, loss, target updater and optimizers from ``cfg.algo``;
``SACAgent.update`` is one gradient step of each loss on one replay batch of every seed. The
mask's gradient routing of §4 is in what each loss sees: the network whose loss does not train a
mask sees it detached, and inside the actor loss the critic's mask is detached along with the
critic's parameters (``method.inside("critic_fixed")``); in ``mask=critic`` the actor loss, whose
``Q(alpha * s, pi(s))`` term would otherwise reach the mask, leaves it untouched.

Seed batching, and why this design: the networks are seed-batched (:mod:`seed_batched`, every
layer one ``baddbmm`` over the seeds) and the replay batch is ``[K, batch_size]``, so TorchRL's
``SACLoss`` runs unchanged with ``reduction="none"`` and returns per-sample losses ``[K, B]``.
Each seed's loss is its own mean over ``B``; their sum is backpropagated once, which gives every
seed exactly the gradient of its own loss because no parameter is shared. ``torch.vmap`` over
per-seed copies of the loss was the alternative: it cannot give each seed its own sampling noise
inside ``TanhNormal.rsample`` (``randomness="different"`` fails there, ``"same"`` shares noise).
What a batch needs on top of TorchRL's loss: one entropy coefficient per seed
(:class:`SeedBatchedSACLoss`), gradient clipping per seed, and per-seed sampling noise, drawn
before the loss and read by the actor's :class:`SeedTanhNormal` (the loss itself draws nothing).
``batch_seeds=1`` is the same code with K = 1.

The method (mask, baseline) enters only through the hooks of
:class:`~absmask_rl.methods.base.Method` (every one: :attr:`SACAgent.HOOKS`): what each network
reads, its parameter groups, what it adds to each loss (a penalty, an auxiliary loss added to the
same backward), and what it does before each loss and after the step. No line here tests which
method it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import Tensor, nn
from torch.optim import Adam
from torchrl.envs import EnvBase
from torchrl.objectives import SoftUpdate

from absmask_rl import compat
from absmask_rl.algos.agent import (
    MASK_OPTIMIZER,
    Agent,
    BatchedQEnsemble,
    Precision,
    SeedHealth,
    adam,
    build_off_policy,
    step_optimizers,
)
from absmask_rl.methods.base import AUX_LOSS, HOOKS, Method
from absmask_rl.modules.networks import (
    NOISE_KEY,
    NoiseInput,
    SeedNoise,
    WarmupPolicy,
    deterministic_tanh_actor,
    make_gaussian_actor,
)


class SeedBatchedSACLoss(BatchedQEnsemble, compat.SeedAlphaSACLoss):
    """TorchRL's ``SACLoss`` with one entropy coefficient per seed: ``log_alpha`` is ``[K, 1]``.

    ``SACLoss`` scales log-probabilities of shape ``[K, B]`` by alpha in the actor loss and of
    shape ``[K, B, 1]`` in the soft target; a ``[K, 1]`` alpha broadcasts correctly in the first,
    so the target computation reads it as ``[K, 1, 1]`` (:class:`~absmask_rl.compat.SeedAlphaSACLoss`).
    The Q ensemble is evaluated by one batched call (:func:`absmask_rl.algos.agent.ensemble_call`,
    :class:`~absmask_rl.algos.agent.BatchedQEnsemble`), not ``vmap``. The loss itself is TorchRL's,
    unchanged. (No ``min_alpha``/``max_alpha`` clamping: the paper does not use it.)
    """


@dataclass
class SACAgent(Agent):
    """Everything one SAC update touches, for K seeds. ``policy`` acts in the training env
    (uniform warm-up, then the actor's samples); ``actor`` is the deterministic policy that is
    evaluated (``tanh(loc)``, the distribution's deterministic sample).
    """

    HOOKS = frozenset(HOOKS)  # every hook of the method protocol
    policy: WarmupPolicy
    actor: TensorDictSequential
    loss: SeedBatchedSACLoss
    target_updater: SoftUpdate
    optimizers: dict[str, Adam]
    seed_dims: dict[str, list[int]]
    method: Method
    max_grad_norm: float | None
    noise: SeedNoise
    precision: Precision = field(default_factory=Precision)
    health: SeedHealth | None = None  # built from the K seeds and the device (Agent.__post_init__)

    STANDARD = ("critic", "actor", "alpha", "entropy")  # the losses' own terms; others: the method's
    CLIPPED = ("critic", "actor", MASK_OPTIMIZER)  # max_grad_norm: per optimizer
    PARAMS = ("actor_network_params", "qvalue_network_params", "target_qvalue_network_params")  # an update's

    def draw_noise(self, batch: TensorDictBase) -> TensorDictBase:
        """Each seed's reparameterisation noise for the update, from its own stream: the soft
        target's (``("next", "noise")``), then the actor loss's (``"noise"``)."""
        shape = (*batch.batch_size, self.policy.low.shape[-1])
        batch.set(("next", NOISE_KEY), self.noise.normal(shape, torch.float32, batch.device))
        batch.set(NOISE_KEY, self.noise.normal(shape, torch.float32, batch.device))
        return batch

    def critic_terms(self, batch: TensorDictBase) -> dict[str, Tensor]:
        with self.precision.autocast():
            loss_qvalue, _ = self.loss.qvalue_v2_loss(batch)
        return {"critic": loss_qvalue.float().mean(-1)}

    def actor_terms(self, batch: TensorDictBase) -> dict[str, Tensor]:
        with self.precision.autocast():
            loss_actor, metadata = self.loss.actor_loss(batch)
            loss_alpha = self.loss.alpha_loss(metadata["log_prob"])
        return {
            "actor": loss_actor.float().mean(-1),
            "alpha": loss_alpha.float().mean(-1),
            "entropy": -metadata["log_prob"].float().mean(-1),
        }

    def losses(self, batch: TensorDictBase) -> dict[str, Tensor]:
        """Per-seed losses ``[K]`` of ``batch`` (``[K, B]``), with fresh per-seed noise, and the
        per-seed entropy. The actor loss sees the critic, mask included, as a fixed function."""
        batch = self.draw_noise(batch)
        method = self.method
        with (
            method.inside("sampled", self.noise),
            method.inside("recording", "train"),
            self.precision.autocast(self.loss, self.PARAMS),
        ):
            method.on("before_critic", batch)
            critic = self.critic_terms(batch)
            method.on("before_actor", batch)
            with method.inside("critic_fixed"):
                actor = self.actor_terms(batch)
        extra = {}
        for name, terms in (("critic", critic), ("actor", actor)):
            added = method.loss_terms(name, batch)
            if name in added:
                terms[name] = terms[name] + added.pop(name)
            extra.update(added)
        aux = method.loss_terms(AUX_LOSS, batch)
        return {**critic, **actor, **extra, **aux}

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One step of critic, actor and entropy coefficient per seed; returns detached ``[K]``
        metrics. A seed whose losses or gradients are not finite is not stepped
        (:class:`~absmask_rl.algos.agent.SeedHealth`).

        One backward of the three losses summed over seeds: each parameter is reached by exactly
        one loss (TorchRL detaches the critic in the actor loss and the log-probabilities in the
        alpha loss; ``inside("critic_fixed")`` the critic's mask) and each seed by its own
        losses only, so every gradient is that of its own loss and seed.
        """
        losses = self.losses(batch)
        for optimizer in self.optimizers.values():
            optimizer.zero_grad(set_to_none=True)
        total = losses["critic"] + losses["actor"] + losses["alpha"]
        if AUX_LOSS in losses:
            total = total + losses[AUX_LOSS]
        total.sum().backward()
        steps = [(opt, self.seed_dims[name], name in self.CLIPPED) for name, opt in self.optimizers.items()]
        step_optimizers(self.health, total.detach(), steps, self.max_grad_norm)  # a diverged seed: no step
        self.target_updater.step()
        self.method.on("after_step")
        self.health.hold()
        metrics = TensorDict(
            loss_qvalue=losses["critic"].detach(),
            loss_actor=losses["actor"].detach(),
            loss_alpha=losses["alpha"].detach(),
            alpha=self.loss.log_alpha.detach().exp().view(-1),
            entropy=losses["entropy"].detach(),
            batch_size=[self.n_seeds],
        )
        aux = [name for name in losses if name not in self.STANDARD]  # the method's auxiliary terms
        for name in sorted(aux, key=lambda n: n != AUX_LOSS):
            metrics.set(f"loss_{name}", losses[name].detach())
        return metrics


def make_sac(
    algo: DictConfig,
    method: Method,
    env: EnvBase,
    device: str,
    init_generators: list[torch.Generator],
    noise: SeedNoise,
    precision: Precision | None = None,
) -> SACAgent:
    """SAC of Appendix C.1 for ``env``'s observation and action specs, one agent per generator of
    ``init_generators`` (seed ``k``'s weights come from ``init_generators[k]``), with the method
    ``masks`` in front of its networks."""
    action_spec = env.full_action_spec_unbatched["action"].to(device)
    precision = precision or Precision()

    def make_actor(reads):
        return make_gaussian_actor(
            reads.dim, action_spec, algo, reads.key, reads.module, init_generators, device
        )

    def make_loss(actor, q_nets):
        loss = SeedBatchedSACLoss(
            actor,
            q_nets,
            num_qvalue_nets=algo.num_q_nets,
            loss_function="l2",
            alpha_init=algo.alpha_init,
            target_entropy=algo.target_entropy,
            action_spec=action_spec,
            reduction="none",
            scalar_output_mode="exclude",
        )
        loss.log_alpha = nn.Parameter(
            torch.full((len(init_generators), 1), math.log(algo.alpha_init), device=device)
        )
        return loss

    actor, loss, target_updater, optimizers, seed_dims, _ = build_off_policy(
        SACAgent,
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
    optimizers["alpha"] = adam([loss.log_alpha], lr=algo.alpha_lr)
    seed_dims["alpha"] = [0]
    low, high = action_spec.space.low, action_spec.space.high
    acting = TensorDictSequential(NoiseInput(action_spec.shape[-1], noise), actor)
    policy = WarmupPolicy(acting, low, high, noise)
    return SACAgent(
        policy,
        deterministic_tanh_actor(actor, action_spec),
        loss,
        target_updater,
        optimizers,
        seed_dims,
        method,
        algo.max_grad_norm,
        noise,
        precision,
    )
