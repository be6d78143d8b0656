"""No read of the agent's tensors between log rows (issue 51): on CUDA each ``.item()``,
``.tolist()``, ``bool()``, ... of a device tensor is a sync that stalls the update stream. A
short real training per algorithm counts every such read made inside an update or the monitor's
bookkeeping of the updates; log rows and evaluations may read (``bench/bench_syncs.py`` prints the
same counts by call site, with the reads of host data beside them)."""

from __future__ import annotations

import functools

import pytest
import torch

from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config

READS = ("item", "tolist", "cpu", "numpy", "__bool__", "__float__", "__int__")
ALGOS = {
    "sac": ["algo=sac", "algo.learning_starts=100", "algo.batch_size=32"],
    "td3": ["algo=td3", "algo.learning_starts=100", "algo.batch_size=32"],
    "ppo": ["algo=ppo", "algo.frames_per_batch=100", "algo.num_minibatches=2", "algo.epochs=2"],
}


@pytest.mark.parametrize("algo", list(ALGOS))
def test_no_read_of_the_agents_tensors_between_log_rows(tmp_path, algo, monkeypatch):
    overrides = [
        *ALGOS[algo],
        "task=cheetah-run",
        "algo.hidden_sizes=[32,32]",
        "total_frames=300",
        "log_interval=150",
        "eval.interval=300",
        "eval.episodes=1",
        "eval.max_steps=20",
        "eval.probe=false",
        "logger=none",
    ]
    exp = build_experiment(compose_config(overrides), tmp_path)
    regions: list[str] = []
    reads: list[str] = []

    def marked(fn, region):
        @functools.wraps(fn)
        def call(*args, **kwargs):
            regions.append(region)
            try:
                return fn(*args, **kwargs)
            finally:
                regions.pop()

        return call

    update, updates = exp.agent.update, []

    def counted(batch):
        updates.append(1)
        return update(batch)

    exp.agent.update = marked(counted, "device")
    for name, region in {"add_update": "device", "log": "row", "evaluate": "row"}.items():
        setattr(exp.monitor, name, marked(getattr(exp.monitor, name), region))
    for name in READS:
        original = getattr(torch.Tensor, name)

        def counting(self, *args, _original=original, _name=name, **kwargs):
            if regions and "row" not in regions:
                reads.append(_name)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(torch.Tensor, name, counting)
    run_experiment(exp)
    assert len(updates) >= 12  # the updates ran, and were watched
    assert reads == []
