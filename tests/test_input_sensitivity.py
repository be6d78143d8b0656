"""The input-sensitivity probe (:mod:`absmask_rl.evaluation.sensitivity`) on constructed networks,
where the answer is known: a network that reads only the relevant inputs has zero distractor
sensitivity; one that reads a distractor with weight ``w`` has sensitivity ``|w|`` times that
input's spread over the probed states, whatever the family's scale; donors always come from
another episode of the same seed."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.evaluation.sensitivity import (
    StateSample,
    _other_episode_donors,
    group_sensitivity,
    input_sensitivity,
)

LABELS = [f"relevant:x[{i}]" for i in range(3)] + [f"controllable:paper[{i}]" for i in range(2)]
LABELS += [f"uncontrollable:paper[{i}]" for i in range(3)]
SEEDS, EPISODES, STEPS = 2, 4, 30


def states(scale: float, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """``[T, K * E, D]`` states whose distractor inputs have ``scale`` times the spread of the
    relevant ones, and a live mask where some episodes end early."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(STEPS, SEEDS * EPISODES, len(LABELS), generator=g)
    x[..., 3:] = x[..., 3:] * scale + 5.0
    live = torch.ones(STEPS, SEEDS * EPISODES, dtype=torch.bool)
    live[20:, 1] = False
    live[25:, 6] = False
    return x, live


def spread(x: torch.Tensor, live: torch.Tensor, k: int, i: int) -> float:
    values = x[:, k * EPISODES : (k + 1) * EPISODES, i][live[:, k * EPISODES : (k + 1) * EPISODES]]
    return values.double().std(unbiased=False).item()


def linear(weights: torch.Tensor):
    """A network ``f(x) = x @ weights``, as ``(x, action) -> [1, N, 1]``."""
    return lambda x, a: (x @ weights).view(1, -1, 1)


def generators() -> list[torch.Generator]:
    return [torch.Generator().manual_seed(k) for k in range(SEEDS)]


def test_a_network_of_the_relevant_inputs_only_has_no_distractor_sensitivity():
    x, live = states(scale=3.0)
    w = torch.tensor([1.0, -2.0, 0.5, 0, 0, 0, 0, 0])
    per_seed = input_sensitivity({"policy": linear(w)}, lambda v: v[:, :1], x, live, generators())
    for seed in per_seed:
        groups = group_sensitivity(seed["policy"], LABELS)
        assert groups["controllable"] == groups["uncontrollable"] == groups["distractor"] == 0.0
        assert groups["relevant"] > 0 and groups["ratio"]["distractor"] == 0.0


@pytest.mark.parametrize("scale", [0.1, 1.0, 40.0])
def test_a_distractor_read_with_weight_w_has_sensitivity_w_times_its_spread(scale):
    x, live = states(scale)
    w = torch.zeros(len(LABELS))
    w[6], w[0] = -0.7, 2.0  # an uncontrollable input and a relevant one
    per_seed = input_sensitivity({"policy": linear(w)}, lambda v: v[:, :1], x, live, generators())
    for k, seed in enumerate(per_seed):
        s = seed["policy"].double()
        assert s[6].item() == pytest.approx(0.7 * spread(x, live, k, 6), rel=1e-5)
        assert s[0].item() == pytest.approx(2.0 * spread(x, live, k, 0), rel=1e-5)
        assert s[[1, 2, 3, 4, 5, 7]].tolist() == [0.0] * 6
        groups = group_sensitivity(seed["policy"], LABELS)
        assert groups["uncontrollable"] == pytest.approx(0.7 * spread(x, live, k, 6), rel=1e-5)
        assert groups["ratio"]["uncontrollable"] == pytest.approx(
            0.7 * spread(x, live, k, 6) / (2.0 * spread(x, live, k, 0)), rel=1e-5
        )


def test_each_head_of_a_network_is_reported_on_its_own():
    x, live = states(scale=1.0)
    w0, w1 = torch.zeros(len(LABELS)), torch.zeros(len(LABELS))
    w0[3], w1[7] = 1.0, 3.0

    def twin(v, a):
        return torch.stack([v @ w0, v @ w1]).unsqueeze(-1)  # [2, N, 1]: twin critics

    seed = input_sensitivity({"critic": twin}, lambda v: v[:, :1], x, live, generators())[0]
    assert set(seed) == {"critic_0", "critic_1"}
    assert seed["critic_0"][3] > 0 and seed["critic_0"][7] == 0
    assert seed["critic_1"][7] == pytest.approx(3 * spread(x, live, 0, 7), rel=1e-5)


def test_donors_come_from_another_live_episode_of_the_same_seed():
    live = torch.ones(STEPS, EPISODES, dtype=torch.bool)
    live[10:, 2] = False
    step, episode = _other_episode_donors(live, torch.Generator().manual_seed(0))
    own = torch.arange(EPISODES).expand(STEPS, -1)
    assert (episode != own).all()
    assert live[step, episode].all()
    assert set(episode.flatten().tolist()) == set(range(EPISODES))


def test_one_episode_per_seed_has_nothing_to_swap_with():
    x, live = states(scale=1.0)
    one = input_sensitivity(
        {"policy": linear(torch.ones(len(LABELS)))}, lambda v: v[:, :1], x[:, :2], live[:, :2], generators()
    )
    assert one == [None, None]


def test_a_state_sample_keeps_every_strideth_step():
    from tensordict import TensorDict

    sample = StateSample(stride=3)
    for t in range(7):
        sample(
            TensorDict({"observation": torch.full((2, 1), float(t))}, [2]), torch.ones(2, dtype=torch.bool)
        )
    assert [s[0, 0].item() for s in sample.states] == [0.0, 3.0, 6.0]
