"""``absmask_rl/Distracted-v0``, the Gymnasium env, on real physics: registered by a light
``import absmask_rl``, made for every family preset and both backends, Gymnasium's own checks,
seeds as ``run.py``'s (step for step equal to the stack's envs built from the composed config),
the labels' layout, vector envs, rendering and the errors for bad arguments."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from dm_control import suite
from gymnasium.utils.env_checker import check_env
from omegaconf import OmegaConf
from torchrl.envs.utils import step_mdp

import absmask_rl
from absmask_rl.envs.distractors.family import DistractorFamily, distractor_family
from absmask_rl.envs.tasks import GENERIC_GYM, preset_names, presets
from absmask_rl.interop.gymnasium_env import DistractedEnv
from absmask_rl.run.seeding import derive_seeds
from absmask_rl.run.train import build_envs
from tests.conftest import ROOT, SCRIPT_ENV, compose_config

ID = "absmask_rl/Distracted-v0"
FAMILIES = preset_names("distractors")
SMALL = {"n_controllable": 3, "n_uncontrollable": 4}
FAST = {"marginal": {"marginal_frames": 200}}  # a short recording keeps the tests fast
# What check_env says of any env with an unbounded observation space.
UNBOUNDED = ("minimum value is -infinity", "maximum value is infinity")


def make(task: str = "cheetah-run", distractors: str = "paper", **kwargs) -> gymnasium.Env:
    return gymnasium.make(ID, task=task, distractors=distractors, **{**FAST.get(distractors, {}), **kwargs})


def stack_envs(task: str, family: str, seed: int, **kwargs):
    """The training and evaluation env of ``run.py task=<task> distractors=<family> seed=<seed>
    eval.episodes=1``, built as a run builds them (:func:`absmask_rl.run.train.build_envs`)."""
    options = {**FAST.get(family, {}), **kwargs}
    overrides = [f"distractors.{k}={v}" for k, v in options.items() if k not in ("time_limit",)]
    if "time_limit" in options:
        overrides.append(f"task.time_limit={options['time_limit']}")
    cfg = compose_config([f"task={task}", f"distractors={family}", "eval.episodes=1", *overrides])
    seeds = [derive_seeds(seed)]
    return build_envs(cfg, seeds, [seeds[0].generator("eval_distractors")])


def actions(space: gymnasium.spaces.Box, steps: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, (steps, *space.shape)).astype(np.float32)


def assert_same_episode(stack, env: gymnasium.Env, seed: int | None, steps: int) -> tuple[bool, bool]:
    """A reset (seeded with ``seed``, or not) then up to ``steps`` equal actions: equal
    observations, rewards and flags. Returns the last step's ``(terminated, truncated)``."""
    td = stack.reset()
    obs, _ = env.reset(seed=seed)
    np.testing.assert_array_equal(obs, td["observation"][0].numpy())
    for a in actions(env.action_space, steps, seed or 0):
        td["action"] = torch.from_numpy(a)[None]
        td = stack.step(td)
        obs, reward, terminated, truncated, _ = env.step(a)
        nxt = td["next"]
        np.testing.assert_array_equal(obs, nxt["observation"][0].numpy())
        assert reward == nxt["reward"].item()
        assert (terminated, truncated) == (nxt["terminated"].item(), nxt["truncated"].item())
        if terminated or truncated:
            break
        td = step_mdp(td)
    return terminated, truncated


def test_import_registers_the_env_without_torch_torchrl_tensordict_or_hydra():
    code = (
        "import sys, gymnasium, absmask_rl; gymnasium.register_envs(absmask_rl);"
        f"print({ID!r} in gymnasium.registry,"
        " sorted(m for m in ('torch', 'torchrl', 'tensordict', 'hydra') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=SCRIPT_ENV, cwd=ROOT
    )
    assert out.stdout.split() == ["True", "[]"], out.stderr


def test_a_second_registration_changes_nothing():
    spec = gymnasium.spec(ID)
    absmask_rl._register_envs()
    assert gymnasium.spec(ID) is spec


def test_the_prefixed_id_imports_the_package_itself(tmp_path):
    code = (
        "import sys, gymnasium\n"
        f"env = gymnasium.make('absmask_rl:{ID}', task='cheetah-run', distractors='random_walk',"
        " n_controllable=20, n_uncontrollable=20)\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(obs.shape, env.step(env.action_space.sample())[0].dtype, 'absmask_rl' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=SCRIPT_ENV,
        cwd=tmp_path,
        timeout=300,
    )
    assert out.stdout.strip() == "(57,) float32 True", out.stderr


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_preset_makes_an_env_with_the_presets_values(family):
    cfg = OmegaConf.to_container(compose_config([f"distractors={family}"]).distractors, resolve=True)
    assert distractor_family(family, {}) == (
        DistractorFamily.from_config(cfg),
        cfg["n_controllable"],
        cfg["n_uncontrollable"],
    )
    env = make(distractors=family, **({} if family == "none" else SMALL))
    n = 0 if family == "none" else 7
    assert env.observation_space.shape == (6 * 2 + 5 + n,) == env.unwrapped.relevant_mask.shape
    assert len(env.unwrapped.labels) == env.observation_space.shape[0]
    obs, _ = env.reset(seed=1)
    assert obs in env.observation_space and np.isfinite(obs).all()
    obs, reward, *_ = env.step(env.action_space.sample())
    assert obs in env.observation_space and np.isfinite(reward)
    env.close()


