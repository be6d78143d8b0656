"""PPO through the real ``ClipPPOLoss`` and ``GAE``: lr schedule, normalisation, mask routing."""

from __future__ import annotations

import warnings

import pytest
import torch
from torchrl.envs import VecNormV2

from absmask_rl.algos import ppo
from absmask_rl.envs.env import ReturnScaling, distractor_transform, make_env
from absmask_rl.envs.tasks import TaskSpec
from absmask_rl.run.config import agent_builder
from absmask_rl.run.seeding import derive_seeds
from absmask_rl.run.train import build_envs, build_experiment, build_method, run_experiment
from tests.conftest import compose_config

REACHER = TaskSpec("reacher", "hard")
N_REL = 6
TINY_PPO = [
    "algo=ppo",
    "task=reacher-hard",
    "total_frames=400",
    "algo.frames_per_batch=200",
    "algo.num_minibatches=2",
    "algo.epochs=2",
    "eval.interval=200",
    "log_interval=200",
    "logger=none",
]
TRAINED_BY = {  # PPO loss term -> masks it must train
    "critic": {"loss_critic": ["critic"], "loss_objective": []},
    "actor": {"loss_critic": [], "loss_objective": ["actor"]},
    "separate": {"loss_critic": ["critic"], "loss_objective": ["actor"]},
    "shared": {"loss_critic": ["shared"], "loss_objective": ["shared"]},
}


def ppo_env(algo, seed: int = 0, task: TaskSpec = REACHER, **overrides):
    s = derive_seeds(seed)
    options = {**ppo.env_options(algo), **overrides}
    return make_env(
        task, 4, 3, [s.train_env], [s.generator("train_distractors")], [s.generator("train_noise")], **options
    )


def make_agent(mode: str, seeds=(0,), overrides=()):
    """A PPO agent of ``seeds`` as ``run.py`` builds it and a GAE-advantaged rollout ``[K, 64]``
    of each seed's own env and policy."""
    cfg = compose_config([*TINY_PPO, f"mask={mode}", *overrides])
    derived = [derive_seeds(s) for s in seeds]
    env = make_env(
        REACHER,
        4,
        3,
        [s.train_env for s in derived],
        [s.generator("train_distractors") for s in derived],
        [s.generator("train_noise") for s in derived],
        **ppo.env_options(cfg.algo),
    )
    masks = build_method(cfg, len(env.input_labels), derived)
    agent = agent_builder(cfg.algo)(cfg, masks, env, derived)
    with torch.no_grad():
        data = agent.advantage(env.rollout(64, agent.policy))
    return agent, data


def test_lr_anneals_linearly_to_zero_at_the_end_of_the_budget(tmp_path):
    exp = build_experiment(compose_config(TINY_PPO), tmp_path)
    groups = exp.agent.optimizers["adam"].param_groups
    assert all(g["lr"] == pytest.approx(3e-4) for g in groups)
    run_experiment(exp)
    # 2 rollouts x 2 epochs x 2 minibatches = 8 updates, the last at lr = 3e-4 / 8.
    assert exp.agent.scheduler.last_epoch == 8
    assert all(g["lr"] == 0.0 for g in groups)


def test_lr_is_half_way_at_half_the_updates():
    agent, data = make_agent("shared")
    for _ in range(4):
        agent.update(data[:, :32].clone())
    assert all(g["lr"] == pytest.approx(1.5e-4) for g in agent.optimizers["adam"].param_groups)


def test_observation_normalisation_touches_only_the_relevant_inputs():
    cfg = compose_config(TINY_PPO)
    normalised = ppo_env(cfg.algo)
    raw = ppo_env(cfg.algo, relevant_transforms=[])
    torch.manual_seed(3)
    a = normalised.rollout(200)[0]
    torch.manual_seed(3)
    b = raw.rollout(200)[0]
    torch.testing.assert_close(a["action"], b["action"])
    obs_a, obs_b = a["next", "observation"], b["next", "observation"]
    torch.testing.assert_close(obs_a[:, N_REL:], obs_b[:, N_REL:])  # distractors untouched
    assert not torch.allclose(obs_a[:, :N_REL], obs_b[:, :N_REL])
    assert obs_a[:, :N_REL].abs().max() <= 10.0
    # Standardised with the running statistics of every relevant observation seen so far.
    vecnorm = next(t for t in normalised.transform if isinstance(t, VecNormV2))
    loc, scale = vecnorm.loc["observation"][0], vecnorm.scale["observation"][0]  # the one sub-env's
    torch.testing.assert_close(obs_a[-1, :N_REL], ((obs_b[-1, :N_REL] - loc) / scale).clamp(-10, 10))
    seen = torch.cat([b["observation"][:1, :N_REL], obs_b[:, :N_REL]])
    torch.testing.assert_close(loc, seen.mean(0), rtol=1e-3, atol=1e-4)


