"""The examples that use the project's parts in other agents (docs' "Using the parts elsewhere"):
TorchRL's SAC with the ``Distractors`` transform, a single-file SAC and Stable-Baselines3's SAC
on ``absmask_rl/Distracted-v0``, each run as a user runs it (a subprocess, real physics). The
fast tests check that each is one short file with a working ``--help``, that a bad ``--task`` or
``--distractors`` is one error line, and that two frames run on a machine without a display with no
GLFW warning and no SB3 folder left in the temporary directory; the slow ones train each for 2000 frames,
and the single-file SAC's critic-trained gates to an AUROC above chance."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from tests.conftest import ROOT, SCRIPT_ENV, run_script

EXAMPLES = {  # file -> most lines; what it needs beyond the project's dependencies
    "torchrl_transform.py": (170, None),
    "sac_single_file.py": (300, None),
    "sb3_sac.py": (170, "stable_baselines3"),
}
COMMON = ["--task", "--distractors", "--seed", "--total-frames"]
RETURN = re.compile(r"episodic_return=(-?[\d.]+)|episode return\s+(-?[\d.]+)")
GATES = re.compile(r"gates\[(\w+)\]: relevant ([\d.]+), distractors ([\d.]+), auroc ([\d.]+)")
# The AUROC budget: cartpole-balance with the paper's 20 + 20 distractors, 4000 frames (1000 random,
# then 3000 SAC updates), about 1.5 min on 2 shared vCPUs. Measured, seeds 0-4: 0.900, 0.905, 1.000,
# 0.900, 1.000 (0.5: gates that know nothing; all start at 0.5, a tie); the bound leaves 0.2.
AUROC_ARGS = ["--task", "cartpole-balance", "--mask", "critic", "--total-frames", "4000", "--seed", "1"]
AUROC_MEASURED = (0.900, 0.905, 1.000, 0.900, 1.000)
AUROC_BOUND = 0.7


# A machine without a display on which nobody set MUJOCO_GL (the suite's conftest sets it).
HEADLESS = {k: v for k, v in SCRIPT_ENV.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}


def needs(module: str | None) -> None:
    if module is not None:
        pytest.importorskip(module, reason=f"{module} is not installed (pip install -e .[sb3])")


def returns_of(out: str) -> list[float]:
    return [float(a or b) for a, b in RETURN.findall(out)]


def ran(example: str, args: list[str], tmp_path, timeout: int = 600) -> str:
    done = run_script(f"examples/{example}", args, tmp_path, timeout=timeout)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


@pytest.mark.parametrize("example", EXAMPLES)
def test_the_example_is_one_short_file(example):
    most, _ = EXAMPLES[example]
    lines = (ROOT / "examples" / example).read_text().splitlines()
    assert len(lines) <= most, f"examples/{example} has {len(lines)} lines (at most {most})"


@pytest.mark.parametrize("example", EXAMPLES)
def test_help_names_the_common_arguments(example, tmp_path):
    needs(EXAMPLES[example][1])
    out = ran(example, ["--help"], tmp_path, timeout=120)
    missing = [a for a in COMMON if a not in out]
    assert not missing, f"examples/{example} --help lacks {missing}:\n{out}"


def headless(example: str, args: list[str], tmp_path, timeout: int = 300) -> subprocess.CompletedProcess:
    """The example as a user runs it on a machine without a display, ``tmp_path`` its temporary
    directory (``TMPDIR``)."""
    return subprocess.run(
        [sys.executable, str(ROOT / "examples" / example), *args],
        cwd=tmp_path,
        env={**HEADLESS, "TMPDIR": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize("example", EXAMPLES)
@pytest.mark.parametrize("bad", [["--distractors", "nope"], ["--task", "Hoper-v5"]])
def test_a_bad_task_or_family_is_one_error_line(example, bad, tmp_path):
    needs(EXAMPLES[example][1])
    done = headless(example, [*bad, "--total-frames", "2"], tmp_path, timeout=120)
    assert done.returncode != 0 and "Traceback" not in done.stderr, done.stderr[-3000:]
    last = done.stderr.strip().splitlines()[-1]  # after argparse's usage, where it is argparse's
    assert "error: " in last and repr(bad[1]) in last, done.stderr


@pytest.mark.parametrize("example", EXAMPLES)
def test_it_runs_headless_without_the_display_warning_and_leaves_no_temporary_folder(example, tmp_path):
    """The example chooses MuJoCo's renderer as ``run.py`` does (GLFW warned that ``DISPLAY`` is
    missing), and SB3's logger makes no ``SB3-<time>`` folder in the temporary directory."""
    needs(EXAMPLES[example][1])
    done = headless(example, ["--total-frames", "2"], tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "DISPLAY" not in done.stderr, done.stderr[-3000:]
    assert not list(tmp_path.glob("SB3-*"))


@pytest.mark.slow
def test_the_torchrl_example_trains_sac_with_the_transform_and_the_mask(tmp_path):
    out = ran("torchrl_transform.py", ["--total-frames", "2000", "--seed", "0"], tmp_path)
    assert len(returns_of(out)) == 2, out  # cartpole-balance: two 1000-step episodes
    found = re.findall(r"gates: (\w+)\s+mean alpha ([\d.]+) over (\d+) inputs", out)
    gates = {group: (float(mean), int(n)) for group, mean, n in found}
    assert gates.keys() == {"relevant", "controllable", "uncontrollable"}, out
    assert [gates[g][1] for g in ("relevant", "controllable", "uncontrollable")] == [5, 20, 20]
    assert abs(gates["relevant"][0] - 0.5) > 1e-3, "the critic loss moved no gate"


@pytest.mark.slow
@pytest.mark.parametrize("mask", ["separate", "none"])
def test_the_single_file_sac_trains_on_the_gymnasium_env(mask, tmp_path):
    out = ran("sac_single_file.py", ["--total-frames", "2000", "--mask", mask], tmp_path)
    assert len(returns_of(out)) == 2, out
    gates = GATES.findall(out)
    assert [g[0] for g in gates] == ([] if mask == "none" else ["actor", "critic"]), out
    for _, relevant, _, auroc in gates:
        assert 0.0 <= float(auroc) <= 1.0 and float(relevant) != 0.5


@pytest.mark.slow
@pytest.mark.parametrize("mask", ["critic", "none"])
def test_stable_baselines3_sac_runs_with_the_critic_mask_and_without(mask, tmp_path):
    needs("stable_baselines3")
    out = ran("sb3_sac.py", ["--total-frames", "2000", "--mask", mask], tmp_path)
    assert len(returns_of(out)) == 2, out
    gates = GATES.findall(out)
    assert [g[0] for g in gates] == ([] if mask == "none" else ["critic"]), out


@pytest.mark.slow
def test_the_critic_trained_gates_rank_the_tasks_inputs_above_the_distractors(tmp_path):
    out = ran("sac_single_file.py", AUROC_ARGS, tmp_path)
    ((_, relevant, distractors, auroc),) = GATES.findall(out)
    assert float(auroc) > AUROC_BOUND, f"gate AUROC {auroc} (measured {AUROC_MEASURED}):\n{out}"
    assert float(relevant) > float(distractors)
