"""The package as a wheel, not an editable checkout: ``pip install .`` or ``pip install
git+<url>`` must carry the presets (conf/ lies outside the package; pyproject.toml maps it into
the wheel as ``absmask_rl._conf``) and put the commands on the path, and the list of packages
pyproject.toml names must be every package of the checkout. The installed commands run the
quickstart, a sweep, the report and the evaluation from a directory that is not the checkout,
and every command they print works when pasted there."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from setuptools import find_namespace_packages

from tests.conftest import ROOT, SCRIPT_ENV

tomllib = pytest.importorskip("tomllib")

# What the build reads: the project table's readme, the package and the conf/ it maps in.
SOURCES = ("pyproject.toml", "README.md", "absmask_rl", "conf")
PRESET_GROUPS = ("task", "distractors")
MAKE = (
    "import json, gymnasium, absmask_rl; from absmask_rl.envs import tasks; "
    "e = gymnasium.make('absmask_rl:absmask_rl/Distracted-v0', task='cartpole-balance', distractors='ou'); "
    "print(json.dumps({'module': absmask_rl.__file__, 'conf': str(tasks.CONF), "
    "'obs': e.reset(seed=0)[0].tolist()}))"
)


def setuptools_table() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["tool"]["setuptools"]


def test_the_listed_packages_are_the_checkouts_and_conf_is_mapped_in():
    table = setuptools_table()
    found = find_namespace_packages(where=str(ROOT), include=["absmask_rl*"])
    assert sorted(table["packages"]) == sorted([*found, "absmask_rl._conf"])
    assert table["package-dir"] == {"absmask_rl._conf": "conf"}
    data = table["package-data"]["absmask_rl._conf"]
    depth = max(len(p.relative_to(ROOT / "conf").parts) for p in (ROOT / "conf").rglob("*.yaml"))
    assert data == ["/".join(["*"] * n) + ".yaml" for n in range(1, depth + 1)]  # every preset of conf/


@pytest.mark.slow
def test_a_wheel_installed_apart_from_the_checkout_makes_the_gymnasium_env(tmp_path):
    # Built from a copy: an in-tree build would leave build/ and *.egg-info in the checkout.
    source = tmp_path / "source"
    source.mkdir()
    for name in SOURCES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(src, source / name)
    wheels, site, outside = tmp_path / "wheels", tmp_path / "site", tmp_path / "outside"
    outside.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    build = [*pip, "wheel", str(source), "--no-deps", "--no-build-isolation", "-w", str(wheels)]
    subprocess.run(build, check=True, cwd=outside, timeout=300)
    (wheel,) = wheels.glob("absmask_rl-*.whl")

    names = set(zipfile.ZipFile(wheel).namelist())
    for group in PRESET_GROUPS:
        for preset in (ROOT / "conf" / group).glob("*.yaml"):
            assert f"absmask_rl/_conf/{group}/{preset.name}" in names
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "absmask_rl").rglob("*.py")}
    assert modules <= names

    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True, timeout=300)
    # PYTHONPATH is searched before the venv's editable finder, which sits at the end of sys.meta_path.
    env = {**SCRIPT_ENV, "PYTHONPATH": str(site)}
    proc = subprocess.run(
        [sys.executable, "-c", MAKE], cwd=outside, env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(out["module"]) == site / "absmask_rl" / "__init__.py"
    assert Path(out["conf"]) == site / "absmask_rl" / "_conf"

    checkout = gymnasium.make("absmask_rl/Distracted-v0", task="cartpole-balance", distractors="ou")
    expected = checkout.reset(seed=0)[0]
    assert expected.shape == (5 + 40,)
    np.testing.assert_array_equal(np.asarray(out["obs"], dtype=expected.dtype), expected)


QUICK = ["total_frames=600", "algo.learning_starts=300", "eval.interval=300", "eval.episodes=1"]
QUICK += ["eval.max_steps=20", "algo.hidden_sizes=[16,16]"]


def installed_venv(tmp_path: Path) -> dict[str, str]:
    """A fresh venv in ``tmp_path`` with the wheel installed by pip (its commands in ``bin/``) and
    the checkout's dependencies on its path (no network); the environment of a shell in which it
    is activated."""
    wheels, venv = tmp_path / "wheels", tmp_path / "venv"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    source = tmp_path / "source"
    source.mkdir()
    for name in SOURCES:  # built from a copy: an in-tree build would leave build/ in the checkout
        src = ROOT / name
        copy = shutil.copytree if src.is_dir() else shutil.copy2
        copy(
            src, source / name, **({"ignore": shutil.ignore_patterns("__pycache__")} if src.is_dir() else {})
        )
    subprocess.run(
        [*pip, "wheel", str(source), "--no-deps", "--no-build-isolation", "-w", str(wheels)], check=True
    )
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    (wheel,) = wheels.glob("absmask_rl-*.whl")
    subprocess.run(
        [*pip, "--python", str(python), "install", "--no-deps", str(wheel)], check=True, timeout=300
    )
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(site) / "dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    return {**SCRIPT_ENV, "PATH": f"{venv / 'bin'}{os.pathsep}{os.environ['PATH']}", "VIRTUAL_ENV": str(venv)}


def shell(line: str, cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    """``line`` as a user pastes it into a shell in ``cwd``."""
    proc = subprocess.run(line, shell=True, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{line}\n{proc.stderr[-3000:]}"
    return proc


def printed(out: str, prefix: str) -> str:
    (line,) = [x for x in out.splitlines() if x.startswith(prefix)]
    return line.removeprefix(prefix)


@pytest.mark.slow
def test_the_installed_commands_run_report_and_evaluate_where_they_are_run(tmp_path):
    env = installed_venv(tmp_path)
    outside = tmp_path / "work"
    outside.mkdir()
    assert shutil.which("absmask-run", path=env["PATH"]) == str(tmp_path / "venv" / "bin" / "absmask-run")
    module = shell("python -c 'import absmask_rl; print(absmask_rl.__file__)'", outside, env).stdout
    assert module.startswith(str(tmp_path / "venv"))  # the wheel, not the checkout

    run = shell(shlex.join(["absmask-run", "+experiment=quickstart", *QUICK]), outside, env).stdout
    job = Path(outside / printed(run, "done: 1 run(s) in ").split(",")[0])
    assert (job / "summary.json").exists() and (job / "run.log").exists()
    shell(printed(run, "plot them: "), outside, env)  # pasted where it was printed
    assert (job / "report" / "report.md").exists()
    said = shell(f"absmask-evaluate {shlex.quote(str(job.relative_to(outside)))}", outside, env).stdout
    assert "= evaluations.csv" in said, said

    sweep = ["absmask-run", "-m", "+experiment=quickstart", *QUICK, "seed=0,1", "logger=none"]
    out = shell(shlex.join(sweep), outside, env).stdout
    assert printed(out, "done: ").startswith("2 jobs in ") and "(2 completed, 0 failed, 0 diverged)" in out
    assert "2 runs" in shell(printed(out, "plot them: "), outside, env).stdout
