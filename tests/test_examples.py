"""The worked examples of ``examples/`` (the docs' "Extending" page), run as a researcher runs them:
copied to a directory outside the repository and started from there, with that directory on
``PYTHONPATH`` (``PYTHONPATH=. python ../../run.py ...``, as the docs print it), against the
installed package, with no edit of ``absmask_rl/`` or ``conf/``: a seed batch trains, a copy killed
with SIGKILL after its first checkpoint resumes to the same ``evaluations.csv``, ``evaluate.py
--probe`` and ``report.py`` read the runs; from the same directory without ``PYTHONPATH`` the
example's code is not imported (the tools never import from the current directory). The fast tests
check that each example composes and validates from its own directory (its presets on
``hydra.searchpath``, its module on the import path), that it does not without its module on the
import path, and that it stays short."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from absmask_rl.run.cli import config_errors, unknown_choices
from absmask_rl.run.config import ConfigError, validate
from absmask_rl.run.jobs import load_plugins
from tests.conftest import CONF, ROOT, SCRIPT_ENV, compose_config, run_script
from tests.test_resume import reference_and_killed, rows, seed_dirs

EXAMPLES = {  # example -> (its file, the overrides that choose it, what its run must record)
    "l1_gate": ("l1_gate.py", ["mask=l1_gate"], "alpha/critic/uncontrollable"),
    "sinusoid_distractors": (
        "sinusoids.py",
        ["distractors=sinusoids"],
        "alpha/critic/uncontrollable:sinusoid[0]",
    ),
    "point_mass_task": ("point_mass.py", ["task=point_mass"], "alpha/critic/relevant:observation[0]"),
}
SEARCHPATH = "hydra.searchpath=[file://conf]"
SMALL = [
    "total_frames=1500",
    "algo.learning_starts=500",
    "algo.batch_size=32",
    "algo.hidden_sizes=[64,64]",
    "eval.interval=500",
    "eval.episodes=2",
    "eval.max_steps=100",
    "log_interval=500",
    "logger=none",
    "batch_seeds=2",
]


@pytest.fixture
def fresh_modules():
    """The examples' modules not yet imported, and forgotten again after the test (another test's
    import would otherwise hide whether this one's import path reaches them)."""
    names = [source.removesuffix(".py") for source, _, _ in EXAMPLES.values()]
    for name in names:
        sys.modules.pop(name, None)
    yield
    for name in names:
        sys.modules.pop(name, None)


def copied(example: str, root: Path) -> Path:
    """The example's directory copied under ``root`` (outside the repository)."""
    out = root / example
    shutil.copytree(ROOT / "examples" / example, out)
    assert not out.resolve().is_relative_to(ROOT)
    return out


@pytest.mark.parametrize("example", EXAMPLES)
def test_the_example_is_one_short_file_and_its_yaml(example):
    source, _, _ = EXAMPLES[example]
    lines = (ROOT / "examples" / example / source).read_text().splitlines()
    assert len(lines) <= 80, f"{example}/{source} has {len(lines)} lines"
    assert list((ROOT / "examples" / example / "conf").rglob("*.yaml"))


@pytest.mark.parametrize("example", EXAMPLES)
def test_the_example_composes_and_validates_from_its_directory(tmp_path, example, monkeypatch, fresh_modules):
    _, overrides, _ = EXAMPLES[example]
    here = copied(example, tmp_path)
    monkeypatch.chdir(here)
    monkeypatch.syspath_prepend(str(here))  # PYTHONPATH=. as the docs print it
    argv = [SEARCHPATH, *overrides, "logger=none"]
    assert unknown_choices(argv, CONF) == [] and config_errors(argv, CONF) == []
    cfg = compose_config([f"hydra.searchpath=[file://{here / 'conf'}]", *overrides, "logger=none"])
    load_plugins(cfg.plugins)
    validate(cfg)


