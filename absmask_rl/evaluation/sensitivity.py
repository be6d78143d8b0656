"""How much each input group moves a trained agent's networks, per unit of that group's own
spread: the probe that compares one distractor family with another, and -C with -D.

Swapping a state's distractor inputs for another state's (the older ``sensitivity`` of
:mod:`absmask_rl.report.probe`) moves the action by an amount that depends on how far the family's
values travel between the two states (a clipped random walk far, a narrow Ornstein-Uhlenbeck
process little) as much as on what the policy does with them, so it cannot rank families. Here
each input ``i`` is swapped alone, for the same input of a state of *another* episode of the same
seed, and the change of the output is divided by the change of the input in units of that input's
standard deviation ``sigma_i`` over the probed states (the seed's evaluation states, every
episode; the states the swap draws from, and available for every algorithm, PPO's included):

    s_i = E[|f(x with x_i <- x'_i) - f(x)|] / E[|x'_i - x_i| / sigma_i]

A network linear in its input, ``f = w x_j``, has ``s_j = |w| sigma_j`` and ``s_i = 0`` elsewhere,
whatever the family's scale or how far its values move. A group's sensitivity is the sum of its
inputs' (the output's change when each of the group's inputs moves by one of its own standard
deviations), reported with its ratio to the relevant inputs' sum: 0 when the network ignores the
group, 1 when the group moves it as much as the task's own state. ``f`` is the deterministic
action (its Euclidean change) and each critic's value (``Q(s, pi(s))`` with the action held at the
unswapped state's, for SAC and TD3; ``V(s)`` for PPO), each behind its own mask.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor, nn
from torchrl.envs import ExplorationType, set_exploration_type

from absmask_rl.envs.distractors.transform import input_groups

Network = Callable[[Tensor, Tensor], Tensor]  # (inputs [N, D], actions [N, A]) -> outputs [E, N, C]


class StateSample:
    """Policy inputs seen during an evaluation, every ``stride``-th step, only of episodes that
    have not ended: ``[steps, sub-envs, inputs]`` plus the mask of live entries (an evaluator's
    ``observe``)."""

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


def critic_networks(loss: nn.Module) -> Network | None:
    """Every critic of a TorchRL loss as one call: the Q ensemble of ``SACLoss``/``TD3Loss``
    (``qvalue_network`` with its stacked ``qvalue_network_params``, one output per Q net) or
    ``ClipPPOLoss``'s value network; ``None`` for a loss with neither, or whose critic reads more
    than the observation and the action."""
    if hasattr(loss, "qvalue_network"):
        net, params, key = loss.qvalue_network, loss.qvalue_network_params, "state_action_value"
    elif hasattr(loss, "critic_network"):
        net, params, key = loss.critic_network, loss.critic_network_params, "state_value"
    else:
        return None
    if not set(net.in_keys) <= {"observation", "action"}:
        return None  # it reads what the method computes outside it (DBC's, DeepMDP's encoder latent)

    def call(x: Tensor, action: Tensor) -> Tensor:
        td = TensorDict({"observation": x, "action": action}, batch_size=[])  # no batch dims, as the loss
        with params.to_module(net):
            value = net(td).get(key)
        return value.unsqueeze(0) if value.dim() == 2 else value  # [E, N, 1]

    return call


def _other_episode_donors(live: Tensor, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """For each ``(step, episode)`` of one seed's ``live`` ``[T, E]``, a live state of another of
    its episodes, drawn uniformly: its step and episode, ``[T, E]`` each."""
    steps, episodes = live.shape
    shift = torch.randint(1, episodes, (steps, episodes), generator=generator)
    donor_episode = (torch.arange(episodes) + shift) % episodes
    weights = live.T.float()[donor_episode.flatten()]  # [T * E, T]: that episode's live steps
    donor_step = torch.multinomial(weights, 1, generator=generator).view(steps, episodes)
    return donor_step, donor_episode


@torch.no_grad()
def input_sensitivity(
    networks: dict[str, Network],
    action: Callable[[Tensor], Tensor],
    states: Tensor,
    live: Tensor,
    generators: Sequence[torch.Generator],
) -> list[dict[str, Tensor] | None]:
    """Per seed, ``{network: s [D]}`` (the module docstring's ``s_i``, NaN for an input that does
    not move) for ``states`` ``[T, N, D]`` of ``N = K x episodes`` seed-major sub-envs and their
    ``live`` mask ``[T, N]``, seed ``k``'s donors drawn from ``generators[k]``; ``None`` for
    every seed when there is one episode per seed (no other episode to draw from).
    ``action(x)`` is the deterministic action; ``networks`` map a name to ``(x, action) ->
    [E, N, C]`` outputs (``E`` heads, e.g. twin critics, reported as ``<name>_<e>`` where
    ``E > 1``)."""
    steps, n, dim = states.shape
    n_seeds = len(generators)
    episodes = n // n_seeds
    if episodes < 2:
        return [None] * n_seeds
    live = live.cpu()
    donors = torch.empty_like(states)
    for k in range(n_seeds):
        step, episode = _other_episode_donors(live.view(steps, n_seeds, episodes)[:, k], generators[k])
        columns = k * episodes + episode
        donors[:, k * episodes : (k + 1) * episodes] = states[
            step.to(states.device), columns.to(states.device)
        ]
    x = states.reshape(steps * n, dim)
    w = live.float().reshape(steps * n, 1).to(x.device)
    actions = action(x)
    base = {name: f(x, actions) for name, f in networks.items()}
    change_in = (donors.reshape(steps * n, dim) - x).abs()
    per_seed_in = (change_in * w).view(steps, n_seeds, episodes, dim).sum((0, 2))  # [K, D]
    spread = _spread(states, live, n_seeds)  # [K, D]
    moved_in = per_seed_in / spread
    heads = {name: b.shape[0] for name, b in base.items()}
    out = {name: torch.zeros(heads[name], n_seeds, dim) for name in networks}
    for i in range(dim):
        swapped = x.clone()
        swapped[:, i] = donors.reshape(steps * n, dim)[:, i]
        for name, f in networks.items():
            change = (f(swapped, actions) - base[name]).norm(dim=-1) * w.T  # [E, N']
            out[name][:, :, i] = change.view(-1, steps, n_seeds, episodes).sum((1, 3)).cpu()
    results: list[dict[str, Tensor] | None] = []
    for k in range(n_seeds):
        seed: dict[str, Tensor] = {}
        for name, values in out.items():
            s = values[:, k] / moved_in[k].cpu()  # 0 / 0 (an input that never moves): NaN
            for e in range(heads[name]):
                seed[name if heads[name] == 1 else f"{name}_{e}"] = s[e]
        results.append(seed)
    return results


def _spread(states: Tensor, live: Tensor, n_seeds: int) -> Tensor:
    """Each seed's standard deviation of every input over its live states, ``[K, D]``."""
    steps, n, dim = states.shape
    w = live.float().view(steps, n_seeds, -1, 1).to(states.device)
    x = states.view(steps, n_seeds, -1, dim)
    count = w.sum((0, 2)).clamp_min(1)
    mean = (x * w).sum((0, 2)) / count
    var = (((x - mean[None, :, None]) ** 2) * w).sum((0, 2)) / count
    return var.sqrt()


