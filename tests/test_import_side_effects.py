"""Importing the package changes nothing in the process: our env and mask are meant to be imported
by other codebases, whose environment variables, logging, warning filters, matplotlib backend and
torch settings are theirs. The entry points (``run.py``, ``evaluate.py``, ``report.py``,
``study.py``) set what they need themselves.

The libraries the package builds on are imported first, so only what our own modules do is seen.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import json, logging, os, pkgutil, importlib, warnings, sys
import torch, torchrl, tensordict, gymnasium, hydra, omegaconf, scipy, numpy
import dm_control.suite, matplotlib, matplotlib.pyplot, scipy.stats, rliable.library, rliable.metrics

def state():
    absl = logging.getLogger("absl")
    return {
        "environ": dict(os.environ),
        "backend": str(dict.__getitem__(matplotlib.rcParams, "backend")),
        "root_handlers": len(logging.root.handlers),
        "root_level": logging.root.level,
        "absl_filters": len(absl.filters),
        "warning_filters": len(warnings.filters),
        "threads": torch.get_num_threads(),
        "dtype": str(torch.get_default_dtype()),
        "deterministic": torch.are_deterministic_algorithms_enabled(),
        "grad": torch.is_grad_enabled(),
    }

before = state()
import absmask_rl
names = []
for m in pkgutil.walk_packages(absmask_rl.__path__, "absmask_rl."):
    importlib.import_module(m.name)
    names.append(m.name)
after = state()
print(json.dumps({"modules": len(names), "before": before, "after": after}))
"""


def test_importing_every_module_leaves_the_process_as_it_was(tmp_path):
    env = {k: v for k, v in __import__("os").environ.items() if k != "MUJOCO_GL"}
    env["DISPLAY"] = ""  # no display: where the package once chose a headless renderer itself
    out = subprocess.run(
        [sys.executable, "-c", PROBE],
        cwd=tmp_path,
        env={**env, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["modules"] > 50
    before, after = result["before"], result["after"]
    changed = {k: (before[k], after[k]) for k in before if before[k] != after[k] and k != "environ"}
    environ = {
        k: (before["environ"].get(k), after["environ"].get(k))
        for k in set(before["environ"]) | set(after["environ"])
        if before["environ"].get(k) != after["environ"].get(k)
    }
    assert not changed and not environ, (changed, environ)
