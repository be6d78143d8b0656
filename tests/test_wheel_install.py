"""The package as a wheel, not an editable checkout: ``pip install .`` or ``pip install
git+<url>`` must carry the task and distractor presets the Gymnasium env reads (conf/ lies
outside the package; pyproject.toml maps it into the wheel as ``absmask_rl._conf``), and the
list of packages pyproject.toml names must be every package of the checkout."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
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
