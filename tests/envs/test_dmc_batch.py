"""DMCBatch on real dm_control physics: TorchRL's spec contract, and the same data as the TorchRL pipeline."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from dm_control import suite
from torchrl.envs import (
    CatTensors,
    Compose,
    DMControlEnv,
    DoubleToFloat,
    ObservationNorm,
    RewardSum,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs, step_mdp

from absmask_rl.envs.distractors.family import DistractorFamily
from absmask_rl.envs.distractors.transform import Distractors, draw_parameters, relevant_labels
from absmask_rl.envs.lockstep import DMCBatch, DMCSubEnv, load_suite_task


def actions(env: DMCBatch, steps: int, seed: int = 0) -> torch.Tensor:
    """A fixed action sequence inside the bounds, ``[steps, N, A]``."""
    g = torch.Generator().manual_seed(seed)
    return torch.rand((steps, *env.action_spec.shape), generator=g) * 2 - 1


def run(env, td, acts: torch.Tensor) -> tuple[list, object]:
    """Step ``env`` with ``acts``: the ``next`` tensordict of every step, and the tensordict to go on from."""
    out = []
    for action in acts:
        td.set("action", action)
        td = env.step(td)
        out.append(td["next"].clone())
        td = step_mdp(td)
    return out, td


def torchrl_pipeline(domain: str, task: str, seed: int, velocity_scale: float) -> TransformedEnv:
    """What the project's ``make_env`` built before DMCBatch: one TorchRL ``DMControlEnv``."""
    base = DMControlEnv(domain, task)
    base.set_seed(seed)
    keys = list(base.observation_spec.keys())
    transforms = []
    velocity_keys = [k for k in keys if "velocity" in k]
    if velocity_keys and velocity_scale != 1.0:
        transforms.append(
            ObservationNorm(loc=0.0, scale=1.0 / velocity_scale, in_keys=velocity_keys, standard_normal=False)
        )
    transforms += [
        DoubleToFloat(in_keys=[*keys, "reward"], in_keys_inv=["action"]),
        CatTensors(keys, "observation", sort=False, unsqueeze_if_oor=True),
    ]
    return TransformedEnv(base, Compose(*transforms))


BATCHES = [("cheetah", "run", [0]), ("reacher", "hard", [0, 1, 2])]


@pytest.mark.parametrize(("domain", "task", "seeds"), BATCHES)
def test_check_env_specs(domain, task, seeds):
    env = DMCBatch(domain, task, seeds, velocity_scale=10.0)
    check_env_specs(env)
    n = len(seeds)
    assert env.batch_size == torch.Size([n])
    assert env.observation_spec["observation"].shape == (n, len(env.relevant_labels))
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.action_spec.dtype == torch.float32 and env.action_spec.shape[0] == n
    assert env.reward_spec.shape == (n, 1) and env.reward_spec.dtype == torch.float32
    assert set(env.full_done_spec.keys()) == {"done", "terminated", "truncated"}


@pytest.mark.parametrize(("domain", "task", "seeds"), BATCHES)
def test_check_env_specs_with_distractors(domain, task, seeds):
    env = DMCBatch(domain, task, seeds)
    a = env.action_spec.shape[-1]
    kinds = DistractorFamily().kinds(20, 20, a, len(env.relevant_labels))
    parameters = draw_parameters(kinds, torch.Generator().manual_seed(0))
    distractors = Distractors(kinds, parameters, torch.Generator().manual_seed(1))
    wrapped = TransformedEnv(env, Compose(distractors, RewardSum()))
    check_env_specs(wrapped)
    assert wrapped.observation_spec["observation"].shape == (len(seeds), len(env.relevant_labels) + 40)


# walker: a scalar entry ("height") and no velocity scaling (make_env then has no ObservationNorm).
@pytest.mark.parametrize(
    ("domain", "task", "velocity_scale"), [("cheetah", "run", 20.0), ("walker", "walk", 1.0)]
)
def test_same_data_as_torchrl_pipeline(domain, task, velocity_scale):
    s, i = 5, 1
    env = DMCBatch(domain, task, [3, s, 8], velocity_scale=velocity_scale)
    reference = torchrl_pipeline(domain, task, s, velocity_scale)
    acts = actions(env, 20)

    td, ref_td = env.reset(), reference.reset()
    torch.testing.assert_close(td["observation"][i], ref_td["observation"])
    (ours, _), (theirs, _) = run(env, td, acts), run(reference, ref_td, acts[:, i])
    for a, b in zip(ours, theirs, strict=True):
        torch.testing.assert_close(a["observation"][i], b["observation"])
        torch.testing.assert_close(a["reward"][i], b["reward"])
        for key in ("done", "terminated", "truncated"):
            assert a[key][i] == b[key]
    spec = reference.base_env.observation_spec
    assert env.dmc_observation_keys == list(spec.keys())
    assert env.relevant_labels == relevant_labels(spec, env.dmc_observation_keys)


