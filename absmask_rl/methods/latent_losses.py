"""The auxiliary losses of DeepMDP and DBC on the encoder's latent ``z = phi(s)`` (``aux=``).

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

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from absmask_rl.modules.seed_batched import SeedBatchedMLP

MIN_SIGMA, MAX_SIGMA = 1e-4, 10.0


class LatentModels(nn.Module):
    """Seed-batched transition model ``(z, a) -> (mu, sigma)`` and reward model ``(z, a) -> r``."""

    def __init__(
        self,
        latent_dim: int,
        action_dim: int,
        hidden: int,
        generators: Sequence[torch.Generator],
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        size = latent_dim + action_dim
        self.transition = SeedBatchedMLP(size, 2 * latent_dim, [hidden], nn.ReLU, generators, device, True)
        self.reward = SeedBatchedMLP(size, 1, [hidden], nn.ReLU, generators, device, True)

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


@dataclass
class LatentLosses:
    """The auxiliary loss of ``aux=name`` (``deepmdp``: transition + reward; ``dbc``: those plus
    ``bisim_coef`` times the bisimulation loss, as DBC's ``bisim_coef * encoder_loss +
    transition_reward_loss``)."""

    name: str
    models: LatentModels
    gamma: float
    bisim_coef: float = 0.0

    def __call__(
        self, z: Tensor, z_next: Tensor, action: Tensor, reward: Tensor, perm: Tensor | None
    ) -> dict[str, Tensor]:
        """Per-seed ``[K]`` terms and their weighted sum ``"aux"``; ``z_next`` is detached here."""
        mu, sigma = self.models.predict(z, action)
        terms = {
            "transition": transition_nll(mu, sigma, z_next.detach()),
            "reward": reward_mse(self.models.reward(z, action), reward),
        }
        total = terms["transition"] + terms["reward"]
        if self.name == "dbc":
            terms["bisim"] = bisimulation(z, reward, mu.detach(), sigma.detach(), perm, self.gamma)
            total = total + self.bisim_coef * terms["bisim"]
        terms["aux"] = total
        return terms
