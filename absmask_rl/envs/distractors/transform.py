"""Task-irrelevant distractors appended to the observation (§5.1, Eq. 3-4), as a TorchRL transform.

The networks see one flat vector ``s = (x_rel, x_con, x_unc)``. The paper's family
(``distractors=paper``):

- controllable ``x_con = W a_t + b`` after a step with action ``a_t`` (no memory, no noise), and
  ``x_con ~ U(b - 1, b + 1)`` at reset;
- uncontrollable ``x_unc ~ U(mu - delta, mu + delta)``, fresh at every step and reset.

``W, b, mu`` are drawn once per experiment from a generator seeded by the experiment seed (not the
global RNG and not ``env.set_seed``, which never reaches a transform). The default ranges are those
of the paper's released code: ``W ~ U(0, 1/|A|)``, ``b ~ U(1, 2)``, ``mu ~ U(1, 2)``, ``delta = 1``.
The other families swap either block for another kind (:mod:`~absmask_rl.envs.distractors.kinds`).

The two transforms that change a family's whole observation or its reward are here too:

- ``distractors.projection=true`` (:class:`Projection`): the networks see ``y = A [s; n]``, a random
  orthogonal mixing of the task's inputs and the distractors, one matrix per seed (the "random
  projection" setup that stays hard for state abstraction in the metric-learning study, RLC 2025).
  A negative control for an input mask: every input is a mixture, so no per-input gate can keep
  the task and drop the distractors (the inputs are labelled ``mixed[i]`` and the gates' AUROC is
  not defined). ``A`` is orthogonal (the Q factor of a Gaussian matrix, signs fixed), so it is full
  rank with condition number 1 and keeps the inputs' scale. It is part of the observation
  function, not a distractor parameter: the training and evaluation envs of a seed share it (drawn
  from the seed's ``world`` stream), and :meth:`Projection.unmix` gives the probe the unmixed
  inputs.
- ``distractors.reward_coupling=c`` (:class:`RewardCoupling`): uncontrollable distractors that add
  to the reward, ``r' = r + c * g(x)`` with ``g(x)`` the mean over the uncontrollable inputs of
  ``x_k - mu_k``. With temporally correlated inputs (``reward_coupled`` uses Ornstein-Uhlenbeck
  noise) the term is predictable from the current inputs, so the distractors become relevant for
  value prediction while no action changes them: irrelevant for control. A limit case for
  "task-irrelevant". The transform comes after TorchRL's ``RewardSum``, so ``episode_reward`` (the
  evaluation return) stays the task's own return; the agent trains on ``r'``.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from absmask_rl.envs.distractors.kinds import GroupNoise, Kind, Parameters

OBSERVATION_KEY = "observation"
GROUPS = ("relevant", "controllable", "uncontrollable", "redundant", "mixed")
DISTRACTOR_GROUPS = ("controllable", "uncontrollable", "redundant")


def relevant_labels(observation_spec: Composite, keys: Sequence[str], batch_ndim: int = 0) -> list[str]:
    """``relevant:<key>[i]`` for every entry of DMC's observation dict, in concatenation order."""
    labels = []
    for key in keys:
        size = max(1, observation_spec[key].shape[batch_ndim:].numel())
        labels += [f"relevant:{key}[{i}]" for i in range(size)]
    return labels


def input_labels(relevant: Sequence[str], kinds: Sequence[Kind]) -> list[str]:
    """Labels of every input dimension the networks see, in order: the paper's kinds keep the
    paper's ``controllable[j]`` / ``uncontrollable[k]``, the others ``<group>:<kind>[k]``."""
    return list(relevant) + [label for kind in kinds for label in kind.labels()]


def label_group(label: str) -> str:
    """``relevant``, ``controllable``, ``uncontrollable``, ``redundant`` or ``mixed``."""
    return label.split(":", 1)[0].split("[", 1)[0]


