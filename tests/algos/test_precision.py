"""``precision=bf16``: every network's products and activations in bf16, each weight cast once per
loss block, float32 master weights trained through the casts."""

from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf
from torch.utils._python_dispatch import TorchDispatchMode

from absmask_rl import compat
from absmask_rl.algos.agent import FAST_BF16, bf16_slowdown, fast_bf16, resolve_precision, slow_bf16_warning
from absmask_rl.run.train import train
from tests.algos.agents import make_agent
from tests.conftest import TINY, compose_config

aten = torch.ops.aten
BF16 = ("precision=bf16",)


class OpRecorder(TorchDispatchMode):
    """The output dtypes of every ``relu`` and the input shapes of every fp32 -> bf16 cast."""

    def __init__(self) -> None:
        super().__init__()
        self.relus: list[torch.dtype] = []
        self.casts: list[tuple[int, ...]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        if func in (aten.relu.default, aten.relu_.default):
            self.relus.append(out.dtype)
        if func is aten._to_copy.default and args[0].dtype == torch.float32 and out.dtype == torch.bfloat16:
            self.casts.append(tuple(args[0].shape))
        return out


def recorded_update(algo: str, overrides=BF16, updates: int = 1) -> tuple[OpRecorder, object]:
    agent, _, batch = make_agent(algo, "critic", seeds=(0, 1), overrides=overrides)
    recorder = OpRecorder()
    with recorder:
        for _ in range(updates):
            agent.update(batch.clone())
    return recorder, agent


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_bf16_activations_in_every_network(algo):
    """The Q ensemble runs vmapped, where autocast alone left its activations in float32."""
    recorder, _ = recorded_update(algo, updates=2)
    assert recorder.relus and set(recorder.relus) == {torch.bfloat16}
    fp32, _ = recorded_update(algo, overrides=(), updates=2)
    assert set(fp32.relus) == {torch.float32} and not fp32.casts


def test_each_weight_cast_once_per_block():
    """One SAC update reads the Q ensemble's hidden weight ``[2, K, 32, 32]`` as the trained and
    the target copy: two casts (autocast alone: three, the fixed critic's too), and its hidden
    activations ``[2, K, 64, 32]`` are never cast (autocast alone: ten casts, one per layer input)."""
    recorder, agent = recorded_update("sac")
    weight = agent.loss.qvalue_network_params["module", "1", "module", "layers", "1", "weight"]
    activation = (*weight.shape[:2], 64, weight.shape[-1])
    assert recorder.casts.count(tuple(weight.shape)) == 2
    assert recorder.casts.count(activation) == 0


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_master_weights_stay_fp32_and_learn(algo):
    agent, _, batch = make_agent(algo, "critic", seeds=(0, 1), overrides=BF16)
    loss = agent.loss
    before = {k: v.detach().clone() for k, v in loss.qvalue_network_params.items(True, True)}
    for _ in range(2):
        agent.update(batch.clone())
    after = dict(loss.qvalue_network_params.items(True, True))
    assert all(isinstance(v, torch.nn.Parameter) and v.dtype == torch.float32 for v in after.values())
    assert all(not torch.equal(before[k], after[k]) for k in before)
    assert "qvalue_network_params" not in loss.__dict__  # the lent copy is gone
    detached = next(iter(loss._cached_detached_qvalue_params.values(True, True))) if algo == "sac" else None
    assert detached is None or detached.dtype == torch.float32


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_bf16_losses_close_to_fp32(algo):
    """Same agent, same batch: bf16's losses are fp32's within bf16's rounding."""
    results = {}
    for name, overrides in (("fp32", ()), ("bf16", BF16)):
        agent, _, batch = make_agent(algo, "critic", seeds=(0, 1), overrides=overrides)
        results[name] = agent.update(batch.clone())
    for key in results["fp32"].keys():
        torch.testing.assert_close(results["bf16"][key], results["fp32"][key], rtol=0.05, atol=0.05)


@pytest.mark.slow
def test_auto_is_resolved_before_the_run_and_saved(tmp_path):
    """``precision=auto`` becomes bf16 or fp32 before the config is compared or saved, so a run's
    ``config.yaml`` says what it trained in (on this CPU: bf16 where its bf16 products are fast,
    :func:`fast_bf16`, else fp32)."""
    expected = "bf16" if fast_bf16("cpu") else "fp32"
    assert resolve_precision("auto", "cpu") == expected
    assert resolve_precision("fp32", "cpu") == "fp32" and resolve_precision("bf16", "cpu") == "bf16"
    overrides = [*TINY, "task=reacher-hard", "precision=auto", "total_frames=450"]
    train(compose_config(overrides), tmp_path)
    assert OmegaConf.load(tmp_path / "config.yaml").precision == expected
    train(
        compose_config([*TINY, "task=reacher-hard", "precision=auto", "total_frames=450", "resume=true"]),
        tmp_path,
    )


def test_a_cpu_has_fast_bf16_with_amx_or_a_bf16_product_in_at_most_half_fp32s_time():
    """Measured on this CPU (the margin either side of the threshold was 2x or more on the CPUs
    measured: 0.15-0.26 with AMX or AVX512-BF16, ~90 where bf16 is emulated)."""
    measured = bf16_slowdown(256)
    assert math.isfinite(measured) and measured > 0
    assert fast_bf16("cpu") == (compat.amx_tile_supported() or measured <= FAST_BF16)


def test_bf16_where_it_is_slow_gets_one_warning_with_the_factor_and_the_advice():
    """On this CPU: a warning iff it has no AMX, naming torch's CPU capability, a measured factor
    and ``precision=auto``; fp32 never warns."""
    assert slow_bf16_warning("fp32", "cpu") is None
    warning = slow_bf16_warning("bf16", "cpu")
    if fast_bf16("cpu"):
        assert warning is None
        return
    assert torch.backends.cpu.get_cpu_capability() in warning and "precision=auto" in warning
    factor = float(warning.split(" took ")[1].split("x the time")[0])
    # the measured ratio, whatever it is on this CPU (above FAST_BF16: no fast bf16 units)
    assert math.isfinite(factor) and factor > 0


@pytest.mark.slow
def test_a_bf16_run_where_bf16_is_slow_warns_at_start(tmp_path, caplog):
    overrides = [*TINY, "task=reacher-hard", "precision=bf16", "total_frames=450", "algo.learning_starts=440"]
    with caplog.at_level("WARNING"):
        train(compose_config(overrides), tmp_path)
    warnings = [r.getMessage() for r in caplog.records if "precision=bf16 on" in r.getMessage()]
    assert len(warnings) == (0 if fast_bf16("cpu") else 1)