# manipulator and stacker among them: their observations have 2-D entries (arm_pos is 8 x 2).
def every_task() -> list:
    return [n for n in presets() if n != GENERIC_GYM]


@pytest.mark.slow
@pytest.mark.parametrize("task", every_task())
def test_every_task_name_of_run_py_makes_resets_and_steps(task):
    env = make(task, time_limit=5.0 if task.startswith("lqr-") else None, **SMALL)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    assert env.step(env.action_space.sample())[0].shape == env.observation_space.shape
    env.close()


def test_a_preset_option_is_a_keyword_and_overrides_the_preset():
    env = make(distractors="random_walk", sigma=0.0, **SMALL)
    first, _ = env.reset(seed=0)
    later = [env.step(env.action_space.sample())[0] for _ in range(5)]
    unc = slice(-4, None)
    assert all(np.array_equal(o[unc], first[unc]) for o in later)  # a walk without steps
    assert env.unwrapped.distractor_parameters["sigma"].tolist() == [0.0] * 4


@pytest.mark.parametrize("task", ["cheetah-run", "Hopper-v5"])
def test_gymnasiums_env_checker_passes(task):
    env = make(task, **SMALL)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    said = [str(w.message) for w in caught]
    assert not [s for s in said if not any(u in s for u in UNBOUNDED)], said


def test_the_same_seed_gives_the_same_experiment_and_another_seed_another():
    env, twin = make(**SMALL), make(**SMALL)
    a = actions(env.action_space, 5)
    runs = []
    for e, seed in ((env, 4), (twin, 4), (env, 5)):
        obs = [e.reset(seed=seed)[0], *(e.step(x)[0] for x in a)]
        runs.append((np.stack(obs), e.unwrapped.distractor_parameters))
    (same_obs, same_p), (twin_obs, twin_p), (other_obs, other_p) = runs
    np.testing.assert_array_equal(same_obs, twin_obs)
    assert same_p.keys() == other_p.keys() == {"weight", "bias", "mean", "delta"}
    assert all(np.array_equal(same_p[k], twin_p[k]) for k in same_p)
    assert not np.array_equal(same_p["weight"], other_p["weight"])
    assert not np.array_equal(same_p["mean"], other_p["mean"])
    assert not np.array_equal(same_obs, other_obs)


def test_reset_without_a_seed_is_a_new_episode_of_the_same_experiment():
    env = make(**SMALL)
    first, _ = env.reset(seed=2)
    params = env.unwrapped.distractor_parameters
    second, _ = env.reset()
    assert not np.array_equal(first, second)
    assert all(np.array_equal(params[k], v) for k, v in env.unwrapped.distractor_parameters.items())
    assert env.unwrapped.experiment_seed == 2


def test_a_first_reset_without_a_seed_draws_one_from_gymnasiums_np_random():
    env = make(**SMALL)
    env.reset()
    drawn = env.unwrapped.experiment_seed
    assert isinstance(drawn, int)
    obs, _ = env.reset(seed=drawn)
    twin = make(**SMALL)
    np.testing.assert_array_equal(obs, twin.reset(seed=drawn)[0])


@pytest.mark.parametrize("family", FAMILIES)
def test_seed_s_is_step_for_step_the_stacks_training_env_for_seed_s(family):
    train, _ = stack_envs("cheetah-run", family, 3, **SMALL)
    env = make(distractors=family, **SMALL)
    assert env.unwrapped.labels == train.input_labels
    env.reset(seed=11)  # an experiment before: a seeded reset starts afresh
    assert_same_episode(train, env, 3, 8)
    assert_same_episode(train, env, None, 8)  # the next episode of both


@pytest.mark.parametrize("family", ["paper", "ou", "noisy_tv", "marginal", "projection"])
def test_the_eval_role_is_the_stacks_evaluation_env(family):
    _, evaluation = stack_envs("cheetah-run", family, 6, **SMALL)
    env = make(distractors=family, role="eval", **SMALL)
    assert_same_episode(evaluation, env, 6, 8)
    assert_same_episode(evaluation, env, None, 4)
    train = make(distractors=family, **SMALL)
    train.reset(seed=6)
    env.reset(seed=6)
    assert not np.array_equal(train.step(np.zeros(6))[0], env.step(np.zeros(6))[0])


