"""The dm_control task names, read without importing the suite (which imports MuJoCo): the same
tasks in the same order as the installed suite's ``ALL_TASKS``."""

from __future__ import annotations

from dm_control import suite

from absmask_rl.envs.tasks import dmc_tasks, presets


def test_the_task_names_read_from_the_sources_are_the_suites():
    assert dmc_tasks() == suite.ALL_TASKS


def test_every_suite_task_is_a_preset_by_name():
    names = presets()
    assert all(f"{d}-{t}" in names for d, t in suite.ALL_TASKS)
