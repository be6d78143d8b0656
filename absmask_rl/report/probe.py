"""What a trained policy does with the distractors: its returns under distractor shifts, and its
sensitivity to them.

The paper's claim is that a masked agent abstracts the distractors away; returns and the gates'
AUROC show it indirectly. This measures it on the policy itself. Every condition runs the same
deterministic episodes (the same initial physics states and noise streams) with different
distractor parameters of the run's family (§3.1 for the paper's: controllable ``x = W a + b``,
uncontrollable ``x ~ U(mu - delta, mu + delta)``):

- ``own``: the checkpoint's latest evaluation run again (its own draw); equals that row of
  ``evaluations.csv`` exactly;
- ``train``: the training env's own parameters;
- ``fresh``: new in-distribution draws (as evaluation draws);
- ``shift_x<f>``: draws with every kind's scale options times ``f`` (its ``scaled`` options: the
  paper's ranges of ``W``, ``b``, ``mu`` and ``delta``; a walk's range and step; a noisy TV's or
  marginal's gain; see :mod:`~absmask_rl.envs.distractors.kinds`);
- ``constant``: the ``fresh`` draws with every input held at its kind's centre (the paper's: ``x =
  b``, ``x = mu``; zero-centred kinds: 0).

**Input sensitivity** (``input_sensitivity``, on the ``fresh`` episodes' states): each input
group's effect on the policy and every critic per unit of the group's own spread, with donors from
other episodes (:mod:`absmask_rl.evaluation.sensitivity`): the measure that compares families.

**Swap sensitivity** (``sensitivity``, the older measure, kept as it was; on the states of the
``fresh`` episodes, every ``stride``-th step of each episode before it ends): the mean distance
between the action for a state and for the same state with only its distractor inputs taken from
another state of the same seed's evaluation (any episode), divided by the same quantity for the
task inputs. 0: the policy ignores the distractors; 1: they move it as much as the task's own
state does. The absolute distance (``distractor``) is reported beside it.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from absmask_rl.envs.distractors.kinds import Parameters
from absmask_rl.envs.distractors.transform import is_distractor
from absmask_rl.envs.env import distractor_transform, env_state, load_env_state, projection_transform
from absmask_rl.evaluation.sensitivity import StateSample, agent_sensitivity, deterministic_action
from absmask_rl.report.saved_runs import LoadedAgent


def _donors(states: Tensor, live: Tensor, n_seeds: int, generator: torch.Generator) -> Tensor:
    """For every entry of ``states`` ``[T, N, D]``, another live state of the same seed, drawn
    uniformly from all of that seed's evaluation episodes (not only its own: a policy that barely
    moves has same-episode states too alike to swap)."""
    steps, n, dim = states.shape
    per_seed = n // n_seeds
    pools = states.view(steps, n_seeds, per_seed, dim).transpose(0, 1).reshape(n_seeds, steps * per_seed, dim)
    weights = live.view(steps, n_seeds, per_seed).transpose(0, 1).reshape(n_seeds, -1).float().cpu()
    weights[weights.sum(1) == 0] = 1.0  # a seed with no live state: any (its entries weigh 0 anyway)
    index = torch.multinomial(weights, steps * per_seed, replacement=True, generator=generator)
    donors = torch.gather(pools, 1, index.to(states.device).unsqueeze(-1).expand(-1, -1, dim))
    return donors.view(n_seeds, steps, per_seed, dim).transpose(0, 1).reshape(steps, n, dim)


@torch.no_grad()
def sensitivity(
    loaded: LoadedAgent, sample: StateSample, generator: torch.Generator
) -> dict[str, list[float]]:
    """Per seed: ``distractor`` and ``task`` mean action distances and their ratio ``relative``.
    With ``projection`` the swap happens in the unmixed inputs (the policy sees them mixed again)."""
    states = torch.stack(sample.states)  # [T, N, D]
    live = torch.stack(sample.live)  # [T, N]
    steps, n, _ = states.shape
    k = len(loaded.seeds)
    projection = projection_transform(loaded.eval_env)
    labels = loaded.eval_env.source_labels
    if projection is not None:
        states = torch.stack([projection.unmix(s) for s in states])
    distractor = torch.tensor([is_distractor(label) for label in labels], device=states.device)
    donor = _donors(states, live, k, generator)
    swap_d = torch.where(distractor, donor, states)
    swap_t = torch.where(distractor, states, donor)

    act = deterministic_action(loaded.policy, None if projection is None else projection.mix)

    weights = live.float().cpu().view(steps, k, -1)
    dist_d, dist_t = torch.zeros(steps, n), torch.zeros(steps, n)
    for t in range(steps):
        a = act(states[t])
        dist_d[t] = (a - act(swap_d[t])).norm(dim=-1).cpu()
        dist_t[t] = (a - act(swap_t[t])).norm(dim=-1).cpu()
    per_seed = {
        name: ((dist.view(steps, k, -1) * weights).sum((0, 2)) / weights.sum((0, 2)).clamp_min(1)).tolist()
        for name, dist in (("distractor", dist_d), ("task", dist_t))
    }
    pairs = zip(per_seed["distractor"], per_seed["task"], strict=True)
    per_seed["relative"] = [d / t if t > 0 else float("nan") for d, t in pairs]
    return per_seed


def run_probe(
    loaded: LoadedAgent, factors: Sequence[float], generator: torch.Generator, stride: int = 10
) -> tuple[dict[str, Tensor], dict[str, list[float]], list[dict | None]]:
    """``({condition: [K, episodes] returns}, swap sensitivity, input sensitivity per seed)``; see
    the module docstring. The ``own`` condition is present when :attr:`LoadedAgent.own_protocol`
    holds. Seed ``k``'s input-sensitivity donors come from a generator of its own, seeded by
    ``generator``'s first draw and the seed's ``probe`` stream."""
    evaluator, env = loaded.evaluator, loaded.eval_env
    transform = distractor_transform(env)

    def draw(scale: float) -> list[Parameters]:
        return [transform.draw(generator, scale) for _ in loaded.seeds]

    train = [dict(s["distractors"]["train"]) for s in loaded.job.seed_states]
    fresh = draw(1.0)  # drawn before the shifted ones
    shifted = {f"shift_x{f:g}": draw(f) for f in factors}
    conditions: dict[str, list[Parameters]] = {"train": train, "fresh": fresh, **shifted, "constant": fresh}

    returns: dict[str, Tensor] = {}
    if loaded.own_protocol:
        own_start = loaded.job.job_state["evaluator"]["start_state"]
        returns["own"] = evaluator(loaded.policy, start_state=own_start)
    evaluator.resample_distractors = False
    start = env_state(env)  # every condition starts from the same physics and noise states
    sample = StateSample(stride)
    for name, params in conditions.items():
        load_env_state(env, start)
        transform.set_parameters([{k: v.to(transform.device) for k, v in p.items()} for p in params])
        transform.hold = name == "constant"
        returns[name] = evaluator(loaded.policy, observe=sample if name == "fresh" else None)
    transform.hold = False
    base = int(torch.randint(2**62, (1,), generator=generator))
    generators = [torch.Generator().manual_seed(base ^ s.probe) for s in loaded.seeds]
    projection = projection_transform(env)
    per_input = agent_sensitivity(
        loaded.policy,
        loaded.loss,
        sample,
        env.source_labels,
        generators,
        *(() if projection is None else (projection.unmix, projection.mix)),
    )
    return returns, sensitivity(loaded, sample, generator), per_input
