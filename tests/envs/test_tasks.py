"""The dm_control task names, read without importing the suite (which imports MuJoCo): the same
tasks in the same order as the installed suite's ``ALL_TASKS``; a key of the other backend's (the
``task`` schema holds both) is refused, not ignored."""

from __future__ import annotations

import gymnasium
import pytest
from dm_control import suite

import absmask_rl
from absmask_rl.envs.tasks import (
    BACKEND_KEYS,
    GENERIC_GYM,
    check_task_options,
    compose_preset,
    dmc_tasks,
    preset_names,
    presets,
    task_spec,
)
from absmask_rl.run.config import ConfigError, validate
from tests.conftest import compose_config, run_without_traceback


def test_the_task_names_read_from_the_sources_are_the_suites():
    assert dmc_tasks() == suite.ALL_TASKS


def test_every_suite_task_is_a_preset_by_name():
    names = presets()
    assert all(f"{d}-{t}" in names for d, t in suite.ALL_TASKS)


# -- the keys of the other backend ----------------------------------------------------------------

OTHER_BACKENDS_KEY = [  # (overrides, the key named, the task's backend)
    (["task=cartpole-balance", "task.max_episode_steps=100"], "task.max_episode_steps=100", "dmc"),
    (["task=cheetah-run", "+task.kwargs.ctrl_cost_weight=0.05"], "task.kwargs=", "dmc"),
    (["task.id=Hopper-v5"], "task.id='Hopper-v5'", "dmc"),  # the default task is cheetah-run
    (["task=Hopper-v5", "task.time_limit=5"], "task.time_limit=5", "gym"),
    (["task=Hopper-v5", "task.velocity_scale=20"], "task.velocity_scale=20", "gym"),  # not scaled
    (["task=gym", "task.id=Pendulum-v1", "task.domain=cheetah"], "task.domain='cheetah'", "gym"),
]


def test_every_preset_leaves_the_other_backends_keys_unset():
    """The presets set the other backend's keys to their defaults (a YAML preset ``time_limit:
    null``), which the rule below lets pass."""
    tasks = {
        **presets(skip=preset_names("task")),
        **{n: compose_preset("task", n) for n in preset_names("task")},
    }
    tasks[GENERIC_GYM] = {**tasks[GENERIC_GYM], "id": "Pendulum-v1"}
    for task in tasks.values():
        check_task_options(task)
    for overrides in (
        ["task=walker-walk"],
        ["task=quadruped-run"],
        ["task=Hopper-v5"],
        ["task=gym", "task.id=Pendulum-v1"],
    ):
        validate(compose_config(overrides))  # merged onto the schema: every key of both backends


@pytest.mark.parametrize(("overrides", "named", "backend"), OTHER_BACKENDS_KEY)
def test_a_key_the_tasks_backend_does_not_read_is_refused_naming_its_keys(overrides, named, backend):
    """One schema holds both backends' keys; one the task's backend does not read was ignored
    (``task=cartpole-balance task.max_episode_steps=100`` trained 1000-step episodes)."""
    with pytest.raises(ConfigError) as e:
        validate(compose_config(overrides))
    message = str(e.value)
    assert message.startswith(named) and "\n" not in message, message
    assert f"is a {backend} task, whose keys are {', '.join(BACKEND_KEYS[backend])}" in message


def test_the_gymnasium_env_takes_each_backends_own_episode_length():
    """``absmask_rl/Distracted-v0`` reads the same rule through :func:`task_spec`."""
    gymnasium.register_envs(absmask_rl)
    env = gymnasium.make("absmask_rl/Distracted-v0", task="cheetah-run", time_limit=2)
    assert env.unwrapped.max_episode_steps == 200  # 2 s of 0.01 s steps
    env.close()
    env = gymnasium.make("absmask_rl/Distracted-v0", task="Hopper-v5", max_episode_steps=30)
    assert env.spec.max_episode_steps == 30
    env.close()
    assert task_spec("Hopper-v5", max_episode_steps=30).max_episode_steps == 30
    with pytest.raises(ValueError, match="time_limit=5 is for dmc tasks"):
        gymnasium.make("absmask_rl/Distracted-v0", task="Hopper-v5", time_limit=5)


def test_run_py_refuses_it_in_one_line_before_anything_starts(tmp_path):
    done = run_without_traceback(
        ["task=cartpole-balance", "task.max_episode_steps=100"], tmp_path, timeout=60
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip().splitlines() == [
        "error: task.max_episode_steps=100 is invalid: 'cartpole-balance' is a dmc task, whose keys are "
        "domain, task, velocity_scale, time_limit"
    ]
    assert not list(tmp_path.iterdir())  # no job directory
