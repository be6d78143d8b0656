"""Study B (§6.2, Fig. 4, 11, 12): DQN policy evaluation in the toy MDP with and without a mask.

For each variant (``oracle``: input ``s``; ``full``: ``s`` plus the distractors; ``mask``: the same
input through the mask) and each seed, a DQN is trained and its ``Q(s, a)`` on the 20 grid states is
compared to value iteration's ``Q*``. Statistics: per state and action the mean squared error over
seeds with a 95 % band, and a paired t-test of mask against full across seeds.

Default protocol (consistent): one ``gamma`` for the DQN and the ground truth, the time limit a
truncation, and evaluation inputs built from each seed's own training constants (``x_con = b``,
the value at ``a = 0``; ``x_unc = mu``, the mean). ``reference_protocol=true`` reproduces the
released code instead: DQN ``gamma = reference_gamma`` (0.99) against a ``gamma`` ground truth,
the time limit as a terminal state, and evaluation constants ``b, mu`` drawn afresh.

**The MDP.** The generator is ``RandMDP`` of Yang et al. (2022, "Overcoming the spectral bias of
neural value approximation"): a state ``s`` in [0, 1], two actions, and for each action a
deterministic next state given by the continuous piecewise-linear map through ``(0, v0), (k0, v1),
(k1, v2), (1, v3)``. The reward is the current state, ``r(s, a) = s``. From
``numpy.random.RandomState(seed)`` the generator draws, in this order, an initial state, the kinks
``rand(2, 2)`` (sorted per action) and the node values ``rand(2, 4)``; keeping that order keeps MDP
seed 0 the MDP of the paper's figures. Ground truth (§6.2): the state space is discretised to
``linspace(0, 1, n)``, each next state is snapped to the nearest grid point and value iteration
runs to a sup-norm change below ``tol``.

**DQN** (:func:`train_dqn`), for many independent seeds at once, through TorchRL's ``DQNLoss``.
Protocol (paper §6.2 and the released code): an MLP 10-10 ReLU, Adam 1e-3, batch 64, a replay of
10k transitions, epsilon-greedy from 1.0 multiplied by 0.995 after each episode down to 0.01, a
hard target update every 100 episodes, one update per environment step once the replay holds a
batch, and 10-step episodes starting from ``s ~ U(0, 1)``. Our default is consistent where the
released code is not: one ``gamma`` for the DQN and for the ground truth, and the 10-step time
limit is a truncation (``done`` but not ``terminated``, so ``DQNLoss``'s TD(0) target bootstraps
through it). ``time_limit_terminal=True`` restores the released code's choice.

Seeds run in lockstep as one batch (:class:`SeedBatchedQNet`, :class:`SeedReplay`), but each is an
independent experiment: its own weights, replay, distractor constants and random numbers (drawn
per episode from the seed's own generator), and the summed loss ``sum_seed mean_batch (Q - y)^2``
gives every seed the gradient of its own mean loss.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from omegaconf import DictConfig
from tensordict import TensorDict
from torch import Tensor, nn
from torchrl.data import Categorical
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate

from absmask_rl.envs.distractors.family import PAPER_OPTIONS, DistractorFamily
from absmask_rl.envs.distractors.transform import draw_parameters
from absmask_rl.modules.mask import InputMask
from absmask_rl.modules.networks import SeedBatchedMLP
from absmask_rl.studies import common
from absmask_rl.studies.common import MeanCI, PairedTest

log = logging.getLogger(__name__)

N_ACTIONS = 2


@dataclass(frozen=True)
class RandMDP:
    """Kinks ``(2, 2)`` and node values ``(2, 4)`` of the two actions' piecewise-linear maps."""

    initial_state: float
    kinks: np.ndarray
    values: np.ndarray

    @classmethod
    def generate(cls, seed: int) -> RandMDP:
        rng = np.random.RandomState(seed)
        initial_state = float(rng.rand())
        kinks = np.sort(rng.rand(N_ACTIONS, 2), axis=-1)
        values = rng.rand(N_ACTIONS, 4)
        return cls(initial_state, kinks, values)

    @property
    def nodes(self) -> np.ndarray:
        """The x coordinates ``(0, k0, k1, 1)`` of each action's map, shape ``(2, 4)``."""
        return np.pad(self.kinks, ((0, 0), (1, 1)), constant_values=(0.0, 1.0))

    def next_state(self, state: Tensor, action: Tensor) -> Tensor:
        """The deterministic next state for any batch shape (``action`` holds 0 or 1)."""
        nodes, values = (
            torch.as_tensor(a, dtype=state.dtype, device=state.device)[action.long()]
            for a in (self.nodes, self.values)
        )
        segment = (state.unsqueeze(-1) >= nodes[..., 1:3]).sum(-1).clamp_max(2).unsqueeze(-1)
        x_lo, x_hi = (nodes.gather(-1, segment + i).squeeze(-1) for i in (0, 1))
        v_lo, v_hi = (values.gather(-1, segment + i).squeeze(-1) for i in (0, 1))
        width = (x_hi - x_lo).clamp_min(torch.finfo(state.dtype).tiny)
        return v_lo + (v_hi - v_lo) * (state - x_lo) / width

    @staticmethod
    def reward(state: Tensor) -> Tensor:
        """``r(s, a) = s``: the reward is the state the action is taken in."""
        return state


