"""The auxiliary-loss baselines, DeepMDP and DBC for states (``aux=deepmdp|dbc``, SAC,
``mask=none``): an encoder in front of both networks and an auxiliary loss on its latent.

Through the protocol: ``on("setup")`` builds the shared encoder before SAC builds its
networks (from the same initialisation streams, so the networks read its ``latent_dim``);
the actor reads ``phi(s).detach()`` (:class:`EncoderModule`),
the critic the batch's latent, written by ``on("before_critic")`` (online encoder,
its graph kept: the critic loss trains it) and detached by ``on("before_actor")``
(the actor loss's critic is a fixed function of a fixed latent). ``on("attach")``
builds the latent models; encoder and models are the method's submodules, so their state is its
state, checkpointed and sliced per seed with the masks'. The ``aux`` optimizer steps both.
The maths and the encoder follow.

The state encoder ``z = phi(s)``.

As in DBC's and DeepMDP's SAC agents (``facebookresearch/deep_bisim4control``; the state-based
MLP encoder of ``Rayluo-mila/understanding-metric-learning``): one encoder shared by actor and
critic, trained by the critic loss and the auxiliary losses; the actor sees it detached; the
target critic reads a Polyak-averaged copy (``encoder_tau``).

Why it is not a submodule of the networks, as the mask is not (:mod:`absmask_rl.modules.mask`):
TorchRL's ``SACLoss`` stacks the Q nets' parameters, so an encoder inside each Q net would become
one encoder per Q net, and the actor's copy would be a third. So the encoder is owned by the
method (its submodule, so that its state is the method's), the
actor is prepended a view of it (:class:`EncoderModule`, detached), and the critic's input,
``critic_latent``, is written into the update's batch by :meth:`LatentEncoder.encode`: the online
encoder's ``z`` for the current states, the target encoder's for the next ones.

The auxiliary losses on the encoder's latent ``z = phi(s)``.

Sources: DeepMDP (Gelada et al., ICML 2019) and DBC (Zhang et al., ICLR 2021) as implemented for
SAC in ``facebookresearch/deep_bisim4control`` (``agent/deepmdp_agent.py``,
``agent/bisim_agent.py``) and, for states, ``Rayluo-mila/understanding-metric-learning``
(its ``mlp`` encoder and ``dmc_state`` defaults). Both learn

- a latent transition model ``p(z' | z, a) = N(mu, diag(sigma^2))``, trained by its negative
  log-likelihood of the encoded next state (detached, as in those codebases), and
- a reward model ``r(z, a)``, trained by its squared error,

each one hidden layer of ``model_hidden`` units with LayerNorm and ReLU, ``sigma`` squashed into
[1e-4, 10] by a sigmoid (DBC's probabilistic transition model). Their gradients also train the
encoder. DBC adds the bisimulation loss on pairs of the batch (each state against a random
permutation of the batch, per seed):

``(||z_i - z_j||_1 - (|r_i - r_j| + gamma * W_2(p_i, p_j)))^2``, with ``W_2`` between the
predicted next-latent Gaussians, ``sqrt(||mu_i - mu_j||^2 + ||sigma_i - sigma_j||^2)``, and the
transition model's predictions not differentiated (DBC's ``no_grad``). The L1 latent distance is
DBC's paper's (Eq. 4); its code uses an elementwise smooth-L1 instead.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from absmask_rl.methods.base import AgentParts, Method, MethodContext, Reads
from absmask_rl.methods.configs import DBCConfig, DeepMDPConfig
from absmask_rl.methods.masks import relevance
from absmask_rl.modules.mask import OBSERVATION_KEY, MaskModule
from absmask_rl.modules.networks import SeedBatchedMLP

ACTOR_LATENT_KEY = "actor_latent"
CRITIC_LATENT_KEY = "critic_latent"
MIN_SIGMA, MAX_SIGMA = 1e-4, 10.0


class LatentMethod(Method):
    """DeepMDP (``name="deepmdp"``); DBC subclasses it with the bisimulation term."""

    Config = DeepMDPConfig
    pairs = False  # DBC: its loss compares pairs of the batch

    def __init__(self, config: DeepMDPConfig, context: MethodContext) -> None:
        super().__init__(config, context)
        self.encoder: LatentEncoder | None = None
        self.models: LatentModels | None = None
        self._z: Tensor | None = None

    def reads(self, network: str, obs_dim: int) -> Reads:
        """The actor: ``phi(s).detach()``; the critic: the batch's latent (``on("before_critic")``)."""
        if network == "actor":
            view = MaskModule(EncoderModule(self.encoder), ACTOR_LATENT_KEY)
            return Reads(ACTOR_LATENT_KEY, view, int(self.config.latent_dim))
        return Reads(CRITIC_LATENT_KEY, None, int(self.config.latent_dim))

    def on_setup(self, parts: AgentParts) -> None:
        self.parts = parts
        self.encoder = LatentEncoder(self.config, parts)

    def on_attach(self, loss: nn.Module) -> None:
        self.models = LatentModels(self.config, self.parts)

    def param_groups(self) -> dict[str, list[dict]]:
        """The ``aux`` optimizer: the encoder and the latent models (the critic's gradient reaches
        the encoder through the same backward)."""
        c = self.config
        return {
            "aux": [
                {"params": list(self.encoder.net.parameters()), "lr": c.encoder_lr},
                {
                    "params": list(self.models.parameters()),
                    "lr": c.model_lr,
                    "weight_decay": c.model_weight_decay,
                },
            ]
        }

    def on_before_critic(self, batch: TensorDictBase) -> None:
        self._z = self.encoder.encode(batch)

    def on_before_actor(self, batch: TensorDictBase) -> None:
        batch.set(CRITIC_LATENT_KEY, self._z.detach())

    def scores(self, window: str = "train", reset: bool = False) -> tuple[dict, dict]:
        """The encoder's first-layer column norms over each seed's largest (``encoder``, ``[K, obs_dim]``
        in [0, 1]), as group lasso scores a network's."""
        return {"encoder": relevance(self.encoder.net.layers[0].weight, self.encoder.net.in_features)}, {}

    def loss_terms(self, loss: str, batch: TensorDictBase | None = None) -> dict[str, Tensor]:
        """``"aux"``: the auxiliary losses ``[K]`` of this update's ``z``: the next states encoded
        by the online encoder (detached, as DeepMDP's and DBC's code), DBC's pairs a per-seed
        random permutation of the batch (from each seed's own stream). ``"aux"`` is their weighted
        sum: transition + reward for DeepMDP, plus ``bisim_coef`` times the bisimulation loss for
        DBC (as DBC's ``bisim_coef * encoder_loss + transition_reward_loss``)."""
        if loss != "aux":
            return {}
        z, self._z = self._z, None
        with torch.no_grad():
            z_next = self.encoder(batch.get(("next", "observation")))
        if self.pairs:
            perm = self.parts.noise.normal(tuple(batch.batch_size), torch.float32, z.device).argsort(-1)
        action, reward = batch.get("action"), batch.get(("next", "reward"))
        with self.parts.precision.autocast():
            mu, sigma = self.models.predict(z, action)
            terms = {
                "transition": transition_nll(mu, sigma, z_next.detach()),
                "reward": reward_mse(self.models.reward(z, action), reward),
            }
            total = terms["transition"] + terms["reward"]
            if self.pairs:
                terms["bisim"] = bisimulation(z, reward, mu.detach(), sigma.detach(), perm, self.parts.gamma)
                total = total + self.config.bisim_coef * terms["bisim"]
            terms["aux"] = total
        return {name: t.float() for name, t in terms.items()}

    def on_after_step(self, _: None) -> None:
        self.encoder.update_target()