def test_velocities_are_divided_by_the_scale():
    plain, scaled = DMCBatch("cheetah", "run", [4]), DMCBatch("cheetah", "run", [4], velocity_scale=20.0)
    x, y = plain.reset()["observation"], scaled.reset()["observation"]
    velocity = torch.tensor([label.startswith("relevant:velocity") for label in plain.relevant_labels])
    torch.testing.assert_close(y[:, velocity], x[:, velocity] / 20)
    torch.testing.assert_close(y[:, ~velocity], x[:, ~velocity])


def test_sub_envs_are_independent():
    env = DMCBatch("reacher", "hard", [0, 1, 0])
    td = env.reset()
    obs = td["observation"]
    torch.testing.assert_close(obs[0], obs[2])
    assert not torch.allclose(obs[0], obs[1])
    acts = actions(env, 5)
    acts[:, 2] = acts[:, 0]
    last = run(env, td, acts)[0][-1]["observation"]
    torch.testing.assert_close(last[0], last[2])


def test_returned_tensors_are_not_overwritten_by_later_steps():
    env = DMCBatch("reacher", "hard", [0, 1])
    td = env.rand_step(env.reset())
    first = td["next"].clone()
    env.rand_step(step_mdp(td))
    for key in ("observation", "reward", "done", "terminated", "truncated"):
        torch.testing.assert_close(td["next", key], first[key])


def test_partial_reset_resets_only_the_masked_sub_envs():
    seeds = [0, 1, 2]
    env = DMCBatch("reacher", "hard", seeds)
    untouched = DMCBatch("reacher", "hard", seeds)  # never reset again: where the others keep going
    fresh = DMCBatch("reacher", "hard", seeds)  # the next initial state of each sub-env's RNG
    fresh.reset()
    fresh_td = fresh.reset()
    acts = actions(env, 6)

    td, ref_td = env.reset(), untouched.reset()
    _, td = run(env, td, acts[:3])
    _, ref_td = run(untouched, ref_td, acts[:3])
    mask = torch.tensor([[True], [False], [True]])
    td["_reset"] = mask
    td = env.reset(td)
    keep, reset = ~mask.squeeze(-1), mask.squeeze(-1)
    torch.testing.assert_close(td["observation"][keep], ref_td["observation"][keep])
    torch.testing.assert_close(td["observation"][reset], fresh_td["observation"][reset])
    assert not td["done"].any()

    def last_observation(e: DMCBatch, start) -> torch.Tensor:
        return run(e, start, acts[3:])[0][-1]["observation"]

    ours = last_observation(env, td)
    torch.testing.assert_close(ours[keep], last_observation(untouched, ref_td)[keep])
    torch.testing.assert_close(ours[reset], last_observation(fresh, fresh_td)[reset])


def test_partial_step_steps_only_the_masked_sub_envs():
    env = DMCBatch("reacher", "hard", [0, 1])
    td = env.reset()
    before = td["observation"].clone()
    td["action"] = env.action_spec.rand()
    td["_step"] = torch.tensor([[True], [False]])
    td["truncated"][1] = td["done"][1] = True  # a finished sub-env, left out: its flags stay
    out = env.step(td)["next"]
    assert not torch.allclose(out["observation"][0], before[0])
    torch.testing.assert_close(out["observation"][1], before[1])
    assert out["reward"][1].item() == 0.0
    assert out["done"].squeeze(-1).tolist() == out["truncated"].squeeze(-1).tolist() == [False, True]
    assert not out["terminated"].any()


def test_episode_ends_truncated_on_the_last_step_only():
    env = DMCBatch("reacher", "hard", [0, 1])
    rollout = env.rollout(1100)  # stops at the first done
    assert rollout.shape == (2, 1000)
    flags = rollout["next"].select("truncated", "terminated", "done")
    truncated, terminated, done = flags["truncated"], flags["terminated"], flags["done"]
    assert truncated[:, -1].all() and not truncated[:, :-1].any()
    assert not terminated.any()
    assert torch.equal(done, truncated)


