"""Quiet logs: a real run prints neither MuJoCo's ``settotalmass`` deprecation nor dm_control's
missing-``DISPLAY`` warning, and every other warning still gets through (after
:func:`absmask_rl.envs.configure`, which the entry points call)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import ROOT, SCRIPT_ENV, TINY

HEADLESS = {k: v for k, v in SCRIPT_ENV.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}


@pytest.mark.slow
def test_a_cheetah_run_without_display_prints_neither_warning(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(ROOT / "run.py"), "task=cheetah-run", *TINY, f"hydra.run.dir={tmp_path}"],
        cwd=tmp_path,
        env=HEADLESS,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "settotalmass" not in proc.stderr
    assert "DISPLAY" not in proc.stderr
    assert "settotalmass" not in (tmp_path / "run.log").read_text()


def test_other_absl_and_python_warnings_still_get_through():
    code = (
        "import warnings; from absmask_rl.envs import configure; configure(); "
        "from absl import logging; "
        "logging.warning('another MuJoCo warning'); "
        "logging.warning(\"compiler attribute 'settotalmass' is deprecated and will be removed\"); "
        "warnings.warn('a user warning')"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=HEADLESS, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "another MuJoCo warning" in proc.stderr
    assert "a user warning" in proc.stderr
    assert "settotalmass" not in proc.stderr
