"""The distractor Transform on real DMC physics (§5.1, Eq. 3-4)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs, step_mdp

from absmask_rl.envs.distractors import sample_distractor_parameters
from absmask_rl.envs.dmc import TaskSpec, distractor_transform, make_base_env, make_env
from absmask_rl.seeding import derive_seeds

REACHER = TaskSpec("reacher", "hard")
N_CON, N_UNC = 4, 3


def build(seed: int = 0, num_envs: int = 1, n_con: int = N_CON, n_unc: int = N_UNC, stream: str = "train"):
    seeds = derive_seeds(seed)
    return make_env(
        REACHER,
        n_con,
        n_unc,
        getattr(seeds, f"{stream}_env"),
        seeds.generator(f"{stream}_distractors"),
        seeds.generator(f"{stream}_noise"),
        num_envs=num_envs,
    )


def blocks(obs: torch.Tensor, n_rel: int = 6):
    return obs[..., :n_rel], obs[..., n_rel : n_rel + N_CON], obs[..., n_rel + N_CON :]


@pytest.mark.parametrize("num_envs", [1, 3])
def test_controllable_is_affine_in_the_applied_action(num_envs):
    env = build(num_envs=num_envs)
    p = distractor_transform(env).parameters_
    rollout = env.rollout(20)
    _, x_con, _ = blocks(rollout["next", "observation"])
    expected = rollout["action"] @ p.weight.T + p.bias
    torch.testing.assert_close(x_con, expected)


def test_controllable_follows_action_after_partial_reset():
    env = build(num_envs=3)
    p = distractor_transform(env).parameters_
    td = step_mdp(env.rand_step(env.reset()))
    before = td["observation"].clone()
    td["_reset"] = torch.tensor([[True], [False], [False]])
    td = env.reset(td)
    torch.testing.assert_close(td["observation"][1:], before[1:])  # untouched sub-envs keep theirs
    _, x_con_reset, _ = blocks(td["observation"][0])
    assert ((x_con_reset >= p.bias - 1) & (x_con_reset <= p.bias + 1)).all()
    td = env.rand_step(td)
    _, x_con, _ = blocks(td["next", "observation"])
    torch.testing.assert_close(x_con, td["action"] @ p.weight.T + p.bias)


def test_reset_draws_controllable_around_bias():
    env = build()
    p = distractor_transform(env).parameters_
    draws = torch.stack([blocks(env.reset()["observation"])[1] for _ in range(30)])
    assert ((draws >= p.bias - 1) & (draws <= p.bias + 1)).all()
    assert draws.std(0).min() > 0.1  # random, not the constant b


def test_uncontrollable_in_range_and_fresh_every_step():
    env = build()
    p = distractor_transform(env).parameters_
    x_unc = blocks(env.rollout(50)["next", "observation"])[2]
    assert ((x_unc >= p.mean - p.delta) & (x_unc <= p.mean + p.delta)).all()
    assert (x_unc[1:] != x_unc[:-1]).all()
    # Spread over the whole interval, not a point mass near mu.
    assert (x_unc.max(0).values - x_unc.min(0).values).min() > 1.0


def test_parameters_fixed_across_steps_and_episodes():
    env = build()
    t = distractor_transform(env)
    weight, bias, mean = t.parameters_.weight.clone(), t.parameters_.bias.clone(), t.parameters_.mean.clone()
    for _ in range(3):
        rollout = env.rollout(10)
        _, x_con, _ = blocks(rollout["next", "observation"])
        torch.testing.assert_close(x_con, rollout["action"] @ weight.T + bias)
    torch.testing.assert_close(t.parameters_.mean, mean)


def test_parameters_equal_for_equal_seeds_and_differ_otherwise():
    a = distractor_transform(build(seed=1)).parameters_
    b = distractor_transform(build(seed=1)).parameters_
    c = distractor_transform(build(seed=2)).parameters_
    e = distractor_transform(build(seed=1, stream="eval")).parameters_
    torch.testing.assert_close(a.weight, b.weight)
    torch.testing.assert_close(a.mean, b.mean)
    for other in (c, e):
        assert not torch.allclose(a.weight, other.weight)
        assert not torch.allclose(a.bias, other.bias)
        assert not torch.allclose(a.mean, other.mean)


def test_resample_draws_new_parameters_from_its_generator():
    env = build(stream="eval")
    t = distractor_transform(env)
    before = t.parameters_.bias.clone()
    t.resample(torch.Generator().manual_seed(123))
    assert not torch.allclose(before, t.parameters_.bias)
    p = t.parameters_
    rollout = env.rollout(5)
    torch.testing.assert_close(
        blocks(rollout["next", "observation"])[1], rollout["action"] @ p.weight.T + p.bias
    )


def test_default_ranges_are_the_released_codes():
    p = sample_distractor_parameters(200, 200, 4, torch.Generator().manual_seed(0))
    assert p.weight.shape == (200, 4)
    assert p.weight.min() >= 0 and p.weight.max() <= 1 / 4 and p.weight.max() > 0.2
    assert p.bias.min() >= 1 and p.bias.max() <= 2
    assert p.mean.min() >= 1 and p.mean.max() <= 2
    assert (p.delta == 1).all()


def test_no_distractors_gives_the_bare_observation():
    env = build(n_con=0, n_unc=0)
    base = make_base_env(REACHER, derive_seeds(0).train_env)
    obs, ref = env.reset()["observation"], base.reset()
    expected = torch.cat([ref[k].float().reshape(-1) for k in base.observation_spec.keys()])
    torch.testing.assert_close(obs, expected)
    assert env.input_labels == [
        f"relevant:{k}[{i}]" for k in ("position", "to_target", "velocity") for i in range(2)
    ]


def test_labels_name_every_dimension_in_order():
    env = build()
    labels = env.input_labels
    assert len(labels) == env.observation_spec["observation"].shape[-1] == 6 + N_CON + N_UNC
    assert labels[0] == "relevant:position[0]"
    assert labels[6:8] == ["controllable[0]", "controllable[1]"]
    assert labels[-1] == f"uncontrollable[{N_UNC - 1}]"


def test_velocity_scaling_divides_only_velocity_keys():
    seeds = derive_seeds(0)
    task = TaskSpec("cheetah", "run", velocity_scale=20)
    args = (0, 0, seeds.train_env)
    scaled = make_env(task, *args, seeds.generator("train_distractors"), seeds.generator("train_noise"))
    plain = make_env(
        TaskSpec("cheetah", "run"),
        *args,
        seeds.generator("train_distractors"),
        seeds.generator("train_noise"),
    )
    a, b = scaled.reset()["observation"], plain.reset()["observation"]
    torch.testing.assert_close(a[:8], b[:8])  # position
    torch.testing.assert_close(a[8:], b[8:] / 20)  # velocity


@pytest.mark.parametrize("num_envs", [1, 2])
def test_check_env_specs(num_envs):
    check_env_specs(build(num_envs=num_envs))
