"""The front door: ``run.py``'s answers before training. ``--help`` and every config error (a bad
choice, key, type, value or combination) come before torch is imported (their time is measured by
``bench/bench_startup.py``, not asserted here); a rejected config leaves no directory; SIGTERM or
SIGINT during start-up is one line and leaves nothing, or a job that ``resume`` accepts; a
finished run names its results."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.conftest import ROOT, SCRIPT_ENV, run_without_traceback

PROBE = """
import runpy, sys
sys.argv = ["run.py", *{args!r}]
try:
    runpy.run_path({script!r}, run_name="__main__")
except SystemExit as e:
    print("exit", e.code, "torch imported:", "torch" in sys.modules)
    print("suite imported:", "dm_control.suite" in sys.modules)
"""


def probe(args: list[str], cwd) -> str:
    code = PROBE.format(args=args, script=str(ROOT / "run.py"))
    env = {k: v for k, v in SCRIPT_ENV.items() if k != "HYDRA_FULL_ERROR"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True)
    return proc.stdout + proc.stderr


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--help"], "absmask-run +experiment=quickstart"),
        (["foo=1"], "error: foo is not a config key"),
        (["mask=criticc"], "error: mask=criticc is not a preset (did you mean critic?)"),
        (["resume=true"], "error: resume=true needs the job's directory"),
        (["algo.gamma=abc"], "error: algo.gamma='abc' is invalid: must be a finite number in [0, 1]"),
        (["algo=td3", "algo.target_noise=abc"], "error: algo.target_noise='abc' is invalid"),
        (["distractors.bias_low=abc"], "error: distractors.bias_low='abc' is invalid"),
        (["mask.temperature=-1"], "error: mask.temperature=-1 is invalid: must be a finite number > 0"),
        (["algo=ppo", "mask=madi"], "error: mask='madi' is invalid: is for SAC and TD3"),
        (["aux=dbc"], "error: aux='dbc' is invalid: brings its own encoder"),
        (["distractors=ou", "distractors.theta_low=2"], "error: distractors.theta_low=2 is invalid"),
        (["task=walker-wakl"], "error: task=walker-wakl is not a preset"),
        (["task=gym", "task.id=Foo-v0"], "error: task.id='Foo-v0' is not a registered Gymnasium id"),
        (["batch_seeds=100000"], "error: batch_seeds=100000 needs about"),
        (["precision=fp64"], "error: precision='fp64' is invalid"),
        (
            ["total_frames=2e4", "eval.interval=2.5"],
            "error: eval.interval=2.5 is invalid: must be a positive",
        ),
        (["total_frames=1.5e0"], "error: total_frames=1.5e0 is invalid: must be an integer >= 1"),
    ],
)
def test_help_and_config_errors_answer_before_torch_is_imported(tmp_path, args, says):
    out = probe(args, tmp_path)
    assert says in out and "torch imported: False" in out, out
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [["--help"], ["foo=1"], ["algo.gamma=abc"]])
def test_help_an_unknown_key_and_a_bad_value_import_no_mujoco_task_suite(tmp_path, args):
    """dm_control's suite imports MuJoCo: the task names come from its sources instead."""
    assert "suite imported: False" in probe(args, tmp_path)


@pytest.mark.parametrize("logger", ["csv", "none"])
def test_a_run_logging_elsewhere_never_imports_wandb(tmp_path, logger):
    """wandb costs every process 0.7 s of import: only a wandb logger imports it."""
    args = ["total_frames=10", "eval.interval=10", "eval.episodes=1", "eval.max_steps=5"]
    args += [
        "algo.learning_starts=5",
        "algo.batch_size=5",
        f"logger={logger}",
        f"hydra.run.dir={tmp_path / 'job'}",
    ]
    code = (
        f"import runpy, sys; sys.argv = ['run.py', *{args!r}]; runpy.run_path({str(ROOT / 'run.py')!r}, "
        "run_name='__main__'); print('wandb imported:', 'wandb' in sys.modules)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=SCRIPT_ENV, capture_output=True, text=True
    )
    assert "done: 1 run(s)" in proc.stdout and "wandb imported: False" in proc.stdout, (
        proc.stdout + proc.stderr
    )


def test_a_bad_value_is_one_line_exit_2_and_leaves_no_directory(tmp_path):
    proc = run_without_traceback(["algo.gamma=abc"], tmp_path, timeout=120)
    assert (
        proc.returncode == 2
        and proc.stderr == "error: algo.gamma='abc' is invalid: must be a finite number in [0, 1]\n"
    )
    assert list(tmp_path.iterdir()) == []