def test_a_gymnasium_task_is_the_stacks_env_its_terminations_included():
    train, _ = stack_envs("Hopper-v5", "paper", 0, **SMALL)
    env = make("Hopper-v5", **SMALL)
    assert env.unwrapped.labels == train.input_labels
    assert assert_same_episode(train, env, 0, 300) == (True, False)  # random actions topple it


def test_the_time_limit_truncates_a_dm_control_episode_as_the_stacks():
    train, _ = stack_envs("cheetah-run", "paper", 0, time_limit=0.05, **SMALL)
    env = make(time_limit=0.05, **SMALL)
    env.reset(seed=0)
    flags = [env.step(np.zeros(6))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    assert_same_episode(train, env, 0, 5)


def test_a_hopper_that_falls_is_terminated_not_truncated():
    env = make("Hopper-v5", distractors="none")
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(env.action_space.high)
        steps += 1
    assert (terminated, truncated) == (True, False) and steps < 400


def test_the_relevant_inputs_are_the_tasks_own_observation():
    env = make(**SMALL)
    seed = 7
    obs, _ = env.reset(seed=seed)
    raw = suite.load("cheetah", "run", task_kwargs={"random": derive_seeds(seed).train_env})
    raw.reset()  # the reset at the construction of the stack's env, then its first episode
    ts = raw.reset()
    mask = env.unwrapped.relevant_mask
    labels = np.array(env.unwrapped.labels)

    def flat(observation) -> np.ndarray:
        values = np.concatenate([np.ravel(v) for v in observation.values()])
        velocity = np.array(["velocity" in label for label in labels[mask]])
        return np.where(velocity, values / 20, values).astype(np.float32)  # the preset's velocity_scale

    np.testing.assert_array_equal(obs[mask], flat(ts.observation))
    for a in actions(env.action_space, 5):
        obs = env.step(a)[0]
        ts = raw.step(a.astype(np.float64))
        np.testing.assert_array_equal(obs[mask], flat(ts.observation))
    assert mask.sum() == 17 and all(label.startswith("relevant:") for label in labels[mask])


def test_controllable_inputs_follow_the_action_and_the_noisy_tv_does_not():
    env, twin = make(distractors="noisy_tv", **SMALL), make(distractors="noisy_tv", **SMALL)
    labels = np.array(env.unwrapped.labels)
    con = np.char.startswith(labels, "controllable[")
    unc = np.char.startswith(labels, "uncontrollable:noisy_tv[")
    assert con.sum() == 3 and unc.sum() == 4
    env.reset(seed=1)
    twin.reset(seed=1)
    for _ in range(3):
        a = env.action_space.sample()
        obs, other = env.step(a)[0], twin.step(-a)[0]
        assert (obs[con] != other[con]).all()
        np.testing.assert_array_equal(obs[unc], other[unc])
        assert not np.array_equal(obs[env.unwrapped.relevant_mask], other[env.unwrapped.relevant_mask])


def test_a_projection_mixes_every_input_and_marks_none_relevant():
    env = make(distractors="projection", **SMALL)
    assert env.unwrapped.labels == [f"mixed[{i}]" for i in range(24)]
    assert not env.unwrapped.relevant_mask.any()
    assert env.unwrapped.source_labels[0] == "relevant:position[0]"


def test_reward_coupling_adds_to_the_reward_and_reports_the_tasks_own():
    env = make(distractors="reward_coupled", **SMALL)
    env.reset(seed=0)
    _, reward, *_, info = env.step(np.zeros(6, dtype=np.float32))
    assert reward != info["task_reward"]


@pytest.mark.parametrize(
    ("mode", "context"),
    [
        ("sync", None),
        ("async", "fork"),
        # The default: TorchRL (imported with the env) makes it spawn, workers importing torch anew.
        pytest.param("async", None, marks=pytest.mark.slow),
    ],
)
def test_a_vector_env_runs_consecutive_experiment_seeds(mode, context):
    kwargs = {"task": "cheetah-run", "distractors": "ou", "time_limit": 0.03, **SMALL}
    options = {} if context is None else {"vector_kwargs": {"context": context}}
    vec = gymnasium.make_vec(ID, num_envs=2, vectorization_mode=mode, **options, **kwargs)
    singles = [gymnasium.make(ID, **kwargs) for _ in range(2)]
    a = actions(vec.single_action_space, 3)
    try:
        obs, _ = vec.reset(seed=10)
        for k, single in enumerate(singles):
            np.testing.assert_array_equal(obs[k], single.reset(seed=10 + k)[0])
        for x in a:
            obs, _, _, truncated, _ = vec.step(np.stack([x, x]))
            for k, single in enumerate(singles):
                np.testing.assert_array_equal(obs[k], single.step(x)[0])
        assert truncated.all()  # 0.03 s: three steps
        obs, *_ = vec.step(np.stack([a[0], a[0]]))  # the autoreset: the next episode of each
        for k, single in enumerate(singles):
            np.testing.assert_array_equal(obs[k], single.reset()[0])
    finally:
        vec.close()


def test_rgb_array_renders_the_tasks_frame():
    for task, shape in (("cheetah-run", (240, 320, 3)), ("Hopper-v5", (480, 480, 3))):
        env = make(task, distractors="none", render_mode="rgb_array")
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == shape and frame.dtype == np.uint8 and frame.std() > 0
    small = make(distractors="none", render_mode="rgb_array", width=64, height=48)
    small.reset(seed=0)
    assert small.render().shape == (48, 64, 3)


@pytest.mark.parametrize(
    ("kwargs", "says"),
    [
        ({"task": "cheetah-runn"}, "task='cheetah-runn' is not a task (closest: cheetah-run"),
        ({"task": "gym"}, "task='gym' is not a task"),
        ({"distractors": "randomwalk"}, "distractors='randomwalk' is not a distractor family (did you mean"),
        (
            {"distractors": "random_walk", "theta_low": 0.1},
            "has no option theta_low; allowed: ['bias_high', 'bias_low', 'controllable', 'delta', "
            "'mean_high', 'mean_low', 'n_controllable', 'n_uncontrollable', 'sigma', 'uncontrollable', "
            "'weight_high', 'weight_low']",
        ),
        ({"distractors": "paper", "sigma": 0.1}, "has no option sigma; allowed:"),
        ({"role": "test"}, "role='test' is invalid: must be one of ('train', 'eval')"),
        ({"plugins": "my_pkg"}, "plugins='my_pkg' is invalid: must be a list of module names"),
        ({"n_controllable": -1}, "n_controllable=-1 is invalid: must be an integer >= 0"),
        (
            {"distractors": "ou", "sigma": "big"},
            "distractors.sigma='big' is invalid: must be a finite number",
        ),
        ({"task": "Hopper-v5", "time_limit": 1.0}, "time_limit=1.0 is for dmc tasks"),
        (
            {"task": "lqr-lqr_2_1"},
            "lqr-lqr_2_1 has no time limit (its episodes end only on success): pass time_limit",
        ),
        ({"distractors": "reward_coupled", "n_uncontrollable": 0}, "reward coupling needs uncontrollable"),
    ],
)
def test_bad_arguments_are_one_line_value_errors_naming_the_allowed(kwargs, says):
    with pytest.raises(ValueError) as e:
        gymnasium.make(ID, **kwargs)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_an_unknown_keyword_also_names_the_envs_own_arguments():
    with pytest.raises(ValueError, match=r"and the env's own: \['task', 'distractors', 'plugins', 'role'"):
        DistractedEnv(distractors="gaussian", rho=0.5)


SINUSOIDS = {"freq_low": 0.01, "freq_high": 0.1, "mean_low": 1.0, "mean_high": 2.0, "amplitude": 1.0}


def test_a_users_kind_by_import_path_is_the_stacks_env_for_the_same_config(monkeypatch):
    """``uncontrollable=<import path>`` and its options, as ``run.py``'s ``distractors.*`` keys
    take them: the same env step for step, filed under a family name that says the kind changed."""
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "sinusoid_distractors"))
    kind = {"uncontrollable": "sinusoids.Sinusoid", **SINUSOIDS}
    train, _ = stack_envs("cheetah-run", "paper", 3, **SMALL, **kind)
    env = make(**SMALL, **kind)
    assert env.unwrapped.labels == train.input_labels and "uncontrollable:sinusoid[0]" in train.input_labels
    assert_same_episode(train, env, 3, 8)
    assert env.unwrapped.family.name == "paper+uncontrollable=sinusoids.Sinusoid"


def test_a_plugin_registers_a_kind_the_env_chooses_by_name(tmp_path, monkeypatch):
    (tmp_path / "my_kinds.py").write_text(
        "from absmask_rl.envs.distractors.family import register_kind\n"
        "from sinusoids import Sinusoid\n"
        "register_kind(type('Waves', (Sinusoid,), {'name': 'waves'}))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "sinusoid_distractors"))
    env = make(plugins=["my_kinds"], uncontrollable="waves", **SMALL, **SINUSOIDS)
    assert "uncontrollable:waves[0]" in env.unwrapped.labels
    with pytest.raises(ValueError, match="plugin 'no_such_plugin' cannot be imported"):
        make(plugins=["no_such_plugin"])
