"""Task-irrelevant distractors appended to the observation (§5.1, Eq. 3-4).

The networks see one flat vector ``s = (x_rel, x_con, x_unc)``:

- controllable ``x_con = W a_t + b`` after a step with action ``a_t`` (no memory, no noise), and
  ``x_con ~ U(b - 1, b + 1)`` at reset;
- uncontrollable ``x_unc ~ U(mu - delta, mu + delta)``, fresh at every step and reset.

``W, b, mu`` are drawn once per experiment from a generator seeded by the experiment seed (not the
global RNG and not ``env.set_seed``, which never reaches a transform). The default ranges are those
of the paper's released code: ``W ~ U(0, 1/|A|)``, ``b ~ U(1, 2)``, ``mu ~ U(1, 2)``, ``delta = 1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

OBSERVATION_KEY = "observation"
GROUPS = ("relevant", "controllable", "uncontrollable")


@dataclass(frozen=True)
class DistractorRanges:
    """Uniform ranges the per-experiment parameters are drawn from; ``weight_high=None`` = 1/|A|."""

    weight_low: float = 0.0
    weight_high: float | None = None
    bias_low: float = 1.0
    bias_high: float = 2.0
    mean_low: float = 1.0
    mean_high: float = 2.0
    delta: float = 1.0


@dataclass(frozen=True)
class DistractorParameters:
    """``W`` (n_con x |A|), ``b`` (n_con), ``mu`` (n_unc) and ``delta`` (n_unc) of one experiment."""

    weight: Tensor
    bias: Tensor
    mean: Tensor
    delta: Tensor

    @property
    def n_controllable(self) -> int:
        return self.bias.numel()

    @property
    def n_uncontrollable(self) -> int:
        return self.mean.numel()

    def to(self, device: torch.device | str) -> DistractorParameters:
        return DistractorParameters(*(t.to(device) for t in (self.weight, self.bias, self.mean, self.delta)))


def sample_distractor_parameters(
    n_controllable: int,
    n_uncontrollable: int,
    action_dim: int,
    generator: torch.Generator,
    ranges: DistractorRanges = DistractorRanges(),
) -> DistractorParameters:
    """Draw ``W, b, mu`` once for an experiment (the released code's ranges by default)."""
    if n_controllable < 0 or n_uncontrollable < 0:
        raise ValueError(
            f"distractor counts must be >= 0, got n_controllable={n_controllable}, "
            f"n_uncontrollable={n_uncontrollable}"
        )
    weight_high = 1.0 / action_dim if ranges.weight_high is None else ranges.weight_high

    def uniform(shape: tuple[int, ...], low: float, high: float) -> Tensor:
        return torch.rand(shape, generator=generator) * (high - low) + low

    return DistractorParameters(
        weight=uniform((n_controllable, action_dim), ranges.weight_low, weight_high),
        bias=uniform((n_controllable,), ranges.bias_low, ranges.bias_high),
        mean=uniform((n_uncontrollable,), ranges.mean_low, ranges.mean_high),
        delta=torch.full((n_uncontrollable,), float(ranges.delta)),
    )


def relevant_labels(observation_spec: Composite, keys: Sequence[str], batch_ndim: int = 0) -> list[str]:
    """``relevant:<key>[i]`` for every entry of DMC's observation dict, in concatenation order."""
    labels = []
    for key in keys:
        size = max(1, observation_spec[key].shape[batch_ndim:].numel())
        labels += [f"relevant:{key}[{i}]" for i in range(size)]
    return labels


def input_labels(relevant: Sequence[str], n_controllable: int, n_uncontrollable: int) -> list[str]:
    """Labels of every input dimension the networks see, in order."""
    return (
        list(relevant)
        + [f"controllable[{i}]" for i in range(n_controllable)]
        + [f"uncontrollable[{i}]" for i in range(n_uncontrollable)]
    )


def label_group(label: str) -> str:
    """``relevant``, ``controllable`` or ``uncontrollable``."""
    return label.split(":", 1)[0].split("[", 1)[0]


class Distractors(Transform):
    """Append controllable and uncontrollable distractors to ``observation``.

    The env's sub-envs form ``G`` equal groups, seed-major, one per seed of a seed batch: group
    ``g`` has its own parameters ``parameters[g]`` and draws its noise from its own generator
    ``noise_generators[g]``, so a seed's distractors are those it would have alone. Sub-envs of
    a group (the episodes of one seed's evaluation) share the group's parameters. On a partial
    reset only the reset sub-envs get new values. ``resample(generators)`` draws a new set per
    group (the evaluation env re-draws at every evaluation, as the released code does).
    A single parameter set and generator is the one-group case.
    """

    def __init__(
        self,
        parameters: DistractorParameters | Sequence[DistractorParameters],
        noise_generators: torch.Generator | Sequence[torch.Generator],
        ranges: DistractorRanges = DistractorRanges(),
        in_key: str = OBSERVATION_KEY,
    ) -> None:
        super().__init__(in_keys=[in_key], out_keys=[in_key])
        self.ranges = ranges
        if isinstance(noise_generators, torch.Generator):
            noise_generators = [noise_generators]
        self.noise_generators = list(noise_generators)
        self.set_parameters(parameters)

    def set_parameters(self, parameters: DistractorParameters | Sequence[DistractorParameters]) -> None:
        if isinstance(parameters, DistractorParameters):
            parameters = [parameters]
        if len(parameters) != len(self.noise_generators):
            raise ValueError(
                f"one noise generator per parameter set: {len(parameters)} sets, "
                f"{len(self.noise_generators)} generators"
            )
        self.parameters_ = list(parameters)
        # W a + b as one baddbmm over the groups, W transposed once here, not at every step.
        self._weight_t = torch.stack([p.weight.t() for p in parameters])  # [G, |A|, n_con]
        self._bias = torch.stack([p.bias for p in parameters]).unsqueeze(1)  # [G, 1, n_con]
        self._unc_low = torch.stack([p.mean - p.delta for p in parameters]).unsqueeze(1)
        self._unc_width = torch.stack([2 * p.delta for p in parameters]).unsqueeze(1)

    def resample(self, generators: torch.Generator | Sequence[torch.Generator]) -> None:
        if isinstance(generators, torch.Generator):
            generators = [generators]
        p = self.parameters_[0]
        device = p.bias.device
        self.set_parameters(
            [
                sample_distractor_parameters(
                    p.n_controllable, p.n_uncontrollable, p.weight.shape[-1], g, self.ranges
                ).to(device)
                for g in generators
            ]
        )

    def stream_state(self) -> dict:
        """The per-group noise generator states and current parameters (what a resumed run needs)."""
        return {
            "noise": [g.get_state() for g in self.noise_generators],
            "parameters": [
                {"weight": p.weight, "bias": p.bias, "mean": p.mean, "delta": p.delta}
                for p in self.parameters_
            ],
        }

    def load_stream_state(self, state: dict) -> None:
        for g, s in zip(self.noise_generators, state["noise"], strict=True):
            g.set_state(s)
        self.set_parameters([DistractorParameters(**p) for p in state["parameters"]])

    @property
    def n_groups(self) -> int:
        return len(self.parameters_)

    @property
    def n_distractors(self) -> int:
        return self.parameters_[0].n_controllable + self.parameters_[0].n_uncontrollable

    def _per_group(self, batch: torch.Size) -> int:
        n = batch.numel()
        if n % self.n_groups:
            raise ValueError(f"{n} sub-envs cannot be split into {self.n_groups} equal seed groups")
        return n // self.n_groups

    def _uniform(self, batch: torch.Size, n: int, device: torch.device) -> Tensor:
        """``U(0, 1)`` of shape ``[G, M, n]``, each group's from its own generator."""
        m = self._per_group(batch)
        return torch.stack([torch.rand((m, n), generator=g, device=device) for g in self.noise_generators])

    def _uncontrollable(self, batch: torch.Size) -> Tensor:
        u = self._uniform(batch, self._unc_low.shape[-1], self._unc_low.device)
        return torch.addcmul(self._unc_low, u, self._unc_width).reshape(*batch, -1)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").to(self._weight_t.dtype)
        x_rel = next_tensordict.get(self.in_keys[0])
        batch = x_rel.shape[:-1]
        grouped = action.reshape(self.n_groups, -1, action.shape[-1])
        x_con = torch.baddbmm(self._bias, grouped, self._weight_t).reshape(*batch, -1).to(x_rel.dtype)
        x = torch.cat([x_rel, x_con, self._uncontrollable(batch).to(x_rel.dtype)], -1)
        next_tensordict.set(self.out_keys[0], x)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # Fresh values for every sub-env: on a partial reset TorchRL keeps the previous observation
        # of the sub-envs that were not reset (EnvBase.reset merges on ``_reset``).
        x_rel = tensordict_reset.get(self.in_keys[0])
        batch = x_rel.shape[:-1]
        u = self._uniform(batch, self._bias.shape[-1], self._bias.device)
        x_con = (self._bias - 1 + 2 * u).reshape(*batch, -1).to(x_rel.dtype)
        x = torch.cat([x_rel, x_con, self._uncontrollable(batch).to(x_rel.dtype)], -1)
        tensordict_reset.set(self.out_keys[0], x)
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("Distractors needs the action: it runs inside an env's step, not on data.")

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        key = self.in_keys[0]
        spec = observation_spec[key]
        n = spec.shape[-1] + self.n_distractors
        observation_spec[key] = Unbounded(shape=(*spec.shape[:-1], n), dtype=spec.dtype, device=spec.device)
        return observation_spec