class DBC(LatentMethod):
    Config = DBCConfig
    pairs = True


class LatentEncoder(nn.Module):
    """K seed-batched MLP encoders ``obs -> hidden... -> latent_dim`` (LeakyReLU, no output
    activation: the sources' state-based ``mlp`` encoder) and their Polyak targets, of the sizes
    ``config`` and ``parts`` give, drawn from the networks' initialisation streams."""

    def __init__(self, config: DeepMDPConfig, parts: AgentParts) -> None:
        super().__init__()
        args = (parts.obs_dim, config.latent_dim, config.hidden_sizes, nn.LeakyReLU, parts.init_generators)
        self.net = SeedBatchedMLP(*args, parts.device)
        self.target = SeedBatchedMLP(*args, parts.device)  # drawn too (the streams' order), then overwritten
        self.target.load_state_dict(self.net.state_dict())
        self.target.requires_grad_(False)
        self.tau = float(config.encoder_tau)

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


class EncoderModule(nn.Module):
    """The actor's view of the encoder, ``phi(x).detach()``, for an encoder this module does not
    own (held outside ``nn.Module`` registration, as :class:`~absmask_rl.modules.mask.MaskedInput`
    holds a mask, so that it is not in the actor's parameters); a
    :class:`~absmask_rl.modules.mask.MaskModule` writes it to ``td["actor_latent"]``."""

    def __init__(self, encoder: LatentEncoder) -> None:
        super().__init__()
        object.__setattr__(self, "encoder", encoder)

    @torch.no_grad()
    def apply(self, x: Tensor) -> Tensor:
        return self.encoder.net(x)

    forward = apply