def start(args: list[str], cwd) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(ROOT / "run.py"), *args],
        cwd=cwd,
        env=SCRIPT_ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def wait_for_handlers(proc: subprocess.Popen, timeout: float = 60) -> None:
    """Until ``run.py`` has installed its start-up handlers for SIGINT and SIGTERM (the process's
    caught-signal mask in ``/proc``: synchronised on the handler, not on time); its imports follow."""
    bits = (1 << (signal.SIGINT - 1)) | (1 << (signal.SIGTERM - 1))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = Path(f"/proc/{proc.pid}/status").read_text()
        caught = int(next(line for line in status.splitlines() if line.startswith("SigCgt:")).split()[1], 16)
        if caught & bits == bits:
            return
        assert proc.poll() is None, f"run.py ended (exit {proc.returncode}) before it handled signals"
        time.sleep(0.001)
    raise TimeoutError("run.py installed no start-up handler")


TINY = ["task=cartpole-balance", "total_frames=600", "algo.learning_starts=300", "algo.batch_size=32"]
TINY += ["eval.interval=300", "eval.episodes=1", "eval.max_steps=20", "logger=none"]


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_imports_is_one_line_and_leaves_nothing(tmp_path, signum):
    proc = start([*TINY, f"hydra.run.dir={tmp_path / 'job'}"], tmp_path)
    wait_for_handlers(proc)  # then in run.py's imports
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum
    assert err.strip().splitlines() == [
        f"interrupted by {signal.Signals(signum).name} during start-up: nothing was written"
    ]
    assert not (tmp_path / "job").exists()