@pytest.mark.parametrize("example", EXAMPLES)
def test_the_examples_code_is_not_imported_from_the_current_directory(
    tmp_path, example, monkeypatch, fresh_modules
):
    """Without ``PYTHONPATH=.`` the example's module, though in the current directory, is not
    found: one line naming it."""
    source, overrides, _ = EXAMPLES[example]
    here = copied(example, tmp_path)
    monkeypatch.chdir(here)
    cfg = compose_config([f"hydra.searchpath=[file://{here / 'conf'}]", *overrides, "logger=none"])
    load_plugins(cfg.plugins)
    with pytest.raises(ConfigError, match=f"'{source.removesuffix('.py')}.* cannot be imported"):
        validate(cfg)
    assert source.removesuffix(".py") not in sys.modules


def test_a_preset_missing_from_the_search_path_is_still_one_line(tmp_path):
    errors = unknown_choices([f"hydra.searchpath=[file://{tmp_path}]", "mask=l1_gate"], CONF)
    assert len(errors) == 1 and errors[0].startswith("mask=l1_gate is not a preset")


@pytest.mark.slow
@pytest.mark.parametrize("example", EXAMPLES)
def test_the_example_trains_resumes_evaluates_and_reports_from_outside_the_repository(
    tmp_path, example, monkeypatch
):
    _, overrides, column = EXAMPLES[example]
    here = copied(example, tmp_path)
    # PYTHONPATH=. from the example's directory, for every entry point this test starts
    # (run_script's, and test_resume's start(), which reference_and_killed uses).
    monkeypatch.setitem(SCRIPT_ENV, "PYTHONPATH", str(here))
    args = [SEARCHPATH, *overrides, *SMALL]
    full, cut = reference_and_killed(args, here, 1000)
    proc = run_script("run.py", [*args, "resume=true", f"hydra.run.dir={cut}"], here)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(seed_dirs(cut)) == 2
    for a, b in zip(seed_dirs(full), seed_dirs(cut), strict=True):
        assert [r["frame"] for r in rows(b)] == ["500", "1000", "1500"]
        assert rows(a) == rows(b)
        assert any(c.startswith(column) for c in rows(b)[0])
    probe = run_script("evaluate.py", [str(cut), "--probe", "--episodes", "2"], here)
    assert probe.returncode == 0, probe.stderr[-3000:]
    evaluation = json.loads((seed_dirs(cut)[0] / "evaluate" / "evaluation.json").read_text())
    assert evaluation["sensitivity"] is not None
    (printed,) = [
        x.removeprefix("plot them: ") for x in proc.stdout.splitlines() if x.startswith("plot them: ")
    ]
    assert printed.startswith(f"PYTHONPATH={here} absmask-report "), printed  # the run's PYTHONPATH
    shell = {k: v for k, v in SCRIPT_ENV.items() if k != "PYTHONPATH"}  # a fresh shell: only what it says
    shell["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{shell['PATH']}"
    report = subprocess.run(
        printed, shell=True, cwd=here, env=shell, capture_output=True, text=True, timeout=600
    )
    assert report.returncode == 0, report.stderr[-3000:]
    assert "2 runs, 1 groups, 0 excluded" in report.stdout
    if example == "l1_gate":  # its class's label
        assert "L1-C" in (cut / "report" / "report.md").read_text()
    monkeypatch.delitem(SCRIPT_ENV, "PYTHONPATH")
    for cwd in (here, cut):  # the example's code in the current directory (or none), not on PYTHONPATH
        unreached = run_script("evaluate.py", [str(cut)], cwd)
        assert unreached.returncode == 2 and "cannot be imported" in unreached.stderr, unreached.stderr
        assert "Traceback" not in unreached.stderr


def test_a_gymnasium_module_env_id_is_imported_and_validates(tmp_path, monkeypatch, fresh_modules):
    """Gymnasium's ``module:EnvId``: the module registers the id when imported; a module that
    cannot be imported is one line."""
    here = copied("point_mass_task", tmp_path)
    monkeypatch.chdir(here)
    monkeypatch.syspath_prepend(str(here))  # PYTHONPATH=., as the docs print it
    validate(compose_config(["task=gym", "task.id=point_mass:PointMass-v0", "eval.interval=1000"]))
    with pytest.raises(ConfigError, match="module 'no_such_envs' cannot be imported"):
        validate(compose_config(["task=gym", "task.id=no_such_envs:Env-v0", "eval.interval=1000"]))
