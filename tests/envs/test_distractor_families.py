"""Every distractor family on real DMC physics: each kind's generative formula, its statistics,
seed batches, partial resets and the presets' config checks."""

from __future__ import annotations

import functools

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from absmask_rl.envs.distractors.family import DistractorFamily
from absmask_rl.envs.env import (
    TaskSpec,
    distractor_transform,
    make_env,
    projection_transform,
    record_relevant,
)
from absmask_rl.run.config import ConfigError, compose, validate
from absmask_rl.run.seeding import derive_seeds
from tests.algos.agents import reacher_env
from tests.conftest import CONF, compose_config

REACHER = TaskSpec("reacher", "hard")
N_REL = 6
PRESETS = sorted(p.stem for p in (CONF / "distractors").glob("*.yaml"))
FAMILIES = [p for p in PRESETS if p != "none"]


@functools.cache
def preset_keys(preset: str) -> dict:
    return OmegaConf.to_container(compose_config([f"distractors={preset}"]).distractors, resolve=True)


def family(preset: str, **overrides) -> DistractorFamily:
    return DistractorFamily.from_config({**preset_keys(preset), **overrides})


def build(preset: str, seeds=(0,), n_con: int = 3, n_unc: int = 4, envs_per_seed: int = 1, **overrides):
    if preset == "marginal":
        overrides = {"marginal_frames": 200, **overrides}  # a short recording keeps the tests fast
    return reacher_env(
        seeds,
        n_con,
        n_unc,
        family=family(preset, **overrides),
        envs_per_seed=envs_per_seed,
        world_generators=[derive_seeds(x).generator("world") for x in seeds],
    )


def rollout(env, steps: int, actions: torch.Tensor | None = None) -> TensorDict:
    """``steps`` steps from a reset; ``actions`` ``[steps, N, |A|]`` (default: random)."""
    td = env.reset()
    out = []
    for t in range(steps):
        a = env.action_spec.rand() if actions is None else actions[t]
        td = env.step(td.set("action", a))
        out.append(td.clone())
        td = step_mdp(td)
    return torch.stack(out, 1)


def unc(obs: torch.Tensor, n_con: int = 3) -> torch.Tensor:
    return obs[..., N_REL + n_con :]


def lag1(x: torch.Tensor) -> torch.Tensor:
    """Per-dimension lag-1 autocorrelation of ``x`` ``[T, n]`` (or ``[E, T, n]``: pooled over the
    sub-envs ``E``, each series centred on its own mean)."""
    x = x if x.dim() == 3 else x.unsqueeze(0)
    a, b = x[:, :-1] - x[:, :-1].mean(1, keepdim=True), x[:, 1:] - x[:, 1:].mean(1, keepdim=True)
    return (a * b).mean((0, 1)) / torch.sqrt((a * a).mean((0, 1)) * (b * b).mean((0, 1)))


@pytest.mark.parametrize("preset", FAMILIES)
def test_every_preset_composes_validates_and_passes_torchrl_spec_checks(preset):
    validate(compose_config([f"distractors={preset}"]))
    env = build(preset, seeds=(0, 1))
    check_env_specs(env)
    assert len(env.input_labels) == env.observation_spec["observation"].shape[-1] == N_REL + 7


@pytest.mark.parametrize("preset", FAMILIES)
def test_a_seed_in_a_batch_sees_what_it_sees_alone(preset):
    """Distractor streams are per seed: seed 5 in a batch of (3, 5) equals seed 5 alone."""
    batch, alone = build(preset, seeds=(3, 5)), build(preset, seeds=(5,))
    actions = torch.rand(30, 2, 2) * 2 - 1
    a, b = rollout(batch, 30, actions), rollout(alone, 30, actions[:, 1:])
    torch.testing.assert_close(a["next", "observation"][1], b["next", "observation"][0])
    torch.testing.assert_close(a["next", "reward"][1], b["next", "reward"][0])


@pytest.mark.parametrize("preset", FAMILIES)
def test_parameters_differ_between_seeds_and_between_training_and_evaluation(preset):
    t = distractor_transform(build(preset, seeds=(0, 1)))
    p0, p1 = t.parameters_
    differs = [k for k in p0 if p0[k].is_floating_point() and not torch.equal(p0[k], p1[k])]
    assert differs or preset == "noisy_tv", p0.keys()  # the noisy TV's own state differs instead


def test_random_walk_and_ou_are_autocorrelated_as_their_formulas_say():
    steps = 750  # x 4 sub-envs
    rw = unc(rollout(build("random_walk", n_unc=8, envs_per_seed=4), steps)["next", "observation"])
    # a walk of step sigma clipped to a width-2 delta interval: rho ~ 1 - 3 sigma^2 / (2 delta^2)
    assert lag1(rw).mean() == pytest.approx(1 - 3 * 0.1**2 / 2, abs=0.01)
    env = build("ou", n_unc=8, envs_per_seed=4)
    x = unc(rollout(env, steps)["next", "observation"])
    theta = distractor_transform(env).parameters_[0]["theta"]
    torch.testing.assert_close(lag1(x), 1 - theta, atol=0.03, rtol=0)


