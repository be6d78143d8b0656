"""One set of rules for every entry: a task or distractor value ``run.py`` refuses, the Gymnasium
env ``absmask_rl/Distracted-v0`` refuses too, with the same line, before it builds anything."""

from __future__ import annotations

import gymnasium
import pytest

from absmask_rl.envs.distractors import family
from absmask_rl.interop.gymnasium_env import DistractedEnv
from absmask_rl.run.config import ConfigError, compose, validate
from tests.conftest import CONF, compose_config

ID = "absmask_rl:absmask_rl/Distracted-v0"
TASK = "cartpole-balance"
NAN, INF = float("nan"), float("inf")

# (run.py's overrides, the env's keywords, run.py's message). The env's message is the same, a task
# option named by its keyword (``time_limit``, not ``task.time_limit``). Memory: 8 GB available.
SHARED = [
    (
        ["distractors.mean_low=5", "distractors.mean_high=1"],
        {"mean_low": 5, "mean_high": 1},
        "distractors.mean_low=5 is invalid: must be <= distractors.mean_high=1",
    ),
    (
        ["distractors.bias_low=3"],
        {"bias_low": 3},
        "distractors.bias_low=3 is invalid: must be <= distractors.bias_high=2.0",
    ),
    (
        ["distractors=ou", "distractors.theta_low=0.5", "distractors.theta_high=0.1"],
        {"distractors": "ou", "theta_low": 0.5, "theta_high": 0.1},
        "distractors.theta_low=0.5 is invalid: must be <= distractors.theta_high=0.1",
    ),
    (
        ["task.time_limit=-1"],
        {"time_limit": -1},
        "task.time_limit=-1 is invalid: must be null or a finite number > 0",
    ),
    (
        ["task.time_limit=0"],
        {"time_limit": 0},
        "task.time_limit=0 is invalid: must be null or a finite number > 0",
    ),
    (
        ["task.time_limit=inf"],
        {"time_limit": INF},
        "task.time_limit=inf is invalid: must be null or a finite number > 0",
    ),
    (
        ["task.time_limit=nan"],
        {"time_limit": NAN},
        "task.time_limit=nan is invalid: must be null or a finite number > 0",
    ),
    (
        ["distractors.n_uncontrollable=1000000000"],
        {"n_uncontrollable": 10**9},
        "distractors.n_uncontrollable=1000000000 is invalid: 1000000020 distractor inputs need about "
        "300.0 GB per env (300 bytes each), this machine has 8.0 GB available",
    ),
    (
        ["distractors.n_controllable=-1"],
        {"n_controllable": -1},
        "distractors.n_controllable=-1 is invalid: must be an integer >= 0",
    ),
    (
        ["distractors.n_uncontrollable=2.5"],
        {"n_uncontrollable": 2.5},
        "distractors.n_uncontrollable=2.5 is invalid: must be an integer >= 0",
    ),
    (["distractors.delta=nan"], {"delta": NAN}, "distractors.delta=nan is invalid: must be a finite number"),
    (["distractors.delta=inf"], {"delta": INF}, "distractors.delta=inf is invalid: must be a finite number"),
    (
        ["distractors=gaussian", "distractors.sigma=-1"],
        {"distractors": "gaussian", "sigma": -1},
        "distractors.sigma=-1 is invalid: must be a number >= 0",
    ),
    (
        ["distractors=reward_coupled", "distractors.n_uncontrollable=0"],
        {"distractors": "reward_coupled", "n_uncontrollable": 0},
        "distractors.reward_coupling=1.0 is invalid: reward coupling needs uncontrollable inputs: "
        "distractors.n_uncontrollable > 0",
    ),
    (
        ["distractors=reward_coupled", "distractors.reward_coupling=inf"],
        {"distractors": "reward_coupled", "reward_coupling": INF},
        "distractors.reward_coupling=inf is invalid: must be a finite number (0: off)",
    ),
]
# run.py's own keys (the env has no learner).
RUN_ONLY = [
    (["algo.critic_lr=inf"], "algo.critic_lr=inf is invalid: must be a finite number > 0"),
    (["mask.temperature=inf"], "mask.temperature=inf is invalid: must be a finite number > 0"),
    (["mask=stg", "mask.lam=nan"], "mask.lam=nan is invalid: must be a finite number >= 0"),
    (["mask=group_lasso", "mask.lam=inf"], "mask.lam=inf is invalid: must be a finite number >= 0"),
    (
        ["aux=dbc", "mask=none", "aux.bisim_coef=nan"],
        "aux.bisim_coef=nan is invalid: must be a finite number >= 0",
    ),
    (["algo.critic_lr=nan"], "algo.critic_lr=nan is invalid: must be a finite number > 0"),
    (["algo=ppo", "algo.lr=inf"], "algo.lr=inf is invalid: must be a finite number > 0"),
    (
        ["algo=ppo", "algo.entropy_coeff=inf"],
        "algo.entropy_coeff=inf is invalid: must be a finite number >= 0",
    ),
    (["algo=td3", "algo.target_noise=nan"], "algo.target_noise=nan is invalid: must be a finite number >= 0"),
]


@pytest.fixture(autouse=True)
def eight_gb_and_no_build(monkeypatch):
    """The same available memory for both entries (the message names it), and an env that fails
    the test if a check comes only after the task is built."""
    monkeypatch.setattr(family, "available_bytes", lambda: 8_000_000_000)

    def built(self, seed):
        raise AssertionError("the env was built before its options were checked")

    monkeypatch.setattr(DistractedEnv, "_make_sub_env", built)


def run_error(overrides: list[str]) -> str:
    with pytest.raises(ConfigError) as e:
        validate(compose(CONF, [f"task={TASK}", *overrides]))  # a wrong type while composing
    return str(e.value)


@pytest.mark.parametrize(("overrides", "kwargs", "message"), SHARED, ids=[" ".join(c[0]) for c in SHARED])
def test_run_py_and_the_gymnasium_env_refuse_the_same_values_with_the_same_line(overrides, kwargs, message):
    assert run_error(overrides) == message
    with pytest.raises(ValueError) as e:
        gymnasium.make(ID, task=TASK, **kwargs)
    assert str(e.value) == message.removeprefix("task.")


@pytest.mark.parametrize(("overrides", "message"), RUN_ONLY, ids=[" ".join(c[0]) for c in RUN_ONLY])
def test_run_py_refuses_an_infinite_or_nan_learning_rate_or_coefficient(overrides, message):
    assert run_error(overrides) == message


def test_the_defaults_pass_both_and_the_env_would_then_be_built():
    validate(compose_config([f"task={TASK}"]))
    with pytest.raises(AssertionError, match="built before"):  # the checks let it through to the build
        gymnasium.make(ID, task=TASK)
