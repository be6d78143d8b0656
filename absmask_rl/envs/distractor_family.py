"""A distractor family: which kind fills each block, its options, and the two transforms that
change the whole observation or the reward (``conf/distractors/<family>.yaml``).

``limit`` names the families where an input mask should not suffice or "relevant" is not well
defined; the run's ``summary.json`` and the README label them so.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from absmask_rl.envs.kind_specs import kind_spec

if TYPE_CHECKING:
    from absmask_rl.envs.distractor_kinds import Kind

PAPER_OPTIONS = {
    "weight_low": 0.0,
    "weight_high": None,
    "bias_low": 1.0,
    "bias_high": 2.0,
    "mean_low": 1.0,
    "mean_high": 2.0,
    "delta": 1.0,
}

# The keys that say what a family is, with the paper's values: what a key absent from a run saved
# before the families existed means.
STRUCTURE = {
    "family": "paper",
    "controllable": "linear",
    "uncontrollable": "uniform",
    "projection": False,
    "reward_coupling": 0.0,
}

LIMITS = {
    "projection": "negative control: the inputs are a random mixing of task state and distractors; "
    "no per-input mask can separate them",
    "state_correlated": "limit: the distractors are noisy functions of the task state (redundant, "
    "not needed), so 'irrelevant' is not well defined",
    "reward_coupled": "limit: the uncontrollable distractors add to the reward (relevant for value "
    "prediction, irrelevant for control)",
}


def structure_of(d: Mapping[str, object]) -> dict[str, object]:
    """The :data:`STRUCTURE` keys of a ``distractors`` config, the paper's where absent."""
    return {k: d.get(k, v) for k, v in STRUCTURE.items()}


def limit_of(uncontrollable: str, projection: bool, reward_coupling: float) -> str | None:
    """The :data:`LIMITS` entry of a family with these structure keys (``None``: not a limit)."""
    if projection:
        return LIMITS["projection"]
    if uncontrollable == "state_correlated":
        return LIMITS["state_correlated"]
    if reward_coupling != 0:
        return LIMITS["reward_coupled"]
    return None


@dataclass(frozen=True)
class DistractorFamily:
    """``controllable`` / ``uncontrollable``: the kinds of the two blocks (see
    :mod:`~absmask_rl.envs.distractor_kinds`); ``options``: every ``distractors.*`` key the kinds
    read; ``projection``: mix all inputs (:mod:`~absmask_rl.envs.projection`);
    ``reward_coupling``: ``c`` of :mod:`~absmask_rl.envs.reward_coupling` (0: off)."""

    name: str = "paper"
    controllable: str = "linear"
    uncontrollable: str = "uniform"
    options: Mapping[str, object] = field(default_factory=lambda: dict(PAPER_OPTIONS))
    projection: bool = False
    reward_coupling: float = 0.0

    def __post_init__(self) -> None:
        for block, name in (("controllable", self.controllable), ("uncontrollable", self.uncontrollable)):
            kind = kind_spec(block, name)  # its declaration: no torch yet
            missing = [k for k in kind.options if k not in self.options]
            if missing:
                raise ValueError(
                    f"distractors.{block}={name!r} needs "
                    + ", ".join(f"distractors.{k}" for k in missing)
                    + " (set with +distractors.<key>=<value>, or start from a preset that has it)"
                )
            for key in kind.options:  # types first: the rules that compare values come after
                value = self.options[key]
                if key in kind.text_options or value is None and key in kind.optional_options:
                    continue
                if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                    rule = "a finite number" + (" or null" if key in kind.optional_options else "")
                    raise ValueError(f"distractors.{key}={value!r} is invalid: must be {rule}")

    def kinds(
        self, n_controllable: int, n_uncontrollable: int, action_dim: int, relevant_dim: int
    ) -> list[Kind]:
        return [
            kind_spec("controllable", self.controllable).load()(
                n_controllable, self.options, action_dim, relevant_dim
            ),
            kind_spec("uncontrollable", self.uncontrollable).load()(
                n_uncontrollable, self.options, action_dim, relevant_dim
            ),
        ]

    @property
    def limit(self) -> str | None:
        """Why this family is a limit case (``None``: a mask should be able to solve it)."""
        return limit_of(self.uncontrollable, self.projection, self.reward_coupling)

    @classmethod
    def from_config(cls, d: Mapping[str, object]) -> DistractorFamily:
        """From the ``distractors`` config group (keys absent in a run saved before the families
        existed take the paper's values)."""
        reserved = {*STRUCTURE, "n_controllable", "n_uncontrollable"}
        st = structure_of(d)
        return cls(
            name=str(st["family"]),
            controllable=str(st["controllable"]),
            uncontrollable=str(st["uncontrollable"]),
            options={k: v for k, v in d.items() if k not in reserved},
            projection=bool(st["projection"]),
            reward_coupling=float(st["reward_coupling"]),
        )


PAPER = DistractorFamily()