def test_set_seed_seeds_sub_env_i_with_seed_plus_i():
    env = DMCBatch("cheetah", "run", [0, 0, 0])
    next_seed = env.set_seed(10)
    assert isinstance(next_seed, int) and next_seed != 10
    assert env.seeds == (10, 11, 12)
    torch.testing.assert_close(
        env.reset()["observation"], DMCBatch("cheetah", "run", [10, 11, 12]).reset()["observation"]
    )
    single = torchrl_pipeline("cheetah", "run", 11, 1.0)
    env.set_seed(10)
    torch.testing.assert_close(env.reset()["observation"][1], single.reset()["observation"])


def test_rejects_an_empty_batch():
    with pytest.raises(ValueError):
        DMCBatch("reacher", "hard", [])


def dm_control_env(domain: str, task: str, seed: int, flat: bool):
    """dm_control's own env, its task RNG seeded as DMCBatch's sub-env; ``flat``: one
    ``observations`` vector by dm_control's ``flatten_observation``."""
    random = np.random.RandomState(seed)
    return suite.load(domain, task, {"random": random}, environment_kwargs={"flat_observation": flat})


def flat_observation(ts) -> torch.Tensor:
    return torch.from_numpy(ts.observation["observations"]).float()


def test_a_2d_observation_entry_is_flattened_row_major_and_labelled_by_flat_index():
    seed = 3
    env = DMCBatch("manipulator", "bring_ball", [seed], velocity_scale=10.0)
    as_dict, flat = (dm_control_env("manipulator", "bring_ball", seed, f) for f in (False, True))
    for e in (as_dict, flat):
        e.reset()  # DMCBatch resets each sub-env once at construction, as DMControlEnv.set_seed does
    td = env.reset()
    entries = as_dict.reset().observation
    assert entries["arm_pos"].shape == (8, 2)

    # Each label names its element: relevant:<key>[i] is entries[key].ravel()[i].
    named = []
    for label in env.relevant_labels:
        key, index = label.removeprefix("relevant:").removesuffix("]").split("[")
        named.append(np.ravel(entries[key])[int(index)])
    torch.testing.assert_close(td["observation"][0], torch.tensor(named, dtype=torch.float32))
    assert env.relevant_labels[:3] == ["relevant:arm_pos[0]", "relevant:arm_pos[1]", "relevant:arm_pos[2]"]
    torchrl_spec = DMControlEnv("manipulator", "bring_ball").observation_spec
    assert env.relevant_labels == relevant_labels(torchrl_spec, list(entries))

    # dm_control's flat observation, step for step; no manipulator key is named "velocity", so
    # velocity_scale leaves every element as it is.
    torch.testing.assert_close(td["observation"][0], flat_observation(flat.reset()))
    acts = actions(env, 3)
    for action, out in zip(acts, run(env, td, acts)[0], strict=True):
        ts = flat.step(action[0].numpy())
        torch.testing.assert_close(out["observation"][0], flat_observation(ts))
        torch.testing.assert_close(out["reward"][0], torch.tensor([ts.reward], dtype=torch.float32))


@pytest.mark.parametrize(
    ("domain", "task", "time_limit"), [("cartpole", "balance", None), ("finger", "spin", 0.5)]
)
def test_the_episode_length_is_dm_control_s_own(domain, task, time_limit):
    """``max_episode_steps`` (from the task factory's public default, or ``time_limit``) is the step
    at which dm_control itself ends the episode."""
    sub = DMCSubEnv(domain, task, 0, time_limit)
    env = load_suite_task(domain, task, 0, time_limit)
    env.reset()
    steps, zero = 0, np.zeros(env.action_spec().shape)
    while not env.step(zero).last():
        steps += 1
    assert sub.max_episode_steps == steps + 1


def test_reseeding_a_sub_env_in_place_equals_a_fresh_one():
    sub, row, fresh = DMCSubEnv("cartpole", "swingup", 1), np.zeros(5), np.zeros(5)
    sub.seed(7)
    sub.reset(row)
    DMCSubEnv("cartpole", "swingup", 7).reset(fresh)
    assert np.array_equal(row, fresh)
