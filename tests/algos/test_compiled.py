"""``compile=true``: the seed-batched networks run through ``torch.compile`` and train as the eager
ones do (real SACLoss, TD3Loss and ClipPPOLoss; inductor's CPU kernels, so slow-tier)."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.modules.networks import SeedBatchedMLP, compile_counts, compile_networks, run_layers
from absmask_rl.run.train import train
from tests.algos.agents import make_agent
from tests.algos.test_seed_batch import flat_state
from tests.conftest import TINY, compose_config

pytestmark = pytest.mark.slow


def networks(*roots: torch.nn.Module) -> list[SeedBatchedMLP]:
    """The agent's MLPs: the actor's, the Q ensemble's (TorchRL's loss keeps it outside its module
    registry), a masker's."""
    tops = [*roots, *(v for r in roots for v in vars(r).values() if isinstance(v, torch.nn.Module))]
    return list({id(m): m for top in tops for m in top.modules() if isinstance(m, SeedBatchedMLP)}.values())


@pytest.mark.parametrize(
    ("algo", "mode", "n_mlps"), [("sac", "critic", 2), ("td3", "separate", 2), ("sac", "madi", 3)]
)
def test_compiled_networks_train_as_the_eager_ones(algo, mode, n_mlps):
    eager, _, batch = make_agent(algo, mode, seeds=(0, 1))
    compiled, masks, _ = make_agent(algo, mode, seeds=(0, 1))
    assert compile_networks([*vars(compiled).values(), *masks.masks.values()]) == n_mlps
    mlps = networks(compiled.loss, compiled.policy, *masks.masks.values())
    assert len(mlps) == n_mlps and all(mlp.layers_fn is not run_layers for mlp in mlps)
    graphs = compile_counts()["graphs"]
    for _ in range(6):  # the same seeds: the same per-seed noise
        mine = compiled.update(batch.clone())
        theirs = eager.update(batch.clone())
        for key in theirs.keys():
            torch.testing.assert_close(mine[key], theirs[key], rtol=1e-4, atol=1e-5)
    for k in range(2):
        expected = flat_state(eager, k)
        for key, value in flat_state(compiled, k).items():
            torch.testing.assert_close(value, expected[key], rtol=1e-4, atol=1e-5, msg=key)
    assert compile_counts()["graphs"] > graphs  # the updates ran compiled graphs
    assert compile_counts()["graph_breaks"] == 0


def test_a_compiled_run_trains_evaluates_and_logs_its_graphs_once(tmp_path, caplog):
    overrides = [*TINY, "task=reacher-hard", "algo.hidden_sizes=[32,32]", "batch_seeds=2", "compile=true"]
    with caplog.at_level("INFO"):
        summaries = train(compose_config(overrides), tmp_path)
    assert [s["status"] for s in summaries] == ["completed", "completed"]
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("torch.compile:")]
    assert len(lines) == 1 and "0 graph breaks" in lines[0]
    assert int(lines[0].split()[1]) > 0  # graphs compiled