def is_distractor(label: str) -> bool:
    """An input the mask should close (``mixed`` inputs of ``projection`` are neither)."""
    return label_group(label) in DISTRACTOR_GROUPS


def input_groups(labels: Sequence[str]) -> dict[str, list[int]]:
    """The indices of each input group's inputs: ``relevant``, ``controllable`` and
    ``uncontrollable`` always (empty where absent), ``redundant`` and ``mixed`` where present, and
    ``distractor``, every distractor input. What the records' gate means and the probe's group
    sensitivities are taken over."""
    groups = [label_group(label) for label in labels]
    present = [g for g in GROUPS if g in groups or g in GROUPS[:3]]
    out = {g: [i for i, h in enumerate(groups) if h == g] for g in present}
    out["distractor"] = [i for i, h in enumerate(groups) if h in DISTRACTOR_GROUPS]
    return out


def draw_parameters(kinds: Sequence[Kind], generator: torch.Generator, scale: float = 1.0) -> Parameters:
    """One seed's parameters of every kind, in order, from one generator (the paper's order:
    ``W, b`` then ``mu``, as the released code draws them)."""
    out: Parameters = {}
    for kind in kinds:
        if kind.n == 0:
            continue
        p = kind.draw(generator, scale)
        if set(p) & set(out):
            raise ValueError(f"kind {kind.name!r} reuses parameter names {sorted(set(p) & set(out))}")
        out.update(p)
    return out


def _stack(parameters: Sequence[Parameters], keys: Sequence[str]) -> Parameters:
    return {k: torch.stack([p[k] for p in parameters]) for k in keys}