@pytest.mark.slow
def test_sigterm_while_building_leaves_a_job_that_resume_starts(tmp_path):
    job = tmp_path / "job"
    proc = start([*TINY, f"hydra.run.dir={job}"], tmp_path)
    deadline = time.monotonic() + 120
    while not (job / "config.yaml").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)  # the job has its config, no checkpoint yet
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert "during start-up" in line or "resume with:" in line, err
    assert f"absmask-run {' '.join(TINY)} hydra.run.dir={job} resume=true" in line, line  # its overrides
    saved = (job / "config.yaml").read_text()
    other = run_without_traceback([*TINY, "algo.gamma=0.5", f"resume={job}"], tmp_path)
    assert other.returncode == 2 and "the config differs" in other.stderr and "algo.gamma" in other.stderr
    assert (job / "config.yaml").read_text() == saved  # another experiment never trains in its place
    resumed = run_without_traceback([*TINY, f"resume={job}"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert (
        f"done: 1 run(s) in {job}" in resumed.stdout and f"plot them: absmask-report {job}" in resumed.stdout
    )


def _signal_after_line(args: list[str], cwd: Path, needle: str) -> tuple[int, str]:
    """Start ``run.py``, send SIGTERM as soon as its log says ``needle`` (synchronised on the
    line, not on time), and return its exit code and last stderr line."""
    proc = start(args, cwd)
    for line in proc.stdout:
        if needle in line:
            proc.send_signal(signal.SIGTERM)
            break
    out, err = proc.communicate(timeout=120)
    return proc.returncode, (err.strip().splitlines() or [""])[-1]


@pytest.mark.slow
def test_sigterm_right_after_the_start_up_line_says_what_is_on_disk(tmp_path):
    """Whichever step the signal lands in, the line is true of the directory it leaves: made for
    the run and removed, a job without a checkpoint, or a checkpoint to resume from."""
    job = tmp_path / "job"
    code, line = _signal_after_line([*TINY, f"hydra.run.dir={job}"], tmp_path, "cartpole-balance, mask=")
    assert code == 143, line
    if "nothing of the job was written" in line:
        assert not job.exists()
    elif "has no checkpoint yet" in line:
        assert (job / "config.yaml").exists() and not (job / "job_state.pt").exists()
    else:
        assert "resume with:" in line and (job / "job_state.pt").exists(), line


@pytest.mark.slow
def test_sigterm_during_a_resumes_restore_never_says_there_is_no_checkpoint(tmp_path):
    job = tmp_path / "job"
    first = run_without_traceback([*TINY, f"hydra.run.dir={job}"], tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    longer = [a for a in TINY if not a.startswith("total_frames=")] + ["total_frames=900"]
    code, line = _signal_after_line([*longer, f"resume={job}"], tmp_path, "resuming")
    assert code == 143 and "no checkpoint" not in line, line
    assert "last checkpoint is intact" in line or "resume with:" in line, line
    resumed = run_without_traceback([*longer, f"resume={job}"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]


# Random actions on cartpole-balance: 361 (256-489 over 10 episodes). The quickstart's final
# evaluation on an Intel Xeon (AVX-512): seed 0 alone 670; seeds 0-7 in two batches 940, 968, 866,
# 875, 931, 880, 811, 964 (docs/quickstart.md). The bound is above every random episode and 120
# below the lowest run.
QUICKSTART_BOUND = 550


@pytest.mark.slow
def test_the_quickstart_learns_and_names_its_results(tmp_path):
    job = tmp_path / "quickstart"
    proc = run_without_traceback(["+experiment=quickstart", f"hydra.run.dir={job}"], tmp_path, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert (
        lines[-2].startswith(f"done: 1 run(s) in {job}") and lines[-1] == f"plot them: absmask-report {job}"
    )
    summary = json.loads((job / "summary.json").read_text())
    assert summary["status"] == "completed", summary
    with open(job / "evaluations.csv", newline="") as f:
        returns = [float(row["return_mean"]) for row in csv.DictReader(f)]
    assert len(returns) == 10 and returns[-1] > QUICKSTART_BOUND, returns


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["-m", "seed=[]"], "error: seed=[] is invalid: must be an integer >= 0"),
        (["-m", "seed=range(0)"], "error: the sweep has no job: seed=range(0) expands to no value"),
    ],
)
def test_a_sweep_of_no_valid_job_is_one_line_and_leaves_nothing(tmp_path, args, line):
    proc = run_without_traceback(args, tmp_path, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip() == line, proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_help_lists_every_task_by_name(tmp_path):
    """The task names beyond conf/task/*.yaml (ConfigStore) are registered before Hydra runs."""
    out = probe(["--help"], tmp_path)
    assert "cartpole-balance" in out and "Hopper-v5" in out and "torch imported: False" in out, out


def test_budgets_are_taken_as_people_write_them(tmp_path):
    """``1e4``, ``2.5e3`` and ``256.0`` for integer keys are those integers in the composed config."""
    args = [
        "total_frames=1e4",
        "eval.interval=2.5e3",
        "algo.batch_size=256.0",
        "algo.tau=5e-3",
        "--cfg",
        "job",
    ]
    cfg = yaml.safe_load(help_of(args, tmp_path))
    assert (cfg["total_frames"], cfg["eval"]["interval"], cfg["algo"]["batch_size"]) == (10000, 2500, 256)
    assert cfg["algo"]["tau"] == 5e-3


def test_a_sweep_of_budgets_in_float_notation_is_a_sweep_of_integers():
    from absmask_rl.run.config import integral_numbers

    argv = ["-m", "total_frames=1e4,2.5e4,7", "seed=1e400", "task=1e4", "algo.tau=1e0", "+log_interval=2e3"]
    assert integral_numbers(argv) == [
        "-m",
        "total_frames=10000,25000,7",
        "seed=1e400",  # not finite: the schema refuses it
        "task=1e4",  # not an integer key
        "algo.tau=1e0",
        "+log_interval=2000",
    ]


def help_of(args: list[str], cwd) -> str:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "run.py"), *args], cwd=cwd, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_our_help_is_hydras_help_listed_without_composing(tmp_path):
    """``--help`` is answered from the config tree; overriding ``hydra.help`` hands it to Hydra,
    whose listing composes every group: the two texts are the same."""
    assert help_of(["--help"], tmp_path) == help_of(["--help", "hydra.help.app_name=run.py"], tmp_path)


def test_help_lists_the_presets_a_search_path_adds(tmp_path):
    conf = ROOT / "examples" / "l1_gate" / "conf"
    out = help_of(["-h", f"hydra.searchpath=[file://{conf}]"], tmp_path)
    assert "mask: actor, critic, group_lasso, l1_gate, madi," in out


def test_a_sweep_an_optimiser_samples_is_not_expanded_up_front():
    """``interval(...)`` cannot be listed (Hydra refuses): its jobs are checked as they start."""
    from absmask_rl.run.cli import sweep_jobs

    assert sweep_jobs(["mask.lam=tag(log, interval(1e-5, 1e-2))", "seed=0,1"]) == ([], [])
    jobs, empty = sweep_jobs(["seed=0,1", "task=cartpole-balance"])
    assert jobs == [["seed=0", "task=cartpole-balance"], ["seed=1", "task=cartpole-balance"]] and not empty
