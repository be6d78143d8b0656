"""User code chosen from the config: ``plugins: [...]`` that register a method or a distractor
kind by name, classes named by import path, typed config entries; plugins come from the import
path the environment gives (the installed packages, ``PYTHONPATH``), never from the current
directory or a run's directory (a run directory is data, and may be someone else's). The worked
examples of ``examples/`` are run end to end by :mod:`tests.test_examples`."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from absmask_rl.envs.distractors.family import REGISTERED
from absmask_rl.methods.registry import METHODS
from absmask_rl.run.config import ConfigError, compose, validate
from absmask_rl.run.jobs import PluginError, load_plugins
from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import CONF, ROOT, SCRIPT_ENV, TINY, compose_config, run_without_traceback

PLUGIN = """
    from dataclasses import dataclass
    from typing import ClassVar

    from absmask_rl.envs.distractors.family import register_kind
    from absmask_rl.envs.distractors.kinds import Uniform
    from absmask_rl.methods import Method, MethodConfig, register_method
    from absmask_rl.modules.mask import InputMask
    from absmask_rl.modules.routing import routed


    @dataclass
    class HalfConfig(MethodConfig):
        mode: str = "{name}"
        init: float = 0.0
        algorithms: ClassVar[tuple[str, ...]] = ("sac",)


    class Half(Method):
        Config = HalfConfig

        def __init__(self, config, context):
            super().__init__(config, context)
            self.masks["critic"] = InputMask(context.n_inputs, init=config.init, n_seeds=context.n_seeds)
            self.routed = routed(self.masks["critic"], "critic")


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
    """A plugin module in a fresh directory on the import path (as ``PYTHONPATH=<dir>`` puts it)."""
    module = write_plugin(tmp_path, "half", "flat")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield module
    METHODS.pop("half", None)
    REGISTERED["uncontrollable"].pop("flat", None)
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
    assert load_plugins(cfg.plugins) == [plugin]
    validate(cfg)
    summary = run_experiment(build_experiment(cfg, tmp_path / "run"))[0]
    assert summary["status"] == "completed"
    assert summary["distractors"]["family"] == "paper+uncontrollable=flat"  # never pooled with paper
    header = (tmp_path / "run" / "evaluations.csv").read_text().splitlines()[0]
    assert "alpha/critic/uncontrollable:flat[0]" in header
    alpha = float((tmp_path / "run" / "evaluations.csv").read_text().splitlines()[1].split(",")[7])
    assert alpha > 0.7  # its own init (sigmoid(1) = 0.73), not the paper's 0.5


def test_a_plugin_that_cannot_be_imported_is_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(PluginError, match="plugin 'no_such_plugin' cannot be imported") as e:
        load_plugins(["no_such_plugin"])
    message = str(e.value)
    assert "\n" not in message and "No module named 'no_such_plugin'" in message
    assert "pip install" in message and "PYTHONPATH" in message  # how to make it importable
    assert "never searched" in message and "from the current directory" not in message


EVIL = """
    from pathlib import Path

    Path({marker!r}).write_text("imported")  # what the data's own code would do: anything
"""