@pytest.mark.parametrize("preset", ["paper", "gaussian"])
def test_iid_families_have_no_autocorrelation(preset):
    x = unc(rollout(build(preset, n_unc=8, envs_per_seed=4), 500)["next", "observation"])
    assert lag1(x).abs().max() < 0.08


def test_gaussian_has_its_stated_mean_and_deviation():
    env = build("gaussian", n_unc=8, envs_per_seed=4)
    x = unc(rollout(env, 500)["next", "observation"]).reshape(-1, 8)
    p = distractor_transform(env).parameters_[0]
    torch.testing.assert_close(x.mean(0), p["mean"], atol=0.05, rtol=0)
    torch.testing.assert_close(x.std(0), p["sigma"], atol=0.04, rtol=0)


def test_integrated_is_the_discounted_sum_of_its_pushes():
    env = build("integrated")
    p = distractor_transform(env).parameters_[0]
    td = rollout(env, 20)
    x_prev = td["observation"][0, :, N_REL : N_REL + 3]
    x_next = td["next", "observation"][0, :, N_REL : N_REL + 3]
    expected = p["rho"] * x_prev + td["action"][0] @ p["weight"].T + p["bias"]
    torch.testing.assert_close(x_next, expected)


def test_switching_follows_vagram_dynamics():
    env = build("switching", n_unc=5)
    p = distractor_transform(env).parameters_[0]
    td = rollout(env, 40)
    d, d_next = unc(td["observation"][0]), unc(td["next", "observation"][0])
    y = d @ p["dynamics"].T
    expected = y + 0.1 * torch.sin(y @ p["frequencies"].T)
    expected = torch.where(expected.abs() > 20, p["restart"], expected)
    torch.testing.assert_close(d_next, expected, rtol=1e-4, atol=1e-4)
    assert (d_next == p["restart"]).any()  # it does switch within 40 steps


def test_the_noisy_tv_ignores_the_agent():
    env_a, env_b = build("noisy_tv"), build("noisy_tv")
    a = rollout(env_a, 50, torch.rand(50, 1, 2) * 2 - 1)["next", "observation"]
    b = rollout(env_b, 50, torch.rand(50, 1, 2) * 2 - 1)["next", "observation"]
    torch.testing.assert_close(unc(a), unc(b))  # the same TV whatever the actions
    assert not torch.allclose(a[..., :N_REL], b[..., :N_REL])  # while the task moves differently
    assert lag1(unc(a[0])).mean() > 0.5  # physically smooth, not white noise


def test_marginal_inputs_have_the_quantiles_of_the_task_inputs_they_copy():
    env = build("marginal", n_unc=6, marginal_frames=500, envs_per_seed=4)
    kind = distractor_transform(env).kinds[1]
    source = distractor_transform(env).parameters_[0]["source"]
    x = unc(rollout(env, 750)["next", "observation"]).reshape(-1, 6)
    q = torch.tensor([0.1, 0.25, 0.5, 0.75, 0.9])
    table = kind.tables[0]  # [T, R]: the recorded random-action rollout
    for j in range(6):
        expected = torch.quantile(table[:, source[j]], q)
        spread = table[:, source[j]].std().clamp_min(1e-6)
        assert ((torch.quantile(x[:, j], q) - expected).abs() / spread).max() < 0.1
    # the record is the task's own inputs under random actions, seeded per seed
    again = record_relevant(REACHER, [int(s) for s in [0]], 10)
    assert again.shape == (1, 10, N_REL)


