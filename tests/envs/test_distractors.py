"""The distractor Transform on real DMC physics (§5.1, Eq. 3-4), alone and in a seed batch."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import DMControlEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from absmask_rl.envs.distractors.family import DistractorFamily
from absmask_rl.envs.distractors.transform import draw_parameters
from absmask_rl.envs.env import distractor_transform, make_env
from absmask_rl.envs.tasks import TaskSpec
from absmask_rl.run.seeding import derive_seeds

REACHER = TaskSpec("reacher", "hard")
N_CON, N_UNC = 4, 3


def build(
    seed: int | list[int] = 0,
    num_envs: int = 1,
    n_con: int = N_CON,
    n_unc: int = N_UNC,
    stream: str = "train",
):
    """The env of the seeds ``seed`` (one seed or a batch), ``num_envs`` sub-envs per seed."""
    seeds = [derive_seeds(s) for s in ([seed] if isinstance(seed, int) else seed)]
    return make_env(
        REACHER,
        n_con,
        n_unc,
        [getattr(s, f"{stream}_env") for s in seeds],
        [s.generator(f"{stream}_distractors") for s in seeds],
        [s.generator(f"{stream}_noise") for s in seeds],
        envs_per_seed=num_envs,
    )


def parameters(env, group: int = 0):
    return distractor_transform(env).parameters_[group]


def blocks(obs: torch.Tensor, n_rel: int = 6):
    return obs[..., :n_rel], obs[..., n_rel : n_rel + N_CON], obs[..., n_rel + N_CON :]


@pytest.mark.parametrize("num_envs", [1, 3])
def test_controllable_is_affine_in_the_applied_action(num_envs):
    env = build(num_envs=num_envs)
    p = parameters(env)
    rollout = env.rollout(20)
    _, x_con, _ = blocks(rollout["next", "observation"])
    expected = rollout["action"] @ p["weight"].T + p["bias"]
    torch.testing.assert_close(x_con, expected)


def test_controllable_follows_action_after_partial_reset():
    env = build(num_envs=3)
    p = parameters(env)
    td = step_mdp(env.rand_step(env.reset()))
    before = td["observation"].clone()
    td["_reset"] = torch.tensor([[True], [False], [False]])
    td = env.reset(td)
    torch.testing.assert_close(td["observation"][1:], before[1:])  # untouched sub-envs keep theirs
    _, x_con_reset, _ = blocks(td["observation"][0])
    assert ((x_con_reset >= p["bias"] - 1) & (x_con_reset <= p["bias"] + 1)).all()
    td = env.rand_step(td)
    _, x_con, _ = blocks(td["next", "observation"])
    torch.testing.assert_close(x_con, td["action"] @ p["weight"].T + p["bias"])


def test_reset_draws_controllable_around_bias():
    env = build()
    p = parameters(env)
    draws = torch.stack([blocks(env.reset()["observation"])[1] for _ in range(30)])
    assert ((draws >= p["bias"] - 1) & (draws <= p["bias"] + 1)).all()
    assert draws.std(0).min() > 0.1  # random, not the constant b


def test_uncontrollable_in_range_and_fresh_every_step():
    env = build()
    p = parameters(env)
    x_unc = blocks(env.rollout(50)["next", "observation"])[2][0]  # [time, n_unc]
    assert ((x_unc >= p["mean"] - p["delta"]) & (x_unc <= p["mean"] + p["delta"])).all()
    assert (x_unc[1:] != x_unc[:-1]).all()
    # Spread over the whole interval, not a point mass near mu.
    assert (x_unc.max(0).values - x_unc.min(0).values).min() > 1.0


def test_parameters_fixed_across_steps_and_episodes():
    env = build()
    p = parameters(env)
    weight, bias, mean = p["weight"].clone(), p["bias"].clone(), p["mean"].clone()
    for _ in range(3):
        rollout = env.rollout(10)
        _, x_con, _ = blocks(rollout["next", "observation"])
        torch.testing.assert_close(x_con, rollout["action"] @ weight.T + bias)
    torch.testing.assert_close(parameters(env)["mean"], mean)


def test_parameters_equal_for_equal_seeds_and_differ_otherwise():
    a = parameters(build(seed=1))
    b = parameters(build(seed=1))
    c = parameters(build(seed=2))
    e = parameters(build(seed=1, stream="eval"))
    torch.testing.assert_close(a["weight"], b["weight"])
    torch.testing.assert_close(a["mean"], b["mean"])
    for other in (c, e):
        assert not torch.allclose(a["weight"], other["weight"])
        assert not torch.allclose(a["bias"], other["bias"])
        assert not torch.allclose(a["mean"], other["mean"])


def test_resample_draws_new_parameters_from_its_generator():
    env = build(stream="eval")
    t = distractor_transform(env)
    before = parameters(env)["bias"].clone()
    t.resample([torch.Generator().manual_seed(123)])
    assert not torch.allclose(before, parameters(env)["bias"])
    p = parameters(env)
    rollout = env.rollout(5)
    torch.testing.assert_close(
        blocks(rollout["next", "observation"])[1], rollout["action"] @ p["weight"].T + p["bias"]
    )


def test_default_ranges_are_the_released_codes():
    kinds = DistractorFamily().kinds(200, 200, action_dim=4, relevant_dim=6)
    p = draw_parameters(kinds, torch.Generator().manual_seed(0))
    assert p["weight"].shape == (200, 4)
    assert p["weight"].min() >= 0 and p["weight"].max() <= 1 / 4 and p["weight"].max() > 0.2
    assert p["bias"].min() >= 1 and p["bias"].max() <= 2
    assert p["mean"].min() >= 1 and p["mean"].max() <= 2
    assert (p["delta"] == 1).all()


def test_no_distractors_gives_the_bare_observation():
    env = build(n_con=0, n_unc=0)
    base = DMControlEnv("reacher", "hard")
    base.set_seed(derive_seeds(0).train_env)
    obs, ref = env.reset()["observation"][0], base.reset()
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
    args = (0, 0, [seeds.train_env])

    def env(task: TaskSpec):
        return make_env(task, *args, [seeds.generator("train_distractors")], [seeds.generator("train_noise")])

    a = env(TaskSpec("cheetah", "run", velocity_scale=20)).reset()["observation"][0]
    b = env(TaskSpec("cheetah", "run")).reset()["observation"][0]
    torch.testing.assert_close(a[:8], b[:8])  # position
    torch.testing.assert_close(a[8:], b[8:] / 20)  # velocity


@pytest.mark.parametrize("num_envs", [1, 2])
def test_check_env_specs(num_envs):
    check_env_specs(build(num_envs=num_envs))
    check_env_specs(build(seed=[0, 1], num_envs=num_envs))


def test_each_seed_of_a_batch_has_its_own_parameters_and_noise():
    """Seed-major groups: seed 1's sub-envs use seed 1's W, b, mu, as if it ran alone."""
    env = build(seed=[0, 1], num_envs=2)
    rollout = env.rollout(15)  # [4 sub-envs, time]
    _, x_con, x_unc = blocks(rollout["next", "observation"])
    for group, envs in ((0, slice(0, 2)), (1, slice(2, 4))):
        p = parameters(env, group)
        torch.testing.assert_close(x_con[envs], rollout["action"][envs] @ p["weight"].T + p["bias"])
        assert ((x_unc[envs] >= p["mean"] - p["delta"]) & (x_unc[envs] <= p["mean"] + p["delta"])).all()
    assert not torch.allclose(parameters(env, 0)["weight"], parameters(env, 1)["weight"])


def test_a_seed_in_a_batch_sees_what_it_sees_alone():
    """Same parameters, same initial observation (physics and distractor draws) and the same
    uncontrollable noise as the env of that seed alone."""
    batch, alone = build(seed=[3, 5, 7]), build(seed=5)
    for name in ("weight", "bias", "mean"):
        torch.testing.assert_close(parameters(batch, 1)[name], parameters(alone)[name])
    torch.testing.assert_close(batch.reset()["observation"][1], alone.reset()["observation"][0])
    action = torch.rand(3, 2) * 2 - 1
    stepped = batch.step(batch.reset().set("action", action))["next", "observation"]
    stepped_alone = alone.step(alone.reset().set("action", action[1:2]))["next", "observation"]
    torch.testing.assert_close(stepped[1], stepped_alone[0])
