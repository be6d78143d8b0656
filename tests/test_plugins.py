"""User code chosen from the config: ``plugins: [...]`` that register a method or a distractor
kind by name, classes named by import path, typed config entries. The worked examples of
``examples/`` are run end to end by :mod:`tests.test_examples`."""

from __future__ import annotations

import sys
import textwrap

import pytest
import torch

from absmask_rl.envs.distractor_kinds import UNCONTROLLABLE
from absmask_rl.methods.registry import METHODS
from absmask_rl.run.config import ConfigError, validate
from absmask_rl.run.plugins import PluginError, load
from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config, run_without_traceback

PLUGIN = """
    from dataclasses import dataclass

    from absmask_rl.envs.distractor_kinds import Uniform, register_kind
    from absmask_rl.methods import Method, MethodConfig, register_method
    from absmask_rl.methods.base import routed_views
    from absmask_rl.modules.mask import InputMask


    @dataclass
    class HalfConfig(MethodConfig):
        mode: str = "{name}"
        init: float = 0.0


    class Half(Method):
        name = "{name}"
        Config = HalfConfig
        algorithms = ("sac",)

        def __init__(self, config, context):
            super().__init__(config, context)
            gates = InputMask(context.n_inputs, init=config.init, n_seeds=context.n_seeds)
            self.masks = {{"critic": gates}}
            self.trained_by = {{"critic": ["critic"]}}
            self.actor_view, self.critic_view = routed_views(self.masks, self.trained_by, "critic", "critic")


    register_method("{name}", Half)


    @register_kind
    class Flat(Uniform):
        name, label_prefix = "{kind}", None
"""


def write_plugin(directory, name: str, kind: str) -> str:
    module = f"plugin_{name}"
    (directory / f"{module}.py").write_text(textwrap.dedent(PLUGIN.format(name=name, kind=kind)))
    return module


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """A plugin module in a fresh directory, the current one (as a user's would be)."""
    monkeypatch.chdir(tmp_path)
    module = write_plugin(tmp_path, "half", "flat")
    yield module
    METHODS.pop("half", None)
    UNCONTROLLABLE.pop("flat", None)
    sys.modules.pop(module, None)


def test_a_plugin_registers_a_method_and_a_kind_that_train(plugin, tmp_path):
    cfg = compose_config(
        [
            f"plugins=[{plugin}]",
            "mask=none",
            "mask.mode=half",
            "+mask.init=1.0",
            "distractors.uncontrollable=flat",
        ]
        + ["total_frames=300", "algo.learning_starts=200", "algo.batch_size=16", "eval.interval=300"]
        + ["eval.episodes=1", "eval.max_steps=20", "logger=none", "algo.hidden_sizes=[16]"]
    )
    with pytest.raises(ConfigError, match="distractors.uncontrollable='flat' is not a kind"):
        validate(cfg)  # not registered until the plugin is imported
    assert load(cfg.plugins) == [plugin]
    validate(cfg)
    summary = run_experiment(build_experiment(cfg, tmp_path / "run"))[0]
    assert summary["status"] == "completed"
    header = (tmp_path / "run" / "evaluations.csv").read_text().splitlines()[0]
    assert "alpha/critic/uncontrollable:flat[0]" in header
    alpha = float((tmp_path / "run" / "evaluations.csv").read_text().splitlines()[1].split(",")[7])
    assert alpha > 0.7  # its own init (sigmoid(1) = 0.73), not the paper's 0.5


def test_a_plugin_that_cannot_be_imported_is_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(PluginError, match="plugin 'no_such_plugin' cannot be imported"):
        load(["no_such_plugin"])


@pytest.mark.parametrize("value", ["my_pkg", [1], [""]])
def test_plugins_that_are_not_a_list_of_module_names_are_one_line(value):
    with pytest.raises(PluginError, match="is invalid: must be a list of module names"):
        load(value)


@pytest.mark.slow
def test_run_py_refuses_an_unimportable_plugin_in_one_line_exit_2(tmp_path):
    proc = run_without_traceback(["plugins=[no_such_plugin]", f"hydra.run.dir={tmp_path / 'r'}"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert (
        proc.stderr.strip().splitlines() == [proc.stderr.strip().splitlines()[0]]
        and "plugin 'no_such_plugin' cannot be imported" in proc.stderr
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo.gamma=abc"], "algo.gamma='abc' is invalid: must be a number"),
        (["algo=td3", "algo.target_noise=abc"], "algo.target_noise='abc' is invalid: must be a number"),
        (["+algo.foo=1"], "algo.foo is not a key of algo=sac"),
        (["algo=ppo", "algo.epochs=2.5"], "algo.epochs=2.5 is invalid: must be an integer"),
        (["distractors.bias_low=abc"], "distractors.bias_low='abc' is invalid: must be a finite number"),
        (["mask.temperature=abc"], "mask.temperature='abc' is invalid: must be a number"),
        (["+mask.lambda=0.1"], r"mask.lambda is not a key of mask=critic \(did you mean mask.lam\?\)"),
        (["mask=none", "aux=dbc", "aux.latent_dim=1.5"], "aux.latent_dim=1.5 is invalid: must be an integer"),
        (["mask._target_=no_such_module.Gate"], "mask._target_='no_such_module.Gate' cannot be imported"),
        (["distractors.uncontrollable=no_such.Kind"], "distractors.uncontrollable='no_such.Kind' cannot be"),
    ],
)
def test_a_wrong_type_or_key_is_one_line_before_any_rule_compares_values(overrides, message):
    overrides = [f"+{o}" if o.startswith("mask._target_") else o for o in overrides]
    with pytest.raises(ConfigError, match=message):
        validate(compose_config(overrides))


def test_old_run_directories_read_mask_lambda_as_mask_lam(tmp_path):
    from omegaconf import OmegaConf

    from absmask_rl.run.config import load_saved_config

    cfg = compose_config(["mask=stg"])
    container = OmegaConf.to_container(cfg, resolve=True)
    container["mask"]["lambda"] = container["mask"].pop("lam")
    OmegaConf.save(OmegaConf.create(container), tmp_path / "config.yaml")
    loaded = load_saved_config(tmp_path / "config.yaml")
    assert loaded.mask.lam == cfg.mask.lam and "lambda" not in loaded.mask
    assert torch.is_tensor(torch.zeros(1))
