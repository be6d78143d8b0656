"""The state encoder ``z = phi(s)`` of the auxiliary-loss baselines (``aux=deepmdp|dbc``).

As in DBC's and DeepMDP's SAC agents (``facebookresearch/deep_bisim4control``; the state-based
MLP encoder of ``Rayluo-mila/understanding-metric-learning``): one encoder shared by actor and
critic, trained by the critic loss and the auxiliary losses; the actor sees it detached; the
target critic reads a Polyak-averaged copy (``encoder_tau``).

Why it is not a submodule of the networks, as the mask is not (:mod:`absmask_rl.modules.mask`):
TorchRL's ``SACLoss`` stacks the Q nets' parameters, so an encoder inside each Q net would become
one encoder per Q net, and the actor's copy would be a third. So the encoder is owned by the
agent (registered with the loss module, so that its state is checkpointed with the loss's), the
actor is prepended a view of it (:class:`EncoderModule`, detached), and the critic's input,
``critic_latent``, is written into the update's batch by :meth:`LatentEncoder.encode`: the online
encoder's ``z`` for the current states, the target encoder's for the next ones.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn

from absmask_rl.modules.mask import OBSERVATION_KEY
from absmask_rl.modules.seed_batched import SeedBatchedMLP

ACTOR_LATENT_KEY = "actor_latent"
CRITIC_LATENT_KEY = "critic_latent"


class LatentEncoder(nn.Module):
    """K seed-batched MLP encoders ``obs -> hidden... -> latent_dim`` (LeakyReLU, no output
    activation: the sources' state-based ``mlp`` encoder) and their Polyak targets."""

    def __init__(
        self,
        obs_dim: int,
        hidden_sizes: Sequence[int],
        latent_dim: int,
        tau: float,
        generators: Sequence[torch.Generator],
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.net = SeedBatchedMLP(obs_dim, latent_dim, hidden_sizes, nn.LeakyReLU, generators, device)
        self.target = SeedBatchedMLP(obs_dim, latent_dim, hidden_sizes, nn.LeakyReLU, generators, device)
        self.target.load_state_dict(self.net.state_dict())
        self.target.requires_grad_(False)
        self.tau = float(tau)
        self.latent_dim = latent_dim

    def forward(self, observation: Tensor) -> Tensor:
        return self.net(observation)

    def encode(self, batch: TensorDictBase) -> Tensor:
        """Write the critic's inputs into ``batch`` (``[K, B]``): ``critic_latent`` from the online
        encoder (its graph kept: the critic loss trains the encoder) and ``("next", critic_latent)``
        from the target encoder. Returns the online ``z``."""
        z = self.net(batch.get(OBSERVATION_KEY))
        batch.set(CRITIC_LATENT_KEY, z)
        with torch.no_grad():
            batch.set(("next", CRITIC_LATENT_KEY), self.target(batch.get(("next", OBSERVATION_KEY))))
        return z

    @torch.no_grad()
    def update_target(self) -> None:
        """``target <- (1 - tau) target + tau online``, as TorchRL's ``SoftUpdate`` does for the critic
        (hand-written: ``SoftUpdate`` updates a loss module's ``target_*`` parameter sets only)."""
        for target, online in zip(self.target.parameters(), self.net.parameters(), strict=True):
            target.lerp_(online, self.tau)

    def relevance(self) -> Tensor:
        """``[K, obs_dim]`` in [0, 1]: each input's first-layer column norm over the seed's largest."""
        norms = torch.linalg.vector_norm(self.net.layers[0].weight.detach(), dim=-1)
        return norms / norms.amax(-1, keepdim=True).clamp_min(1e-12)

    def actor_module(self) -> EncoderModule:
        """The module to prepend to the actor: ``actor_latent = phi(observation).detach()``."""
        return EncoderModule(self)


class EncoderModule(TensorDictModuleBase):
    """``td["actor_latent"] = phi(td["observation"]).detach()`` for an encoder this module does
    not own (held outside ``nn.Module`` registration, as :class:`~absmask_rl.modules.mask.MaskedInput`
    holds a mask, so that it is not in the actor's parameters)."""

    def __init__(self, encoder: LatentEncoder) -> None:
        super().__init__()
        object.__setattr__(self, "encoder", encoder)
        self.in_keys = [OBSERVATION_KEY]
        self.out_keys = [ACTOR_LATENT_KEY]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        with torch.no_grad():
            z = self.encoder.net(tensordict.get(OBSERVATION_KEY))
        tensordict.set(ACTOR_LATENT_KEY, z)
        return tensordict