class Distractors(Transform):
    """Append each kind's inputs to ``observation``, in the order of ``kinds``.

    The env's sub-envs form ``G`` equal groups, seed-major, one per seed of a seed batch: group
    ``g`` has its own parameters ``parameters[g]`` (one flat dict over all kinds: the paper's
    ``weight, bias, mean, delta``) and draws its noise from its own generator
    ``noise_generators[g]``, so a seed's distractors are those it would have alone. Sub-envs of a
    group (the episodes of one seed's evaluation) share the group's parameters. Each sub-env keeps
    each kind's state (the previous values of the kinds with memory); on a partial reset only the
    reset sub-envs get new values. ``resample(generators)`` draws a new set per group (the
    evaluation env re-draws at every evaluation, as the released code does); ``hold`` outputs
    every kind's centre instead (the probe's ``constant`` condition; the streams advance as usual).
    """

    def __init__(
        self,
        kinds: Sequence[Kind],
        parameters: Parameters | Sequence[Parameters],
        noise_generators: torch.Generator | Sequence[torch.Generator],
        in_key: str = OBSERVATION_KEY,
    ) -> None:
        super().__init__(in_keys=[in_key], out_keys=[in_key])
        self.kinds = [k for k in kinds if k.n > 0]
        if isinstance(noise_generators, torch.Generator):
            noise_generators = [noise_generators]
        self.noise_generators = list(noise_generators)
        self.hold = False
        self._states: list[Tensor] | None = None
        self.set_parameters(parameters)

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        """One seed's parameters of every kind (``scale``: the probe's ``shift_x<f>``)."""
        return draw_parameters(self.kinds, generator, scale)

    def set_parameters(self, parameters: Parameters | Sequence[Parameters]) -> None:
        if isinstance(parameters, dict):
            parameters = [parameters]
        if len(parameters) != len(self.noise_generators):
            raise ValueError(
                f"one noise generator per parameter set: {len(parameters)} sets, "
                f"{len(self.noise_generators)} generators"
            )
        self.parameters_ = [dict(p) for p in parameters]
        self._stacked = [k.prepare(_stack(self.parameters_, k.parameters)) for k in self.kinds]

    def resample(self, generators: torch.Generator | Sequence[torch.Generator], scale: float = 1.0) -> None:
        if isinstance(generators, torch.Generator):
            generators = [generators]
        self.set_parameters(
            [{k: v.to(self.device) for k, v in self.draw(g, scale).items()} for g in generators]
        )

    @property
    def device(self) -> torch.device:
        """Where the parameters live (the env's device: the CPU)."""
        first = next(iter(self.parameters_[0].values()), None)
        return torch.device("cpu") if first is None else first.device

    def stream_state(self) -> dict:
        """The per-group noise generator states, current parameters, each kind's per-sub-env state
        and stream (a second env's random state): what a resumed run needs."""
        return {
            "noise": [g.get_state() for g in self.noise_generators],
            "parameters": [dict(p) for p in self.parameters_],
            "states": None if self._states is None else [s.clone() for s in self._states],
            "kinds": [k.stream_state() for k in self.kinds],
        }

    def load_stream_state(self, state: dict) -> None:
        for g, s in zip(self.noise_generators, state["noise"], strict=True):
            g.set_state(s)
        self.set_parameters([dict(p) for p in state["parameters"]])
        states = state.get("states")
        self._states = None if states is None else [s.clone() for s in states]
        for kind, s in zip(self.kinds, state.get("kinds", [{}] * len(self.kinds)), strict=True):
            kind.load_stream_state(s)

    @property
    def n_groups(self) -> int:
        return len(self.parameters_)

    @property
    def n_distractors(self) -> int:
        return sum(k.n for k in self.kinds)

    def _grouped(self, x: Tensor) -> Tensor:
        """``x`` (``[*batch, d]``) as ``[G, M, d]``, one row of ``M`` sub-envs per seed group."""
        n = x.shape[:-1].numel()
        if n % self.n_groups:
            raise ValueError(f"{n} sub-envs cannot be split into {self.n_groups} equal seed groups")
        return x.reshape(self.n_groups, -1, x.shape[-1])

    def observation(self, x_rel: Tensor) -> Tensor:
        """``(x_rel, each kind's inputs)`` in the current states (``hold``: the kinds' centres)."""
        if not self.kinds:
            return x_rel
        values = [
            (kind.center(p).expand_as(kind.observe(p, s)) if self.hold else kind.observe(p, s))
            for kind, p, s in zip(self.kinds, self._stacked, self._states, strict=True)
        ]
        batch = x_rel.shape[:-1]
        return torch.cat([x_rel, *(v.reshape(*batch, -1).to(x_rel.dtype) for v in values)], -1)

    def step_states(self, action: Tensor, x_rel: Tensor) -> None:
        """Each kind's state after a step with ``action`` (``[*batch, |A|]``) that led to the
        task's inputs ``x_rel`` (``[*batch, R]``)."""
        if not self.kinds:
            return
        relevant = self._grouped(x_rel)
        noise = GroupNoise(self.noise_generators, relevant.shape[1])
        action = self._grouped(action).to(torch.float32)
        states = self._states  # updated in place: setting an nn.Module's attribute costs microseconds
        for i, (kind, p) in enumerate(zip(self.kinds, self._stacked, strict=True)):
            states[i] = kind.step(p, states[i], action, relevant, noise)

    def reset_states(self, x_rel: Tensor, mask: Tensor | None = None) -> None:
        """Each kind's state after a reset of the sub-envs ``mask`` (``None``: all) with the
        task's inputs ``x_rel``. On a partial reset TorchRL keeps the previous observation of the
        sub-envs that were not reset (EnvBase.reset merges on ``_reset``); the kinds' states are
        merged the same way."""
        relevant = self._grouped(x_rel)
        active = None if mask is None else mask.reshape(self.n_groups, -1).any(1).tolist()
        noise = GroupNoise(self.noise_generators, relevant.shape[1], active)
        fresh = []
        for kind, p in zip(self.kinds, self._stacked, strict=True):
            kind.prepare_reset(mask)
            fresh.append(kind.reset(p, noise, relevant))
        if mask is None or self._states is None:
            self._states = fresh
        else:
            m = mask.reshape(self.n_groups, -1, 1)
            self._states = [torch.where(m, f, s) for f, s in zip(fresh, self._states, strict=True)]

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.kinds:
            x_rel = next_tensordict.get(self.in_keys[0])
            self.step_states(tensordict.get("action"), x_rel)
            next_tensordict.set(self.out_keys[0], self.observation(x_rel))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if self.kinds:
            x_rel = tensordict_reset.get(self.in_keys[0])
            self.reset_states(x_rel, None if tensordict is None else tensordict.get("_reset", None))
            tensordict_reset.set(self.out_keys[0], self.observation(x_rel))
        return tensordict_reset

    def deviation(self) -> Tensor:
        """``[N, 1]``: the mean over the uncontrollable inputs of their distance from their kind's
        centre, in the current step (what ``reward_coupled`` adds to the reward)."""
        if not self.kinds or self.kinds[-1].group == "controllable":
            raise ValueError("reward coupling needs uncontrollable inputs (n_uncontrollable > 0)")
        kind, p, s = self.kinds[-1], self._stacked[-1], self._states[-1]
        if self.hold:
            return torch.zeros((s.shape[0] * s.shape[1], 1), dtype=s.dtype)
        return (kind.observe(p, s) - kind.center(p)).mean(-1).reshape(-1, 1)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("Distractors needs the action: it runs inside an env's step, not on data.")

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        key = self.in_keys[0]
        spec = observation_spec[key]
        n = spec.shape[-1] + self.n_distractors
        observation_spec[key] = Unbounded(shape=(*spec.shape[:-1], n), dtype=spec.dtype, device=spec.device)
        return observation_spec