def test_the_per_sub_env_normaliser_warns_of_nothing():
    """TorchRL calls statistics per entry of a batched env experimental; they are what we use."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ppo_env(compose_config(TINY_PPO).algo).rollout(3)


def test_rewards_are_scaled_but_episode_return_is_the_tasks_own():
    cfg = compose_config(TINY_PPO)
    cheetah = TaskSpec("cheetah", "run")
    scaled, raw = ppo_env(cfg.algo, task=cheetah), ppo_env(cfg.algo, task=cheetah, reward_transforms=[])
    torch.manual_seed(0)
    a = scaled.rollout(300)[0]
    torch.manual_seed(0)
    b = raw.rollout(300)[0]
    torch.testing.assert_close(a["next", "episode_reward"], b["next", "episode_reward"])
    torch.testing.assert_close(a["next", "episode_reward"][-1], b["next", "reward"].sum(0))
    scaling = next(t for t in scaled.transform if isinstance(t, ReturnScaling))
    std = torch.sqrt(scaling.var + scaling.eps).float().reshape(-1)  # the one sub-env's
    torch.testing.assert_close(a["next", "reward"][-1], (b["next", "reward"][-1] / std).clamp(-10, 10))
    assert not torch.allclose(a["next", "reward"], b["next", "reward"])


def test_controllable_distractors_see_the_clipped_action():
    cfg = compose_config(TINY_PPO)
    env = ppo_env(cfg.algo)
    p = distractor_transform(env).parameters_[0]
    td = env.reset()
    td["action"] = torch.tensor([[3.0, -0.25]])
    td = env.step(td)
    x_con = td["next", "observation"][0, N_REL : N_REL + 4]
    torch.testing.assert_close(x_con, p["weight"] @ torch.tensor([1.0, -0.25]) + p["bias"])
    assert td["action"][0, 0] == 3.0  # the agent keeps its sample for the log-probability


@pytest.mark.parametrize("mode", ["none", *TRAINED_BY])
def test_one_update_moves_every_network_and_mask(mode):
    agent, data = make_agent(mode)
    params = [p for g in agent.optimizers["adam"].param_groups for p in g["params"]]
    before = [p.detach().clone() for p in params]
    agent.update(data[:, :32].clone())
    assert all(not torch.equal(a, b) for a, b in zip(before, params, strict=True))
    assert len(params) == 2 * 6 + 1 + len(agent.method.masks)  # 2 MLPs (3 layers) + log-std + masks


@pytest.mark.parametrize("mode", list(TRAINED_BY))
def test_each_ppo_loss_term_reaches_exactly_its_masks(mode):
    agent, data = make_agent(mode)
    batch = data[:, :32].clone()
    losses = agent.loss(batch.clone())
    phis = agent.method.masks
    for term, trained in TRAINED_BY[mode].items():
        grads = torch.autograd.grad(
            losses[term].mean(), [m.phi for m in phis.values()], allow_unused=True, retain_graph=True
        )
        for (name, _), grad in zip(phis.items(), grads, strict=True):
            reaches = grad is not None and grad.abs().sum() > 0
            assert reaches == (name in trained), f"{term} -> mask {name}"
    expected = torch.autograd.grad(
        (losses["loss_objective"] + losses["loss_critic"]).mean(), [m.phi for m in phis.values()]
    )
    agent.max_grad_norm = None  # compare raw gradients (clipping rescales them in place)
    agent.update(batch.clone())
    for mask, grad in zip(phis.values(), expected, strict=True):
        torch.testing.assert_close(mask.phi.grad, grad)


def test_entropy_coefficient_is_zero_not_torchrls_default():
    agent, _ = make_agent("shared")
    losses = agent.loss(_[:, :8].clone())
    assert "loss_entropy" not in losses.keys() or bool((losses["loss_entropy"] == 0).all())


def test_an_input_constant_at_reset_is_normalised_to_finite_values():
    """cartpole-balance starts with the pole upright: an input constant for the first steps, whose
    float32 variance ``E[x^2] - E[x]^2`` TorchRL's ``VecNormV2`` rounds below zero (NaN actions,
    then MuJoCo's ``mjWARN_BADCTRL``); ``RunningNorm`` keeps it at zero."""
    from torchrl.envs.utils import step_mdp

    cfg = compose_config(["algo=ppo", "task=cartpole-balance", "logger=none"])
    seeds = [derive_seeds(0)]
    env, _ = build_envs(cfg, seeds, [s.generator("eval_distractors") for s in seeds])
    agent = agent_builder(cfg.algo)(
        cfg, build_method(cfg, env.observation_spec["observation"].shape[-1], seeds), env, seeds
    )
    td = env.reset()
    for _ in range(50):
        with torch.no_grad():
            td = agent.policy(td)
        assert torch.isfinite(td["observation"]).all() and torch.isfinite(td["action"]).all()
        td = step_mdp(env.step(td))
    env.close()


def test_the_value_clip_is_read_as_a_number_and_saved_as_torchrls_buffer():
    """``if self.clip_value:`` in ``ClipPPOLoss`` reads a float, not the buffer (a host read per
    minibatch), while the loss's state keeps TorchRL's buffer."""
    agent, _ = make_agent("shared")
    assert isinstance(agent.loss.clip_value, float) and agent.loss.clip_value == pytest.approx(0.2)
    assert agent.loss.state_dict()["clip_value"] == torch.tensor(agent.loss.clip_value)
