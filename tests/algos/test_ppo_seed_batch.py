"""A PPO seed batch is K independent experiments: each seed's rollout noise, normalisation
statistics, advantages, minibatches, gradients and clipping are its own (real ClipPPOLoss, GAE,
VecNorm and dm_control physics)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import VecNormV2

from absmask_rl.algos import ppo
from absmask_rl.envs.env import ReturnScaling, copy_normalization, make_env
from absmask_rl.envs.tasks import TaskSpec
from absmask_rl.run.seeding import derive_seeds
from tests.algos.test_ppo import TINY_PPO, make_agent
from tests.algos.test_seed_batch import flat_state
from tests.conftest import compose_config

MODES = ["shared", "none", "actor", "critic", "separate"]
CHEETAH = TaskSpec("cheetah", "run")


def one_epoch(agent, rollout) -> tuple[list, list]:
    """One pass over ``rollout`` in the agent's minibatches; returns them and their metrics."""
    minibatches = list(agent.minibatches.epoch(rollout))
    return minibatches, [agent.update(minibatch) for minibatch in minibatches]


def test_a_ppo_seed_in_a_batch_starts_collects_and_updates_as_it_would_alone():
    fast = ("algo.lr=0.01",)  # large steps: later minibatches' ratios leave the clip range
    batched, data = make_agent("shared", seeds=(4, 5, 6), overrides=fast)
    alone, alone_data = make_agent("shared", seeds=(5,), overrides=fast)
    start_batched, start_alone = flat_state(batched, 1), flat_state(alone, 0)
    assert start_batched.keys() == start_alone.keys()
    for key, value in start_alone.items():  # weights, log-std, masks, minibatch stream: bit-identical
        assert torch.equal(start_batched[key], value), key
    # The same 64 steps: its env, its sampling noise, its normalisation statistics, its advantages.
    for key in ("action", "action_log_prob", "advantage", ("next", "observation"), ("next", "reward")):
        torch.testing.assert_close(data[1][key], alone_data[0][key], msg=str(key))
    metrics = {"batched": [], "alone": []}
    for _ in range(3):
        batched_minibatches, batched_metrics = one_epoch(batched, data)
        alone_minibatches, alone_metrics = one_epoch(alone, alone_data)
        for b, a in zip(batched_minibatches, alone_minibatches, strict=True):  # its own permutation
            torch.testing.assert_close(b[1]["observation"], a[0]["observation"])
        metrics["batched"] += [m[1] for m in batched_metrics]
        metrics["alone"] += [m[0] for m in alone_metrics]
    for b, a in zip(metrics["batched"], metrics["alone"], strict=True):  # its own losses, clip fraction
        for key in a.keys():
            torch.testing.assert_close(b[key], a[key], rtol=1e-4, atol=1e-6, msg=key)
    assert any(m["clip_fraction"] > 0 for m in metrics["alone"])
    after_batched, after_alone = flat_state(batched, 1), flat_state(alone, 0)
    moved = [k for k in start_alone if not torch.equal(after_alone[k], start_alone[k])]
    assert any("actor_network_params" in k for k in moved)
    assert any("critic_network_params" in k for k in moved)
    assert any(k.endswith("log_std") for k in moved)
    for key, value in after_alone.items():
        torch.testing.assert_close(after_batched[key], value, rtol=1e-5, atol=1e-6, msg=key)


@pytest.mark.parametrize("mode", MODES)
def test_perturbing_one_seeds_rollout_leaves_the_other_seeds_untouched(mode):
    """Seed 0's rewards x1000 and observations redrawn: its advantages, their standardisation and
    its gradients (clipped) change, seed 1's state stays bit for bit what it was."""
    plain, data = make_agent(mode, seeds=(0, 1))
    perturbed, _ = make_agent(mode, seeds=(0, 1))
    bad = data.clone()
    bad["next", "reward"][0] *= 1000.0
    bad["observation"][0] = torch.randn_like(bad["observation"][0])
    with torch.no_grad():
        bad = perturbed.advantage(bad)
    assert torch.equal(bad["advantage"][1], data["advantage"][1])
    for _ in range(2):
        one_epoch(plain, data.clone())
        one_epoch(perturbed, bad.clone())
    a, b = flat_state(plain, 1), flat_state(perturbed, 1)
    for key in a:
        assert torch.equal(a[key], b[key]), f"seed 1: {key} changed"
    a, b = flat_state(plain, 0), flat_state(perturbed, 0)
    assert not all(torch.equal(a[key], b[key]) for key in a)


def test_each_seed_normalises_by_its_own_statistics_in_training_and_evaluation():
    cfg = compose_config(TINY_PPO)

    def env(seeds, evaluation=False, per_seed=1):
        s = [derive_seeds(x) for x in seeds]
        return make_env(
            CHEETAH,
            2,
            2,
            [x.eval_env if evaluation else x.train_env for x in s],
            [x.generator("train_distractors") for x in s],
            [x.generator("train_noise") for x in s],
            envs_per_seed=per_seed,
            **ppo.env_options(cfg.algo, evaluation=evaluation),
        )

    def policy(rows: slice):
        """Seed 8's actions from one stream whatever runs beside it; seed 3's from another."""
        ours, theirs = torch.Generator().manual_seed(0), torch.Generator().manual_seed(1)

        def act(td):
            a = torch.rand(2, 6, generator=ours) * 2 - 1
            a[0] = torch.rand(6, generator=theirs) * 2 - 1
            return td.set("action", a[rows])

        return act

    batch, alone = env((3, 8)), env((8,))
    b = batch.rollout(50, policy(slice(0, 2)))
    a = alone.rollout(50, policy(slice(1, 2)))
    torch.testing.assert_close(b[1]["next", "observation"], a[0]["next", "observation"])
    torch.testing.assert_close(b[1]["next", "reward"], a[0]["next", "reward"])
    vn_b, vn_a = (next(t for t in e.transform if isinstance(t, VecNormV2)) for e in (batch, alone))
    torch.testing.assert_close(vn_b.loc["observation"][1], vn_a.loc["observation"][0])
    assert not torch.allclose(vn_b.loc["observation"][0], vn_b.loc["observation"][1])
    rs_b, rs_a = (next(t for t in e.transform if isinstance(t, ReturnScaling)) for e in (batch, alone))
    torch.testing.assert_close(rs_b.var[1], rs_a.var[0])
    evaluation = env((3, 8), evaluation=True, per_seed=3)
    evaluation.reset()
    copy_normalization(batch, evaluation)
    vn_e = next(t for t in evaluation.transform if isinstance(t, VecNormV2))
    for k in range(2):
        for m in range(3):
            torch.testing.assert_close(vn_e.loc["observation"][3 * k + m], vn_b.loc["observation"][k])
    assert vn_e.frozen
