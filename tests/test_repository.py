"""The repository holds sources, not what tools and runs generate."""

from __future__ import annotations

import subprocess

from tests.conftest import ROOT


def test_no_tracked_file_matches_the_ignore_patterns_of_generated_files():
    """``git ls-files -ci --exclude-standard``: tracked files that ``.gitignore`` would ignore
    (a committed ``.coverage``, ``MUJOCO_LOG.TXT``, a byte-compiled file)."""
    tracked_but_ignored = subprocess.run(
        ["git", "ls-files", "--cached", "--ignored", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert not tracked_but_ignored, f"generated files are committed: {tracked_but_ignored}"
