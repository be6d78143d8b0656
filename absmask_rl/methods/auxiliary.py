"""The auxiliary-loss baselines, DeepMDP and DBC for states (``aux=deepmdp|dbc``, SAC,
``mask=none``): an encoder in front of both networks and an auxiliary loss on its latent.

Through the protocol: :meth:`LatentMethod.setup` builds the shared encoder before SAC builds its
networks (from the same initialisation streams, so the networks read its ``latent_dim``);
the actor reads ``phi(s).detach()`` (:meth:`~absmask_rl.modules.encoder.LatentEncoder.actor_module`),
the critic the batch's latent, written by :meth:`~LatentMethod.before_critic` (online encoder,
its graph kept: the critic loss trains it) and detached by :meth:`~LatentMethod.before_actor`
(the actor loss's critic is a fixed function of a fixed latent). :meth:`~LatentMethod.attach`
builds the latent models and registers encoder and models with the TorchRL loss module, so their
state is checkpointed and sliced per seed with the loss's. The ``aux`` optimizer steps both.
The maths: :mod:`absmask_rl.methods.latent_losses` and :mod:`absmask_rl.modules.encoder`.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from absmask_rl.methods.base import AgentParts, Method, MethodContext
from absmask_rl.methods.latent_losses import LatentLosses, LatentModels
from absmask_rl.methods.specs import DBCSpec, DeepMDPConfig, DeepMDPSpec
from absmask_rl.modules.encoder import ACTOR_LATENT_KEY, CRITIC_LATENT_KEY, LatentEncoder


class LatentMethod(DeepMDPSpec, Method):
    """DeepMDP (``name="deepmdp"``); DBC subclasses it with the bisimulation term."""

    group = "aux"
    pairs = False  # DBC: its loss compares pairs of the batch

    def __init__(self, config: DeepMDPConfig, context: MethodContext) -> None:
        super().__init__(config, context)
        self.mode = self.name
        self.encoder: LatentEncoder | None = None
        self.models: LatentModels | None = None
        self._z: Tensor | None = None

    def input_dim(self, obs_dim: int) -> int:
        return int(self.config.latent_dim)

    @property
    def actor_in_key(self) -> str:
        return ACTOR_LATENT_KEY

    @property
    def critic_in_key(self) -> str:
        return CRITIC_LATENT_KEY

    def actor_module(self) -> nn.Module:
        return self.encoder.actor_module()

    def critic_module(self) -> None:
        return None  # the critic's latent is written into the batch by before_critic

    def setup(self, parts: AgentParts) -> None:
        c = self.config
        self.parts = parts
        self.encoder = LatentEncoder(
            parts.obs_dim, c.hidden_sizes, c.latent_dim, c.encoder_tau, parts.init_generators, parts.device
        )

    def attach(self, loss: nn.Module) -> None:
        c, parts = self.config, self.parts
        self.models = LatentModels(
            c.latent_dim, parts.action_dim, c.model_hidden, parts.init_generators, parts.device
        )
        loss.aux_encoder, loss.aux_models = self.encoder, self.models
        self.latent_losses = LatentLosses(self.name, self.models, parts.gamma, getattr(c, "bisim_coef", 0.0))
        self.relevance = {"encoder": self.encoder.relevance}

    def optimizers(self) -> dict[str, tuple[list[dict], list[int]]]:
        c = self.config
        encoder, models = list(self.encoder.net.parameters()), list(self.models.parameters())
        groups = [
            {"params": encoder, "lr": c.encoder_lr},
            {"params": models, "lr": c.model_lr, "weight_decay": c.model_weight_decay},
        ]
        return {"aux": (groups, [0] * (len(encoder) + len(models)))}

    def before_critic(self, batch: TensorDictBase) -> None:
        self._z = self.encoder.encode(batch)

    def before_actor(self, batch: TensorDictBase) -> None:
        batch.set(CRITIC_LATENT_KEY, self._z.detach())

    def auxiliary_loss(self, batch: TensorDictBase) -> dict[str, Tensor]:
        """The auxiliary losses ``[K]`` of this update's ``z``: the next states encoded by the
        online encoder (detached, as DeepMDP's and DBC's code), DBC's pairs a per-seed random
        permutation of the batch (from each seed's own stream)."""
        z, self._z = self._z, None
        with torch.no_grad():
            z_next = self.encoder(batch.get(("next", "observation")))
        perm = None
        if self.pairs:
            perm = self.parts.noise.normal(tuple(batch.batch_size), torch.float32, z.device).argsort(-1)
        with self.parts.precision.autocast():
            terms = self.latent_losses(z, z_next, batch.get("action"), batch.get(("next", "reward")), perm)
        return {name: t.float() for name, t in terms.items()}

    def after_step(self) -> None:
        self.encoder.update_target()


class DBC(DBCSpec, LatentMethod):
    pairs = True