@dataclass(frozen=True)
class DiscreteMDP:
    """The grid MDP: ``states`` (n), ``rewards`` (n, 2) and ``next_index`` (n, 2) into the grid."""

    states: np.ndarray
    rewards: np.ndarray
    next_index: np.ndarray


def discretise(mdp: RandMDP, n_states: int) -> DiscreteMDP:
    """Snap ``mdp`` to ``linspace(0, 1, n_states)`` (nearest grid point, first on ties)."""
    states = np.linspace(0.0, 1.0, n_states)
    grid = torch.as_tensor(states, dtype=torch.float64)
    next_index = np.empty((n_states, N_ACTIONS), dtype=np.int64)
    for action in range(N_ACTIONS):
        nxt = mdp.next_state(grid, torch.full((n_states,), action)).numpy()
        next_index[:, action] = np.abs(states[None, :] - nxt[:, None]).argmin(-1)
    rewards = np.repeat(states[:, None], N_ACTIONS, axis=1)
    return DiscreteMDP(states, rewards, next_index)


def bellman_optimality(q: np.ndarray, mdp: DiscreteMDP, gamma: float) -> np.ndarray:
    """``(T Q)(s, a) = r(s, a) + gamma * max_a' Q(s'(s, a), a')``."""
    return mdp.rewards + gamma * q.max(-1)[mdp.next_index]