class LatentModels(nn.Module):
    """Seed-batched transition model ``(z, a) -> (mu, sigma)`` and reward model ``(z, a) -> r``,
    one hidden layer of ``config.model_hidden`` units each."""

    def __init__(self, config: DeepMDPConfig, parts: AgentParts) -> None:
        super().__init__()
        size, hidden = config.latent_dim + parts.action_dim, [config.model_hidden]
        generators, device = parts.init_generators, parts.device
        self.transition = SeedBatchedMLP(
            size, 2 * config.latent_dim, hidden, nn.ReLU, generators, device, True
        )
        self.reward = SeedBatchedMLP(size, 1, hidden, nn.ReLU, generators, device, True)

    def predict(self, z: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        mu, raw = self.transition(z, action).chunk(2, -1)
        return mu, MIN_SIGMA + (MAX_SIGMA - MIN_SIGMA) * torch.sigmoid(raw)


def transition_nll(mu: Tensor, sigma: Tensor, z_next: Tensor) -> Tensor:
    """``[K]``: mean over the batch and latent dims of ``0.5 ((mu - z') / sigma)^2 + log sigma``."""
    diff = (mu - z_next) / sigma
    return (0.5 * diff.pow(2) + sigma.log()).mean((-2, -1))


def reward_mse(predicted: Tensor, reward: Tensor) -> Tensor:
    """``[K]``: mean squared error of the predicted rewards (``[K, B, 1]``)."""
    return (predicted - reward).pow(2).mean((-2, -1))


def bisimulation(z: Tensor, reward: Tensor, mu: Tensor, sigma: Tensor, perm: Tensor, gamma: float) -> Tensor:
    """``[K]``: DBC's loss between each sample ``i`` and ``j = perm[i]`` (``perm`` is ``[K, B]``)."""

    def pair(x: Tensor) -> Tensor:
        return x.gather(1, perm.unsqueeze(-1).expand_as(x))

    z_dist = (z - pair(z)).abs().sum(-1)
    r_dist = (reward - pair(reward)).abs().squeeze(-1)
    w2 = ((mu - pair(mu)).pow(2).sum(-1) + (sigma - pair(sigma)).pow(2).sum(-1)).sqrt()
    return (z_dist - (r_dist + gamma * w2)).pow(2).mean(-1)