def group_sensitivity(per_input: Tensor, labels: Sequence[str]) -> dict:
    """A network's ``s`` ``[D]`` by input group: each group's sum over its inputs that move (``None``:
    the group is empty or none of its inputs moves), ``distractor`` over every distractor input, and
    ``ratio``: each group's sum over the relevant inputs' (``None`` where either is missing)."""
    values = per_input.double().tolist()
    sums: dict[str, float | None] = {}
    for group, idx in input_groups(labels).items():
        members = [values[i] for i in idx if values[i] == values[i]]  # NaN: an input that never moved
        sums[group] = sum(members) if members else None
    relevant = sums["relevant"]
    ratio = {
        g: (v / relevant if v is not None and relevant else None) for g, v in sums.items() if g != "relevant"
    }
    return {**sums, "ratio": ratio}


def deterministic_action(
    policy: nn.Module, mix: Callable[[Tensor], Tensor] | None = None
) -> Callable[[Tensor], Tensor]:
    """``x -> policy's deterministic action`` for inputs ``[N, D]`` (``mix``: the projection family's
    mixing, applied first, when the probe swaps the unmixed inputs)."""

    def act(x: Tensor) -> Tensor:
        x = x if mix is None else mix(x)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return policy(TensorDict({"observation": x}, batch_size=x.shape[:1])).get("action")

    return act


def agent_sensitivity(
    policy: nn.Module,
    loss: nn.Module,
    sample: StateSample,
    labels: Sequence[str],
    generators: Sequence[torch.Generator],
    unmix: Callable[[Tensor], Tensor] | None = None,
    mix: Callable[[Tensor], Tensor] | None = None,
) -> list[dict | None]:
    """Per seed, what ``summary.json`` and ``evaluation.json`` record as ``input_sensitivity``: the
    probed ``states``, and for the ``policy`` and each critic its :func:`group_sensitivity` and
    ``per_input`` values by label (``None``: one evaluation episode per seed, nothing to swap
    with). ``labels`` name the inputs the swap acts on (the unmixed ones with ``unmix``/``mix``)."""
    states, live = torch.stack(sample.states), torch.stack(sample.live)
    if unmix is not None:
        states = torch.stack([unmix(s) for s in states])
    act = deterministic_action(policy, mix)
    networks: dict[str, Network] = {"policy": lambda x, a: act(x).unsqueeze(0)}
    critics = critic_networks(loss)
    if critics is not None:
        networks["critic"] = critics if mix is None else (lambda x, a: critics(mix(x), a))
    per_seed = input_sensitivity(networks, act, states, live, generators)
    counts = live.view(live.shape[0], len(generators), -1).sum((0, 2)).tolist()
    return [
        None
        if s is None
        else {
            "states": int(c),
            **{name: group_sensitivity(v, labels) for name, v in s.items()},
            "per_input": {name: dict(zip(labels, _numbers(v), strict=True)) for name, v in s.items()},
        }
        for s, c in zip(per_seed, counts, strict=True)
    ]


def _numbers(values: Tensor) -> list[float | None]:
    """JSON numbers (NaN, an input that never moved, as ``None``)."""
    return [v if v == v else None for v in values.double().tolist()]
