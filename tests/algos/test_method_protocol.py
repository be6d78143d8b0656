"""The method protocol's shape: at most 12 public members of :class:`Method` beyond
``nn.Module``'s, and a method that overrides a hook its algorithm does not call refused when the
run is built, in one line naming the method, the hook and the algorithm."""

from __future__ import annotations

import pytest
from torch import nn

from absmask_rl.algos.ppo import PPOAgent
from absmask_rl.algos.sac import SACAgent
from absmask_rl.methods.base import HOOKS, Method, MethodContext, refuse_unheard


def test_method_has_at_most_twelve_public_members_of_its_own():
    method = Method(context=MethodContext(n_inputs=3, n_seeds=1))
    own = {n for n in dir(method) if not n.startswith("_")} - set(dir(nn.Module()))
    assert own == {"Config", "name", "config", "context", "masks", "routed"} | {
        "reads",
        "param_groups",
        "loss_terms",
        "scores",
        "on",
        "inside",
    }


class Recorder(Method):
    def on_before_actor(self, batch) -> None:
        """A phase PPO's update has no place for."""


def test_a_hook_the_algorithm_never_calls_is_refused_in_one_line():
    method = Recorder(context=MethodContext(n_inputs=3, n_seeds=1))
    refuse_unheard(method, SACAgent, "sac")  # SAC calls every hook
    with pytest.raises(ValueError) as e:
        refuse_unheard(method, PPOAgent, "ppo")
    message = str(e.value)
    assert "\n" not in message
    assert "mask='none'" in message and "Recorder overrides on_before_actor" in message
    assert "algo=ppo" in message and "PPOAgent never calls" in message


def test_every_agent_declares_only_hooks_of_the_protocol():
    assert SACAgent.HOOKS == set(HOOKS) and PPOAgent.HOOKS < set(HOOKS)


RECORDER = '''
from absmask_rl.methods import Method


class Recorder(Method):
    def on_before_actor(self, batch):
        """A phase PPO's update has no place for."""
'''


@pytest.mark.slow
def test_run_py_refuses_the_unheard_hook_in_one_line_before_any_step(tmp_path, monkeypatch):
    from tests.conftest import SCRIPT_ENV, run_without_traceback

    (tmp_path / "recorder.py").write_text(RECORDER)
    monkeypatch.setitem(SCRIPT_ENV, "PYTHONPATH", str(tmp_path))
    job = tmp_path / "job"
    ppo = ["total_frames=500", "algo.frames_per_batch=250", "algo.num_minibatches=2", "eval.max_steps=50"]
    args = ["algo=ppo", "mask=none", "+mask._target_=recorder.Recorder", "logger=none", *ppo]
    result = run_without_traceback([*args, f"hydra.run.dir={job}"], tmp_path)
    assert result.returncode == 2, result.stderr[-2000:]
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Recorder overrides on_before_actor" in errors[0], result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    assert not (job / "evaluations.csv").exists() and not (job / "job_state.pt").exists()
