"""DQN on the toy MDP for many independent seeds at once, through TorchRL's ``DQNLoss`` (§6.2).

Protocol (paper §6.2 and the released code): an MLP 10-10 ReLU, Adam 1e-3, batch 64, a replay of
10k transitions, epsilon-greedy from 1.0 multiplied by 0.995 after each episode down to 0.01, a
hard target update every 100 episodes, one update per environment step once the replay holds a
batch, and 10-step episodes starting from ``s ~ U(0, 1)``.

Our default is consistent where the released code is not: one ``gamma`` for the DQN and for the
ground truth, and the 10-step time limit is a truncation (``done`` but not ``terminated``, so
``DQNLoss``'s TD(0) target bootstraps through it). ``time_limit_terminal=True`` restores the
released code's choice.

Seeds run in lockstep as one batch (:class:`SeedBatchedQNet`, :class:`SeedReplay`), but each is an
independent experiment: its own weights, replay, distractor constants and random numbers (drawn
per episode from the seed's own generator), and the summed loss ``sum_seed mean_batch (Q - y)^2``
gives every seed the gradient of its own mean loss.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor
from torchrl.data import Categorical
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate

from absmask_rl.studies.batched_qnet import SeedBatchedQNet
from absmask_rl.studies.replay import SeedReplay
from absmask_rl.studies.seeds import generators
from absmask_rl.studies.toy_distractors import SeedDistractors
from absmask_rl.studies.toy_mdp import N_ACTIONS, RandMDP


@dataclass(frozen=True)
class DQNSettings:
    """The DQN protocol; defaults are the paper's (§6.2) with our consistent ``gamma``."""

    episodes: int = 2000
    episode_length: int = 10
    gamma: float = 0.9
    hidden: tuple[int, ...] = (10, 10)
    lr: float = 1e-3
    batch_size: int = 64
    buffer_size: int = 10_000
    eps_start: float = 1.0
    eps_decay: float = 0.995
    eps_end: float = 0.01
    target_update_episodes: int = 100
    time_limit_terminal: bool = False


def make_loss(qnet: SeedBatchedQNet, gamma: float) -> DQNLoss:
    """TorchRL's ``DQNLoss`` (TD(0) target from a delayed copy) with per-sample losses."""
    actor = QValueActor(
        qnet, in_keys=["observation"], spec=Categorical(N_ACTIONS), action_space="categorical"
    )
    loss = DQNLoss(actor, delay_value=True, action_space="categorical", reduction="none")
    loss.make_value_estimator(gamma=gamma)
    return loss


@dataclass(frozen=True)
class _EpisodeNoise:
    """Every random number one episode needs, per seed (drawn in one call per seed)."""

    initial_state: Tensor  # (S,)
    reset_controllable: Tensor  # (S, n_con)
    uncontrollable: Tensor  # (S, L + 1, n_unc)
    explore: Tensor  # (S, L)
    random_action: Tensor  # (S, L)
    replay: Tensor  # (S, L, batch)

    @classmethod
    def draw(
        cls, gens: Sequence[torch.Generator], n_con: int, n_unc: int, length: int, batch: int
    ) -> _EpisodeNoise:
        sizes = [1, n_con, (length + 1) * n_unc, length, length, length * batch]
        u = torch.stack([torch.rand(sum(sizes), generator=g, dtype=torch.float64) for g in gens])
        parts = u.split(sizes, dim=-1)
        s = len(gens)
        return cls(
            initial_state=parts[0][:, 0].float(),
            reset_controllable=parts[1].float(),
            uncontrollable=parts[2].reshape(s, length + 1, n_unc).float(),
            explore=parts[3].float(),
            random_action=(parts[4] * N_ACTIONS).long().clamp_max(N_ACTIONS - 1),
            replay=parts[5].reshape(s, length, batch),
        )


def observe(state: Tensor, distractors: Tensor | None) -> Tensor:
    """The network input ``(s, x_con, x_unc)`` (or ``s`` alone for the oracle)."""
    s = state.unsqueeze(-1)
    return s if distractors is None else torch.cat([s, distractors], -1)


def train_dqn(
    qnet: SeedBatchedQNet,
    mdp: RandMDP,
    seeds: Sequence[int],
    settings: DQNSettings,
    distractors: SeedDistractors | None,
    noise_shape: tuple[int, int],
    replay: SeedReplay | None = None,
) -> dict[str, Tensor]:
    """Train ``qnet`` in place; returns per-episode diagnostics of shape (episodes, S).

    ``replay`` may be passed in to inspect what was stored; by default a fresh one is made.

    ``noise_shape = (n_con, n_unc)`` fixes the layout of each episode's random numbers, the same
    for every variant, so the oracle, full and mask agents of one seed see the same initial states,
    exploration coins and replay draws (a paired design) whatever their inputs are.
    """
    n_seeds, length, batch = len(seeds), settings.episode_length, settings.batch_size
    loss_module = make_loss(qnet, settings.gamma)
    target_updater = HardUpdate(loss_module, value_network_update_interval=settings.target_update_episodes)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=settings.lr)
    if replay is None:
        replay = SeedReplay(n_seeds, settings.buffer_size, qnet.n_inputs)
    gens = generators(seeds, "env")
    n_con, n_unc = noise_shape
    returns = torch.zeros(settings.episodes, n_seeds)
    losses = torch.full((settings.episodes, n_seeds), float("nan"))
    epsilon = settings.eps_start
    for episode in range(settings.episodes):
        noise = _EpisodeNoise.draw(gens, n_con, n_unc, length, batch)
        state = noise.initial_state
        x = None
        if distractors is not None:
            x = distractors.at_reset(
                noise.reset_controllable[:, : distractors.n_controllable],
                noise.uncontrollable[:, 0, : distractors.n_uncontrollable],
            )
        obs = observe(state, x)
        episode_loss = torch.zeros(n_seeds)
        n_updates = 0
        for t in range(length):
            with torch.no_grad():
                greedy = qnet(obs).argmax(-1)
            action = torch.where(noise.explore[:, t] < epsilon, noise.random_action[:, t], greedy)
            next_state = mdp.next_state(state, action)
            reward = mdp.reward(state)
            if distractors is not None:
                x = distractors.after_step(
                    action, noise.uncontrollable[:, t + 1, : distractors.n_uncontrollable]
                )
            next_obs = observe(next_state, x)
            last = t == length - 1
            replay.add(
                obs, action, reward, next_obs, done=last, terminated=last and settings.time_limit_terminal
            )
            returns[episode] += reward
            if replay.size >= batch:
                sample = replay.sample(replay.indices(noise.replay[:, t]))
                per_seed = loss_module(sample)["loss"].mean(-1)
                optimizer.zero_grad(set_to_none=True)
                per_seed.sum().backward()
                optimizer.step()
                episode_loss += per_seed.detach()
                n_updates += 1
            state, obs = next_state, next_obs
        if n_updates:
            losses[episode] = episode_loss / n_updates
        epsilon = max(settings.eps_end, epsilon * settings.eps_decay)
        target_updater.step()
    return {"return": returns, "td_loss": losses}


def evaluation_q(qnet: SeedBatchedQNet, states: Tensor, distractors: Tensor | None) -> Tensor:
    """``Q(s, a)`` of every seed on ``states`` (n,), shape (S, n, 2).

    ``distractors`` (S, n_d) are the fixed distractor inputs appended to every evaluation state.
    """
    s = states.to(torch.float32).expand(qnet.n_seeds, -1)
    x = None if distractors is None else distractors.unsqueeze(1).expand(-1, states.numel(), -1)
    with torch.no_grad():
        return qnet(observe(s, x))