def random_orthogonal(dim: int, generator: torch.Generator) -> Tensor:
    """A ``[dim, dim]`` orthogonal matrix, Haar-distributed (QR of a Gaussian, R's signs fixed)."""
    q, r = torch.linalg.qr(torch.randn((dim, dim), generator=generator, dtype=torch.float64))
    return (q * torch.sign(torch.diagonal(r))).float()


class Projection(Transform):
    """``observation <- A_g observation`` for the sub-envs of seed group ``g``."""

    def __init__(self, matrices: Sequence[Tensor], in_key: str = OBSERVATION_KEY) -> None:
        super().__init__(in_keys=[in_key], out_keys=[in_key])
        self.register_buffer("matrices", torch.stack(list(matrices)))  # [G, D, D]
        self.register_buffer("_transposed", self.matrices.transpose(1, 2).contiguous(), persistent=False)

    def _per_group(self, x: Tensor, right: Tensor) -> Tensor:
        """``x @ right[g]`` for the sub-envs of each group ``g``, in ``x``'s shape."""
        return torch.bmm(x.reshape(right.shape[0], -1, x.shape[-1]), right).reshape(x.shape)

    def mix(self, x: Tensor) -> Tensor:
        return self._per_group(x, self._transposed)

    def unmix(self, y: Tensor) -> Tensor:
        """The inverse of :meth:`mix` (``A`` is orthogonal: ``A^-1 = A^T``)."""
        return self._per_group(y, self.matrices)

    def _apply_transform(self, obs: Tensor) -> Tensor:
        return self.mix(obs)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)


class RewardCoupling(Transform):
    """Adds ``coupling * distractors.deviation()`` to ``reward`` at every step."""

    def __init__(self, distractors: Distractors, coupling: float) -> None:
        super().__init__(in_keys=["reward"], out_keys=["reward"])
        self.coupling = float(coupling)
        self.distractors = weakref.ref(distractors)  # not a submodule: the env owns it

    def coupled(self, reward: Tensor) -> Tensor:
        """``reward + coupling * deviation`` (the Gymnasium env calls it on its float32 reward)."""
        term = self.distractors().deviation().view(reward.shape)
        return torch.add(reward, term, alpha=self.coupling)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set("reward", self.coupled(next_tensordict.get("reward")))
        return next_tensordict