def plant(directory: Path, marker: Path, module: str = "evil_plugin") -> str:
    """A module in ``directory`` that, imported, writes ``marker``."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / f"{module}.py").write_text(textwrap.dedent(EVIL.format(marker=str(marker))))
    return module


@pytest.fixture
def evil(tmp_path):
    """A downloaded job directory holding a module that writes a marker file when imported."""
    job, marker = tmp_path / "downloaded_job", tmp_path / "marker"
    module = plant(job, marker)
    yield job, marker, module
    sys.modules.pop(module, None)


def test_a_plugin_in_the_current_directory_is_never_imported(evil, monkeypatch):
    job, marker, module = evil
    monkeypatch.chdir(job)  # a tool started inside the downloaded job directory
    path = list(sys.path)
    with pytest.raises(PluginError, match=f"plugin '{module}' cannot be imported"):
        load_plugins([module])
    assert not marker.exists(), "the current directory's module ran"
    assert module not in sys.modules and sys.path == path  # and nothing was added to the import path


def test_the_same_plugin_is_imported_from_pythonpath(evil, monkeypatch, tmp_path):
    job, marker, module = evil
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(job))  # the user's own choice: PYTHONPATH=<dir>
    assert load_plugins([module]) == [module]
    assert marker.read_text() == "imported"


@pytest.mark.parametrize("value", ["my_pkg", [1], [""]])
def test_plugins_that_are_not_a_list_of_module_names_are_one_line(value):
    with pytest.raises(PluginError, match="is invalid: must be a list of module names"):
        load_plugins(value)


@pytest.mark.slow
def test_run_py_refuses_an_unimportable_plugin_in_one_line_exit_2(tmp_path):
    proc = run_without_traceback(["plugins=[no_such_plugin]", f"hydra.run.dir={tmp_path / 'r'}"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert (
        proc.stderr.strip().splitlines() == [proc.stderr.strip().splitlines()[0]]
        and "plugin 'no_such_plugin' cannot be imported" in proc.stderr
    )


def tool(
    script: str, args: list[str], cwd: Path, pythonpath: Path | None = None
) -> subprocess.CompletedProcess:
    """``evaluate.py`` or ``report.py`` as a user runs it (no ``PYTHONPATH`` unless given)."""
    env = {k: v for k, v in SCRIPT_ENV.items() if k != "PYTHONPATH"}
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run(
        [sys.executable, str(ROOT / script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_a_downloaded_job_directory_does_not_run_its_own_plugin(evil):
    """``evaluate.py`` and ``report.py`` started inside a job directory whose ``config.yaml``
    names a plugin shipped beside it: the plugin is not imported, one line, exit 2."""
    job, marker, module = evil
    cfg = compose_config([*TINY, "algo.hidden_sizes=[16]", "eval.episodes=1", "eval.max_steps=20"])
    run_experiment(build_experiment(cfg, job))
    configs = sorted(job.rglob("config.yaml"))
    assert configs
    for path in configs:  # what someone else's job directory may say
        saved = OmegaConf.load(path)
        saved.plugins = [module]
        OmegaConf.save(saved, path)
    for script, args in [("evaluate.py", ["."]), ("report.py", [".", "--out", str(job.parent / "report")])]:
        proc = tool(script, args, cwd=job)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, proc.stderr[-3000:]
        assert len(lines) == 1 and lines[0].startswith("error: ") and f"plugin '{module}'" in lines[0], lines
        assert "Traceback" not in proc.stderr
        assert not marker.exists(), f"{script} ran the job directory's own {module}.py"
    # The same module, put on the import path by the user (PYTHONPATH), is imported: the test can see it.
    proc = tool("evaluate.py", ["."], cwd=job, pythonpath=job)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert marker.read_text() == "imported"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo.gamma=abc"], r"algo.gamma='abc' is invalid: must be a finite number in \[0, 1\]"),
        (
            ["algo=td3", "algo.target_noise=abc"],
            "algo.target_noise='abc' is invalid: must be a finite number",
        ),
        (["+algo.foo=1"], "algo.foo is not a config key; allowed: name, family, builder"),
        (["algo=ppo", "algo.epochs=2.5"], "algo.epochs=2.5 is invalid: must be an integer >= 1"),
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
        validate(compose(CONF, overrides))  # a wrong type or key while composing, a bad value after


def test_a_plugins_method_chosen_by_mode_alone_takes_only_its_configs_keys(plugin):
    """``plugins=[pkg] mask.mode=half`` from the default config (``mask=critic``): the method's
    Config decides its keys, not the default preset's (whose ``temperature`` it lacks)."""
    from absmask_rl.run.cli import method_choice, pre_checks

    argv = [f"plugins=[{plugin}]", "mask.mode=half", "distractors.uncontrollable=flat"]
    chosen = method_choice(argv, CONF)
    assert chosen == [f"plugins=[{plugin}]", "mask=none", "mask.mode=half", "distractors.uncontrollable=flat"]
    assert pre_checks(chosen, CONF) == []
    assert "temperature" in pre_checks([f"plugins=[{plugin}]", "mask=critic", "mask.mode=half"], CONF)[0]


def test_a_built_in_mode_alone_is_its_preset():
    from absmask_rl.run.cli import method_choice

    assert method_choice(["mask.mode=group_lasso", "seed=1"], CONF) == ["mask=group_lasso", "seed=1"]
    assert method_choice(["-m", "mask.mode=critic,actor"], CONF) == ["-m", "mask=critic,actor"]
    assert method_choice(["mask=stg", "mask.mode=stg"], CONF) == ["mask=stg", "mask.mode=stg"]  # chosen


def test_a_plugin_algorithms_schema_types_its_entry():
    """``register_algorithm(name, build, schema)``: an ``algo`` entry that its preset did not
    type is checked against the schema, a wrong type in one line as for the built-ins."""
    from absmask_rl.run.config import AGENTS, SCHEMAS, SACConfig, register_algorithm

    register_algorithm("my_sac", AGENTS.get("sac"), schema=SACConfig)
    try:
        cfg = compose_config(["mask=none"])  # the built-in methods name the algorithms they support
        entry = {**OmegaConf.to_container(cfg.algo, resolve=True), "name": "my_sac"}
        cfg.algo = OmegaConf.create(entry)  # as a preset without defaults: [/schema_sac@_here_]
        validate(cfg)
        cfg.algo.batch_size = "abc"
        with pytest.raises(ConfigError, match=r"^algo.batch_size='abc' is invalid: must be an integer >= 1$"):
            validate(cfg)
    finally:
        AGENTS.pop("my_sac", None)
        SCHEMAS.pop("my_sac", None)