def value_iteration(mdp: DiscreteMDP, gamma: float, tol: float = 1e-5) -> tuple[np.ndarray, int]:
    """``Q*`` on the grid (iterate ``T`` from 0 until the sup-norm change is below ``tol``)."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"value iteration needs 0 <= gamma < 1, got {gamma}")
    q = np.zeros_like(mdp.rewards)
    for iterations in itertools.count(1):
        new = bellman_optimality(q, mdp, gamma)
        change = np.abs(new - q).max()
        q = new
        if change < tol:
            return q, iterations


TOY_FAMILY = DistractorFamily(options={**PAPER_OPTIONS, "weight_high": 0.5})


@dataclass(frozen=True)
class SeedDistractors:
    """``W`` (S, n_con), ``b`` (S, n_con), ``mu`` (S, n_unc), ``delta`` (S, n_unc) for S seeds:
    the toy MDP's distractors, one independent set of constants per seed (§6.2, Eq. 3-4).

    The constants come from the paper family's kinds
    (:func:`~absmask_rl.envs.distractors.transform.draw_parameters`)
    with ``weight_high=0.5`` (``W ~ U(0, 1/2)`` for the scalar action, ``b, mu ~ U(1, 2)``,
    ``delta = 1``), and the values follow the foundation's ``Distractors`` transform: ``x_con = W a + b``
    after a step, ``x_con ~ U(b - 1, b + 1)`` at reset, ``x_unc ~ U(mu - delta, mu + delta)`` always.

    Why not the ``Distractors`` transform itself: all sub-envs of a batched env share its one set of
    constants, while the seeds batched here are separate experiments that each need their own; and it
    reads a float action of size ``|A|``, whereas the DQN acts with one-hot or index actions.
    """

    weight: Tensor
    bias: Tensor
    mean: Tensor
    delta: Tensor

    @classmethod
    def sample(
        cls, seeds: Sequence[int], n_controllable: int, n_uncontrollable: int, stream: str = "distractors"
    ) -> SeedDistractors:
        """Draw each seed's constants from that seed's own generator."""
        kinds = TOY_FAMILY.kinds(n_controllable, n_uncontrollable, action_dim=1, relevant_dim=1)
        params = [draw_parameters(kinds, g) for g in common.generators(seeds, stream)]

        def stacked(name: str, n: int) -> Tensor:
            return torch.stack([p[name] for p in params]) if n else torch.zeros(len(params), 0)

        return cls(
            weight=stacked("weight", n_controllable).flatten(1),  # (S, n_con, 1): a scalar action
            bias=stacked("bias", n_controllable),
            mean=stacked("mean", n_uncontrollable),
            delta=stacked("delta", n_uncontrollable),
        )

    @property
    def n_controllable(self) -> int:
        return self.bias.shape[-1]

    @property
    def n_uncontrollable(self) -> int:
        return self.mean.shape[-1]

    def uncontrollable(self, u: Tensor) -> Tensor:
        """``U(mu - delta, mu + delta)`` from uniforms ``u`` in [0, 1) of shape (S, n_unc)."""
        return self.mean - self.delta + 2 * self.delta * u

    def at_reset(self, u_con: Tensor, u_unc: Tensor) -> Tensor:
        """Distractors of a first observation: ``x_con ~ U(b - 1, b + 1)``."""
        return torch.cat([self.bias - 1 + 2 * u_con, self.uncontrollable(u_unc)], -1)

    def after_step(self, action: Tensor, u_unc: Tensor) -> Tensor:
        """Distractors after taking ``action`` (S,): ``x_con = W a + b``."""
        x_con = torch.addcmul(self.bias, self.weight, action.to(self.weight.dtype).unsqueeze(-1))
        return torch.cat([x_con, self.uncontrollable(u_unc)], -1)

    def at_evaluation(self) -> Tensor:
        """The fixed distractors of the evaluation inputs: ``b`` (``a = 0``) and ``mu`` (mean)."""
        return torch.cat([self.bias, self.mean], -1)


class SeedBatchedQNet(nn.Module):
    """``n_seeds`` ReLU MLPs ``n_inputs -> hidden... -> n_actions``; input ``(S, ..., n_inputs)``.

    Each seed has its own weights (PyTorch's default ``nn.Linear`` initialisation, drawn from the
    seed's own generator) in the stack's :class:`SeedBatchedMLP`: a layer is one ``baddbmm`` over the
    seed dimension, so no weight or gradient is shared between seeds and Adam, being elementwise, keeps
    them independent too. Running the seeds as a batch is what makes the full Study B budget (1.2M DQN
    updates) fit in minutes on a CPU.

    With ``mask=True`` the input first goes through the foundation's :class:`InputMask`
    (``alpha = sigmoid(temperature * phi)``, ``phi = 0`` at start), one row of gates per seed. The
    mask is part of the Q-network, so DQN's target network carries a copy of it that the hard target
    update refreshes, as in the released code (the SAC stack instead shares the online mask with its
    target critics).
    """

    def __init__(
        self,
        n_inputs: int,
        n_actions: int,
        hidden: Sequence[int],
        weight_generators: Sequence[torch.Generator],
        mask: bool = False,
        temperature: float = 1.0,
    ) -> None:
        super().__init__()
        self.n_seeds, self.n_inputs = len(weight_generators), n_inputs
        self.mlp = SeedBatchedMLP(n_inputs, n_actions, hidden, nn.ReLU, weight_generators)
        self.mask = InputMask(n_inputs, temperature, n_seeds=self.n_seeds) if mask else None

    def alpha(self) -> Tensor | None:
        """The gates ``(S, n_inputs)``, or ``None`` without a mask."""
        return None if self.mask is None else self.mask.alpha()

    def forward(self, x: Tensor) -> Tensor:
        return self.mlp(x if self.mask is None else self.mask(x))


class SeedReplay:
    """``capacity`` transitions for each of ``n_seeds`` seeds, oldest overwritten first, stored as
    one ``(S, capacity)`` ring of tensors (§6.2).

    All seeds of the toy study step in lockstep (fixed-length episodes), so they share the write
    position and fill level, but each seed samples only its own transitions, with indices drawn from
    its own generator (uniform with replacement, like TorchRL's ``RandomSampler``). ``storage`` is
    one ``(S, capacity)`` ``TensorDict`` with the keys ``DQNLoss`` reads, and a sample a
    ``(S, batch)`` one indexed from it.
    """

    def __init__(self, n_seeds: int, capacity: int, n_inputs: int) -> None:
        if capacity <= 0:
            raise ValueError(f"replay capacity must be > 0, got {capacity}")
        self.capacity = capacity
        shape = (n_seeds, capacity)
        flag = torch.zeros(*shape, 1, dtype=torch.bool)
        self.storage = TensorDict(
            {
                "observation": torch.zeros(*shape, n_inputs),
                "action": torch.zeros(shape, dtype=torch.long),
                "next": {
                    "observation": torch.zeros(*shape, n_inputs),
                    "reward": torch.zeros(*shape, 1),
                    "done": flag,
                    "terminated": flag.clone(),
                },
            },
            batch_size=shape,
        )
        self.position = 0
        self.size = 0
        self._rows = torch.arange(n_seeds).unsqueeze(-1)

    def add(
        self,
        observation: Tensor,
        action: Tensor,
        reward: Tensor,
        next_observation: Tensor,
        done: bool,
        terminated: bool,
    ) -> None:
        """Append one transition per seed (tensors with leading dimension S)."""
        i = self.position
        step = {"observation": next_observation, "reward": reward.unsqueeze(-1)}
        self.storage[:, i] = {"observation": observation, "action": action, "next": step}
        self.storage["next", "done"][:, i] = done
        self.storage["next", "terminated"][:, i] = terminated
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def indices(self, uniforms: Tensor) -> Tensor:
        """Map uniforms in [0, 1) of shape (S, batch) to stored positions."""
        return (uniforms * self.size).long().clamp_max(self.size - 1)

    def sample(self, index: Tensor) -> TensorDict:
        """The transitions at ``index`` (S, batch), as a ``(S, batch)`` TensorDict."""
        return self.storage[self._rows, index]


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
    gens = common.generators(seeds, "env")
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


VARIANTS = ("oracle", "full", "mask")


RULES = {
    **dict.fromkeys(
        ("n_seeds", "episodes", "episode_length", "batch_size", "buffer_size", "target_update_episodes"),
        common.POSITIVE_INT,
    ),
    "n_states": ("integers >= 2", lambda v: common.POSITIVE_INT[1](v) and v >= 2),
    **dict.fromkeys(("mdp_seed", "n_controllable", "n_uncontrollable"), common.NON_NEGATIVE_INT),
    **dict.fromkeys(("temperature", "lr", "vi_tolerance"), common.POSITIVE),
    "gamma": common.interval(0.0, 1.0, closed_high=False),
    "reference_gamma": common.interval(0.0, 1.0, closed_high=False),
    "eps_start": common.interval(0.0, 1.0),
    "eps_end": common.interval(-1e-12, 1.0),
    "eps_decay": common.interval(0.0, 1.0),
    "significance": common.interval(0.0, 1.0, closed_high=False),
    "reference_protocol": common.BOOL,
}


def validate(cfg: DictConfig) -> None:
    s = cfg.study
    common.check_choices("study.variants", s.variants, VARIANTS)
    common.check_all(s, "study", RULES)
    common.check_list("study.hidden", s.hidden, common.POSITIVE_INT)


def evaluation_distractors(training: SeedDistractors, seeds: list[int], reference: bool) -> torch.Tensor:
    """The fixed distractor inputs (S, n_con + n_unc) appended to every evaluation state.

    Default: the seed's own training constants, ``x_con = b`` (``a = 0``) and ``x_unc = mu``.
    Reference protocol: the same construction from constants drawn afresh, as the released code does.
    """
    if reference:
        training = SeedDistractors.sample(
            seeds, training.n_controllable, training.n_uncontrollable, "reference_eval"
        )
    return training.at_evaluation()


def _comparison_summary(test: PairedTest) -> dict[str, Any]:
    per_action = {
        str(a): {"mask_better": int(test.a_lower[:, a].sum()), "mask_worse": int(test.a_higher[:, a].sum())}
        for a in range(N_ACTIONS)
    }
    return {
        "mask_better": int(test.a_lower.sum()),
        "mask_worse": int(test.a_higher.sum()),
        "not_significant": int((~test.significant).sum()),
        "cells": int(test.significant.size),
        "per_action": per_action,
    }


def run(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    s = cfg.study
    seeds = [cfg.seed + k for k in range(s.n_seeds)]
    mdp = RandMDP.generate(s.mdp_seed)
    grid = discretise(mdp, s.n_states)
    q_true, vi_iterations = value_iteration(grid, s.gamma, s.vi_tolerance)
    reference = bool(s.reference_protocol)
    settings = DQNSettings(  # the config's keys of that name; gamma, hidden and the time limit set here
        **{
            **{f.name: s[f.name] for f in fields(DQNSettings) if f.name in s},
            "hidden": tuple(s.hidden),
            "gamma": s.reference_gamma if reference else s.gamma,
            "time_limit_terminal": reference,
        }
    )
    n_con, n_unc = s.n_controllable, s.n_uncontrollable
    distractors = SeedDistractors.sample(seeds, n_con, n_unc)
    evaluation_inputs = evaluation_distractors(distractors, seeds, reference)
    states = torch.as_tensor(grid.states)
    errors: dict[str, np.ndarray] = {}
    q_values: dict[str, np.ndarray] = {}
    training: dict[str, dict[str, np.ndarray]] = {}
    runtime: dict[str, float] = {}
    gates = None
    for variant in s.variants:
        with_distractors = variant != "oracle"
        qnet = SeedBatchedQNet(
            1 + (n_con + n_unc) * with_distractors,
            N_ACTIONS,
            settings.hidden,
            common.generators(seeds, "weights"),
            mask=variant == "mask",
            temperature=s.temperature,
        )
        log.info("Study B: training %s (%d seeds x %d episodes)", variant, len(seeds), s.episodes)
        start = time.perf_counter()
        diagnostics = train_dqn(
            qnet, mdp, seeds, settings, distractors if with_distractors else None, (n_con, n_unc)
        )
        runtime[variant] = time.perf_counter() - start
        log.info("Study B: %s trained in %.1f s", variant, runtime[variant])
        q = evaluation_q(qnet, states, evaluation_inputs if with_distractors else None)
        q_values[variant] = q.double().numpy()
        errors[variant] = (q_values[variant] - q_true[None]) ** 2
        training[variant] = {k: v.numpy() for k, v in diagnostics.items()}
        if variant == "mask":
            gates = qnet.alpha().detach().double().numpy()
    test = None
    if "mask" in errors and "full" in errors:
        test = common.paired_test(errors["mask"], errors["full"], alpha=s.significance)
    bands = {v: common.mean_ci(e, axis=0) for v, e in errors.items()}
    _write_tables(run_dir, grid, q_true, seeds, q_values, errors, bands, test, training, gates, n_con, n_unc)
    title = f"T = {s.temperature:g}, {len(seeds)} seeds, {s.episodes} episodes" + (
        ", reference protocol" if reference else ""
    )
    plot_q_errors(
        grid.states, bands, None if test is None else test.significant, run_dir / "q_error.png", title
    )
    summary = {
        "study": "toy_mdp",
        "seeds": seeds,
        "temperature": s.temperature,
        "reference_protocol": reference,
        "gamma_ground_truth": s.gamma,
        "gamma_dqn": settings.gamma,
        "time_limit": "terminal" if reference else "truncation",
        "evaluation_distractors": "fresh constants" if reference else "training constants (b, mu)",
        "mdp_seed": s.mdp_seed,
        "n_seeds": len(seeds),
        "episodes": s.episodes,
        "value_iteration_iterations": vi_iterations,
        "significance": s.significance,
        "mean_squared_error": {v: _seed_average(e) for v, e in errors.items()},
        "mask_vs_full": None if test is None else _comparison_summary(test),
        "final_gates": None if gates is None else _gate_summary(gates, n_con),
        "runtime_seconds": {**runtime, "total": sum(runtime.values())},
    }
    common.write_summary(run_dir, summary)
    log.info("Study B done: %s", {k: summary[k] for k in ("mean_squared_error", "mask_vs_full")})
    return summary


def _seed_average(err: np.ndarray) -> dict[str, float]:
    """Mean over states and actions per seed, then mean and 95 % band over seeds."""
    band = common.mean_ci(err.reshape(err.shape[0], -1).mean(-1), axis=0)
    return {"mean": float(band.mean), "ci95_low": float(band.low), "ci95_high": float(band.high)}


def _gate_summary(gates: np.ndarray, n_con: int) -> dict[str, Any]:
    """The mean gate of the state, the controllable and the uncontrollable inputs (None: no input)."""
    groups = zip(
        ("state", "controllable", "uncontrollable"), np.split(gates, [1, 1 + n_con], axis=1), strict=True
    )
    return {name: float(g.mean()) if g.size else None for name, g in groups}


def _write_tables(
    run_dir: Path,
    grid: DiscreteMDP,
    q_true: np.ndarray,
    seeds: list[int],
    q_values: dict[str, np.ndarray],
    errors: dict[str, np.ndarray],
    bands: dict[str, MeanCI],
    test: PairedTest | None,
    training: dict[str, dict[str, np.ndarray]],
    gates: np.ndarray | None,
    n_con: int,
    n_unc: int,
) -> None:
    variants = list(errors)
    cells = [(i, float(grid.states[i]), a) for i in range(grid.states.size) for a in range(N_ACTIONS)]
    common.write_csv(
        run_dir / "ground_truth.csv",
        ["state_index", "state", "action", "next_state_index", "q_true"],
        [[i, s, a, int(grid.next_index[i, a]), float(q_true[i, a])] for i, s, a in cells],
    )
    header = ["state_index", "state", "action", "q_true"]
    header += [f"{v}_{k}" for v in variants for k in ("mse_mean", "mse_ci_low", "mse_ci_high")]
    header += ["mask_minus_full", "t_statistic", "p_value", "significant", "direction"]
    rows = []
    for i, s, a in cells:
        row: list[Any] = [i, s, a, float(q_true[i, a])]
        row += [float(x[i, a]) for v in variants for x in (bands[v].mean, bands[v].low, bands[v].high)]
        if test is None:
            row += [""] * 5
        else:
            direction = "better" if test.a_lower[i, a] else "worse" if test.a_higher[i, a] else ""
            row += [float(x[i, a]) for x in (test.mean_difference, test.statistic, test.p_value)]
            row += [bool(test.significant[i, a]), direction]
        rows.append(row)
    common.write_csv(run_dir / "q_errors.csv", header, rows)
    common.write_csv(
        run_dir / "q_errors_per_seed.csv",
        ["variant", "seed", "state_index", "state", "action", "q", "q_true", "squared_error"],
        [
            [v, seed, i, s, a, float(q_values[v][k, i, a]), float(q_true[i, a]), float(errors[v][k, i, a])]
            for v in variants
            for k, seed in enumerate(seeds)
            for i, s, a in cells
        ],
    )
    train_rows = []
    for v in variants:
        ret, loss = training[v]["return"], training[v]["td_loss"]
        for e in range(ret.shape[0]):
            td_loss = float(np.nanmean(loss[e])) if np.isfinite(loss[e]).any() else float("nan")
            train_rows.append([v, e, float(ret[e].mean()), td_loss])
    common.write_csv(
        run_dir / "training.csv", ["variant", "episode", "return_mean", "td_loss_mean"], train_rows
    )
    if gates is not None:
        labels = ["state", *(f"controllable[{i}]" for i in range(n_con))]
        labels += [f"uncontrollable[{i}]" for i in range(n_unc)]
        rows = [
            [seed, label, float(gates[k, j])]
            for k, seed in enumerate(seeds)
            for j, label in enumerate(labels)
        ]
        common.write_csv(run_dir / "gates.csv", ["seed", "input", "gate"], rows)


def plot_q_errors(
    states: np.ndarray, errors: Mapping[str, MeanCI], significant: np.ndarray | None, path: Path, title: str
) -> Path:
    """Fig. 4: per-state squared Q error, one panel per action; stars where mask vs full differ.

    ``errors[variant]`` holds arrays of shape (n_states, 2); ``significant`` is (n_states, 2).
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for action, ax in enumerate(axes):
        for name, band in errors.items():
            common.plot_band(
                ax, states, MeanCI(band.mean[:, action], band.low[:, action], band.high[:, action]), name
            )
        if significant is not None and significant[:, action].any():
            marked = states[significant[:, action]]
            ax.scatter(
                marked,
                np.zeros_like(marked),
                marker="*",
                color="black",
                s=60,
                zorder=5,
                label="mask vs full, p < alpha",
                clip_on=False,
            )
        ax.set_xlabel("state s")
        ax.set_title(f"action {action}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("squared error of Q(s, a)")
    axes[0].legend()
    fig.suptitle(title)
    return common.save_figure(fig, path)
