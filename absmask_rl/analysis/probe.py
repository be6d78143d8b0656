"""What a trained policy does with the distractors: its returns under distractor shifts, and its
sensitivity to them.

The paper's claim is that a masked agent abstracts the distractors away; returns and the gates'
AUROC show it indirectly. This measures it on the policy itself. Every condition runs the same
deterministic episodes (the same initial physics states and noise streams) with different
distractor parameters (§3.1: controllable ``x = W a + b``, uncontrollable ``x ~ U(mu - delta, mu +
delta)``):

- ``own``: the checkpoint's latest evaluation run again (its own draw); equals that row of
  ``evaluations.csv`` exactly;
- ``train``: the training env's own parameters;
- ``fresh``: new in-distribution draws (as evaluation draws);
- ``shift_x<f>``: draws from the ranges of ``W``, ``b``, ``mu`` and ``delta`` scaled by ``f``;
- ``constant``: the distractors held at their mean (``W = 0``, ``delta = 0``: ``x = b``, ``x = mu``).

**Sensitivity** (on the states of the ``fresh`` episodes, every ``stride``-th step of each episode
before it ends): the mean distance between the action for a state and for the same state with only
its distractor inputs taken from another state of the same episode, divided by the same quantity
for the task inputs. 0: the policy ignores the distractors; 1: they move it as much as the task's
own state does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.envs import ExplorationType, set_exploration_type

from absmask_rl.analysis.saved_runs import LoadedAgent
from absmask_rl.envs.distractors import DistractorParameters, DistractorRanges, sample_distractor_parameters
from absmask_rl.envs.dmc import distractor_transform
from absmask_rl.envs.snapshot import env_state, load_env_state


def scaled_ranges(ranges: DistractorRanges, factor: float, action_dim: int) -> DistractorRanges:
    """Every range's bounds (and ``delta``) times ``factor``."""
    weight_high = 1.0 / action_dim if ranges.weight_high is None else ranges.weight_high
    return DistractorRanges(
        weight_low=ranges.weight_low * factor,
        weight_high=weight_high * factor,
        bias_low=ranges.bias_low * factor,
        bias_high=ranges.bias_high * factor,
        mean_low=ranges.mean_low * factor,
        mean_high=ranges.mean_high * factor,
        delta=ranges.delta * factor,
    )


def _held_at_mean(p: DistractorParameters) -> DistractorParameters:
    return replace(p, weight=torch.zeros_like(p.weight), delta=torch.zeros_like(p.delta))


class StateSample:
    """Policy inputs seen during an evaluation, every ``stride``-th step, only of episodes that
    have not ended: ``[steps, sub-envs, inputs]`` plus the mask of live entries."""

    def __init__(self, stride: int) -> None:
        self.stride = stride
        self.step = 0
        self.states: list[Tensor] = []
        self.live: list[Tensor] = []

    def __call__(self, obs: TensorDictBase, live: Tensor) -> None:
        if self.step % self.stride == 0:
            self.states.append(obs.get("observation").detach().clone())
            self.live.append(live.clone())
        self.step += 1


@torch.no_grad()
def _actions(policy, observation: Tensor) -> Tensor:
    td = TensorDict({"observation": observation}, batch_size=observation.shape[:1])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return policy(td).get("action")


@torch.no_grad()
def sensitivity(
    loaded: LoadedAgent, sample: StateSample, generator: torch.Generator
) -> dict[str, list[float]]:
    """Per seed: ``distractor`` and ``task`` mean action distances and their ratio ``relative``."""
    states = torch.stack(sample.states)  # [T, N, D]
    live = torch.stack(sample.live)  # [T, N]
    steps, n, _ = states.shape
    is_distractor = [not label.startswith("relevant") for label in loaded.labels]
    distractor = torch.tensor(is_distractor, device=states.device)
    perm = torch.randperm(steps, generator=generator)  # another state of the same sub-env's episode
    donor = states[perm]
    swap_d = torch.where(distractor, donor, states)
    swap_t = torch.where(distractor, states, donor)
    both_live = (live & live[perm]).cpu()
    dist_d, dist_t = torch.zeros(steps, n), torch.zeros(steps, n)
    for t in range(steps):
        a = _actions(loaded.policy, states[t])
        dist_d[t] = (a - _actions(loaded.policy, swap_d[t])).norm(dim=-1).cpu()
        dist_t[t] = (a - _actions(loaded.policy, swap_t[t])).norm(dim=-1).cpu()
    k = len(loaded.seeds)
    per_seed = {"distractor": [], "task": [], "relative": []}
    weights = both_live.float().view(steps, k, -1)
    for name, dist in (("distractor", dist_d), ("task", dist_t)):
        d = dist.view(steps, k, -1)
        per_seed[name] = ((d * weights).sum((0, 2)) / weights.sum((0, 2)).clamp_min(1)).tolist()
    pairs = zip(per_seed["distractor"], per_seed["task"], strict=True)
    per_seed["relative"] = [d / t if t > 0 else float("nan") for d, t in pairs]
    return per_seed


def run_probe(
    loaded: LoadedAgent, factors: Sequence[float], generator: torch.Generator, stride: int = 10
) -> tuple[dict[str, Tensor], dict[str, list[float]]]:
    """``({condition: [K, episodes] returns}, sensitivity)``; see the module docstring. The
    ``own`` condition is present when :attr:`LoadedAgent.own_protocol` holds."""
    evaluator, env = loaded.evaluator, loaded.eval_env
    transform = distractor_transform(env)
    d = loaded.cfg.distractors
    ranges = DistractorRanges(
        d.weight_low, d.weight_high, d.bias_low, d.bias_high, d.mean_low, d.mean_high, d.delta
    )
    template = transform.parameters_[0]
    action_dim = template.weight.shape[-1]

    def draw(r: DistractorRanges) -> list[DistractorParameters]:
        counts = (template.n_controllable, template.n_uncontrollable, action_dim)
        return [sample_distractor_parameters(*counts, generator, r) for _ in loaded.seeds]

    train = [DistractorParameters(**s["distractors"]["train"]) for s in loaded.job.seed_states]
    fresh = draw(ranges)
    conditions: dict[str, list[DistractorParameters]] = {"train": train, "fresh": fresh}
    for f in factors:
        conditions[f"shift_x{f:g}"] = draw(scaled_ranges(ranges, f, action_dim))
    conditions["constant"] = [_held_at_mean(p) for p in fresh]

    returns: dict[str, Tensor] = {}
    if loaded.own_protocol:
        own_start = loaded.job.job_state["evaluator"]["start_state"]
        returns["own"] = evaluator(loaded.policy, start_state=own_start)
    evaluator.resample_distractors = False
    start = env_state(env)  # every condition starts from the same physics and noise states
    sample = StateSample(stride)
    for name, params in conditions.items():
        load_env_state(env, start)
        transform.set_parameters([p.to(template.bias.device) for p in params])
        returns[name] = evaluator(loaded.policy, observe=sample if name == "fresh" else None)
    return returns, sensitivity(loaded, sample, generator)
