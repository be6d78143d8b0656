"""The Gymnasium backend of the lockstep env: specs, seeding as Gymnasium's own, labels from
``observation_structure``, terminated vs truncated, the per-sub-env replay record, rendering."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from absmask_rl.envs.lockstep import GymBatch, PhysicsMismatchError
from absmask_rl.envs.tasks import MUJOCO_V5, check_gym_id


@pytest.mark.parametrize("env_id", MUJOCO_V5)
def test_every_mujoco_v5_task_has_valid_specs_and_a_label_per_input(env_id):
    env = GymBatch(env_id, [0, 1])
    check_env_specs(env)
    dim = env.observation_spec["observation"].shape[-1]
    assert len(env.relevant_labels) == len(set(env.relevant_labels)) == dim
    assert all(label.startswith("relevant:") for label in env.relevant_labels)
    assert not any(label.startswith("relevant:observation[") for label in env.relevant_labels)
    assert env.observation_spec["observation"].dtype == torch.float32


def test_hoppers_labels_name_its_joints():
    assert GymBatch("Hopper-v5", [0]).relevant_labels == [
        *(f"relevant:qpos[{j}]" for j in ("rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint")),
        *(
            f"relevant:qvel[{j}]"
            for j in ("rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint")
        ),
    ]


def test_a_sub_env_starts_as_gymnasium_reset_with_its_seed():
    env = GymBatch("Hopper-v5", [3, 8])
    obs = env.reset()["observation"]
    for i, seed in enumerate((3, 8)):
        plain = gymnasium.make("Hopper-v5")
        plain.reset(seed=seed)
        second, _ = plain.reset()  # the batch env resets once at construction, as a seeded TorchRL env
        np.testing.assert_array_equal(obs[i].numpy(), second.astype(np.float32))
    assert not torch.equal(obs[0], obs[1])


def run(env, steps: int, seed: int = 0) -> list[TensorDict]:
    torch.manual_seed(seed)
    td, out = env.reset(), []
    for _ in range(steps):
        td = env.step(td.set("action", env.action_spec.rand()))
        out.append(td["next"].clone())
        done = td["next", "done"]
        td = step_mdp(td)
        if done.any():
            td.update(env.reset(TensorDict({"_reset": done}, env.batch_size)))
    return out


def test_a_fall_is_terminated_and_a_time_limit_truncated():
    falls = torch.stack([t["terminated"] for t in run(GymBatch("Hopper-v5", [0, 1]), 200)])
    assert (
        falls.any() and not torch.stack([t["truncated"] for t in run(GymBatch("Hopper-v5", [0]), 60)]).any()
    )
    limited = run(GymBatch("InvertedPendulum-v5", [0], max_episode_steps=5), 5)
    assert [bool(t["truncated"]) for t in limited] == [False] * 4 + [True]
    assert not any(bool(t["terminated"]) for t in limited)
    assert all(torch.equal(t["done"], t["terminated"] | t["truncated"]) for t in limited)


def test_the_replay_record_puts_another_batch_where_this_one_is():
    env = GymBatch("Hopper-v5", [0, 1])
    run(env, 120)
    record = env.replay_state()
    assert len(record["actions"][0]) != len(record["actions"][1])  # each since its own reset
    other = GymBatch("Hopper-v5", [5, 6])
    other.load_replay_state(record)
    np.testing.assert_array_equal(other._obs, env._obs)
    action = env.action_spec.rand()
    a, b = env.step(TensorDict({"action": action}, [2])), other.step(TensorDict({"action": action}, [2]))
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    record["physics"][1] = "0" * 64
    with pytest.raises(PhysicsMismatchError, match="sub-env 1's physics"):
        GymBatch("Hopper-v5", [5, 6]).load_replay_state(record)


def test_a_sub_env_stepped_after_its_end_starts_a_new_episode():
    env = GymBatch("InvertedPendulum-v5", [0], max_episode_steps=2)
    action = TensorDict({"action": torch.zeros(1, 1)}, [1])
    steps = [env.step(action)["next"] for _ in range(3)]
    assert [bool(s["done"]) for s in steps] == [False, True, False]
    assert float(steps[2]["reward"]) == 0.0


def test_frames_render_from_the_envs_default_camera():
    frame = GymBatch("Hopper-v5", [0]).render(0, 48, 64)
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0


@pytest.mark.parametrize(
    ("env_id", "message"),
    [
        ("CartPole-v1", "has the action space Discrete"),
        ("Hoper-v5", "not a registered Gymnasium id \\(closest: Hopper-v5"),
    ],
)
def test_an_unusable_id_is_one_clear_error(env_id, message):
    with pytest.raises(ValueError, match=message):
        check_gym_id(env_id)