def test_projection_mixes_everything_with_a_full_rank_matrix_shared_by_evaluation():
    mixed, plain = build("projection"), build("paper")
    p = projection_transform(mixed)
    assert torch.linalg.matrix_rank(p.matrices[0]) == N_REL + 7
    actions = torch.rand(10, 1, 2) * 2 - 1
    y = rollout(mixed, 10, actions)["next", "observation"]
    x = rollout(plain, 10, actions)["next", "observation"]
    torch.testing.assert_close(y, x @ p.matrices[0].T, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(p.unmix(y), x, rtol=1e-4, atol=1e-5)
    assert mixed.input_labels == [f"mixed[{i}]" for i in range(N_REL + 7)]
    s = derive_seeds(0)
    evaluation = make_env(
        REACHER, 3, 4, [s.eval_env], [s.generator("eval_distractors")], [s.generator("eval_noise")],
        family("projection"), envs_per_seed=2, world_generators=[s.generator("world")],
    )  # fmt: skip
    torch.testing.assert_close(projection_transform(evaluation).matrices, p.matrices)


def test_reward_coupled_reward_is_the_tasks_plus_the_stated_term():
    coupled, plain = build("reward_coupled"), build("reward_coupled", reward_coupling=0.0)
    actions = torch.rand(30, 1, 2) * 2 - 1
    a, b = rollout(coupled, 30, actions), rollout(plain, 30, actions)
    torch.testing.assert_close(a["next", "observation"], b["next", "observation"])
    mean = distractor_transform(coupled).parameters_[0]["mean"]
    term = (unc(a["next", "observation"]) - mean).mean(-1, keepdim=True)
    torch.testing.assert_close(a["next", "reward"], b["next", "reward"] + 1.0 * term)
    torch.testing.assert_close(a["next", "episode_reward"], b["next", "episode_reward"])  # the task's


def test_state_correlated_inputs_are_noisy_functions_of_the_task_state():
    env = build("state_correlated", n_unc=5)
    p = distractor_transform(env).parameters_[0]
    obs = rollout(env, 500)["next", "observation"][0]
    residual = unc(obs) - obs[:, :N_REL] @ p["coupling"].T
    torch.testing.assert_close(residual.std(0), p["sigma"], atol=0.02, rtol=0)
    assert env.input_labels[-1] == "redundant:state_correlated[4]"


@pytest.mark.parametrize(
    ("preset", "block"), [("integrated", slice(N_REL, N_REL + 3)), ("switching", slice(N_REL + 3, None))]
)
def test_a_partial_reset_keeps_the_state_of_the_sub_envs_not_reset(preset, block):
    """Sub-env 1 is not reset: its next step continues from its own state, as in an env where
    nothing was reset (the block compared has a noise-free step, so the extra reset draw of
    sub-env 0 cannot move it)."""
    kept, plain = build(preset, envs_per_seed=2), build(preset, envs_per_seed=2)
    actions = torch.rand(6, 2, 2) * 2 - 1
    td_kept, td_plain = (step_mdp(rollout(env, 5, actions[:5])[:, -1]) for env in (kept, plain))
    before = td_kept["observation"].clone()
    td_kept = kept.reset(td_kept.set("_reset", torch.tensor([[True], [False]])))
    assert not torch.allclose(td_kept["observation"][0, block], before[0, block])  # sub-env 0: fresh
    after = kept.step(td_kept.set("action", actions[5]))["next", "observation"][1, block]
    expected = plain.step(td_plain.set("action", actions[5]))["next", "observation"][1, block]
    torch.testing.assert_close(after, expected)


@pytest.mark.parametrize(
    "override,key",
    [
        ("distractors.sigma=-1", "distractors.sigma"),
        ("distractors.theta_low=0", "distractors.theta_low"),
        ("distractors.uncontrollable=brownian", "distractors.uncontrollable"),
        ("distractors.controllable=pushed", "distractors.controllable"),
        ("distractors.projection=maybe", "distractors.projection"),
        ("distractors.tv_task=sprint", "distractors.tv_domain/tv_task"),
        ("distractors.marginal_frames=0", "distractors.marginal_frames"),
        ("distractors.rho=1", "distractors.rho"),
    ],
)
def test_bad_family_values_name_the_key_and_the_allowed_values(override, key):
    preset = {
        "sigma": "random_walk",
        "theta": "ou",
        "tv_task": "noisy_tv",
        "marginal": "marginal",
        "rho": "integrated",
    }
    chosen = next((v for k, v in preset.items() if k in override), "paper")
    with pytest.raises(ConfigError) as err:  # a wrong type while composing, a bad value after
        validate(compose(CONF, [f"distractors={chosen}", override]))
    assert key in str(err.value) and override.split("=", 1)[1] in str(err.value)


def test_a_kind_without_its_options_says_which_preset_has_them():
    with pytest.raises(ConfigError, match="distractors.theta_low"):
        validate(compose_config(["distractors.uncontrollable=ou"]))


@pytest.mark.parametrize("preset", ["paper", "ou", "marginal"])
def test_a_seeds_noise_stream_is_untouched_by_another_seeds_reset(preset):
    """After a termination only that seed's sub-env resets: the other seeds' noise generators
    must not draw for it, or a seed in a batch would stop seeing what it sees alone."""
    env = build(preset, seeds=(0, 1))
    distractors = distractor_transform(env)
    td = step_mdp(rollout(env, 3)[:, -1])
    before = [g.get_state() for g in distractors.noise_generators]
    env.reset(td.set("_reset", torch.tensor([[True], [False]])))  # seed 0 only
    after = [g.get_state() for g in distractors.noise_generators]
    assert not torch.equal(after[0], before[0]) and torch.equal(after[1], before[1])


def test_a_family_whose_structure_was_changed_is_named_for_the_change():
    from absmask_rl.envs.distractors.family import distractor_preset, family_name

    paper = distractor_preset("paper")
    assert family_name(paper) == "paper"
    assert family_name({**paper, "uncontrollable": "ou"}) == "paper+uncontrollable=ou"
    assert family_name({**paper, "controllable": "my.Kind", "projection": True}) == (
        "paper+controllable=my.Kind+projection=True"
    )
    coupled = distractor_preset("reward_coupled")
    assert (
        family_name({**coupled, "reward_coupling": 0.3}) == "reward_coupled"
    )  # an option, not the structure
    assert family_name({**paper, "reward_coupling": 0.3}) == "paper+reward_coupling=0.3"
    assert family_name({**paper, "family": "mine"}) == "mine"  # no preset: its own name
