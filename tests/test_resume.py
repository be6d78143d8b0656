"""Preemption: checkpoints of the whole experiment, ``resume=true``, signals, exit codes.

Real runs of ``run.py`` on real physics, tiny budgets: reacher-hard with 250-step episodes
(``task.time_limit=5``, a quarter of the task's own), so that evaluations every 250 frames fall on
episode boundaries, where a resumed run must be bit-identical to an uninterrupted one, and a
checkpoint every 375 frames falls mid-episode.
"""

from __future__ import annotations

import csv
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from absmask_rl.algos import ppo
from absmask_rl.envs.env import continue_episode, load_env_state, resume_state
from absmask_rl.envs.lockstep import PhysicsMismatchError
from absmask_rl.envs.tasks import TaskSpec
from absmask_rl.run import checkpoint
from absmask_rl.run.checkpoint import config_differences
from tests.algos.agents import reacher_env
from tests.conftest import ROOT, SCRIPT_ENV, compose_config, run_script, run_without_traceback

EPISODE = 250  # reacher-hard's episodes under task.time_limit=5 (the control step is 0.02 s)
OFF_POLICY = [
    "task=reacher-hard",
    "task.time_limit=5",
    "total_frames=750",
    "algo.learning_starts=375",
    "eval.interval=250",
    "eval.episodes=2",
    "eval.max_steps=30",
    "algo.hidden_sizes=[16,16]",
    "algo.batch_size=16",
    "logger=csv",
    "log_interval=125",
]
PPO = [
    "algo=ppo",
    "task=reacher-hard",
    "task.time_limit=5",
    "total_frames=750",
    "eval.interval=250",
    "algo.frames_per_batch=250",
    "algo.num_minibatches=5",  # divides 250 and MID_EPISODE's 125
    "algo.epochs=2",
    "algo.hidden_sizes=[16,16]",
    "logger=csv",
    "log_interval=125",
]
CASES = {
    "sac": ["algo=sac", *OFF_POLICY],
    "td3": ["algo=td3", *OFF_POLICY],
    "ppo": PPO,
    "sac-batch_seeds=2": ["algo=sac", *OFF_POLICY, "batch_seeds=2"],
    "ppo-batch_seeds=2": [*PPO, "batch_seeds=2"],
    "sac-madi-batch_seeds=2": ["algo=sac", *OFF_POLICY, "mask=madi", "batch_seeds=2"],  # + gate columns
    "td3-critic_ln-batch_seeds=2": ["algo=td3", *OFF_POLICY, "+method=critic_ln", "batch_seeds=2"],
    "sac-group_lasso-batch_seeds=2": ["algo=sac", *OFF_POLICY, "mask=group_lasso", "batch_seeds=2"],
}


def start(args: list[str], cwd: Path, log: Path) -> subprocess.Popen:
    """``run.py`` as its own process, with SIGINT not ignored (a background job's would be)."""
    return subprocess.Popen(
        [sys.executable, str(ROOT / "run.py"), *args],
        cwd=cwd,
        env=SCRIPT_ENV,
        stdout=subprocess.DEVNULL,
        stderr=open(log, "w"),  # noqa: SIM115 (closed with the process)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def wait_until(done, proc: subprocess.Popen, what: str, timeout: float = 300, poll: float = 0.01) -> None:
    """Until ``done()`` holds (a file, a row, a line: synchronised on the run's output, never on
    time); the run ending first, or ``timeout`` seconds passing, fails saying ``what`` it waited for."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if done():
            return
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before {what}"
        time.sleep(poll)
    raise TimeoutError(f"no {what} after {timeout} s")


def wait_for_rows(path: Path, n: int, proc: subprocess.Popen) -> None:
    wait_until(
        lambda: path.exists() and len(path.read_text().splitlines()) >= n + 1, proc, f"{n} rows in {path}"
    )


def wait_for_checkpoint(job: Path, frame: int, proc: subprocess.Popen) -> None:
    """Until the job's committed checkpoint (``job_state.pt``, renamed into place) is of ``frame``."""
    path = job / "job_state.pt"

    def committed() -> bool:
        return path.exists() and torch.load(path, weights_only=True)["frame"] >= frame

    wait_until(committed, proc, f"a checkpoint of frame {frame} in {job}")


def wait_for_logged_frame(run_dir: Path, frame: int, proc: subprocess.Popen) -> None:
    """Until the CSV logger (``logger=csv``) has logged a row at ``frame`` or later: the run is
    that far, wherever its checkpoints are."""

    def logged() -> bool:
        for path in (run_dir / "logs" / "scalars").rglob("*.csv"):
            if any(int(line.split(",")[0]) >= frame for line in path.read_text().split("\n")[:-1]):
                return True
        return False

    wait_until(logged, proc, f"a logged row at frame {frame} in {run_dir}")


def wait_for_line(path: Path, needle: str, proc: subprocess.Popen) -> None:
    """Until the log file ``path`` has a line holding ``needle``."""
    wait_until(
        lambda: path.exists() and needle in path.read_text(), proc, f"{needle!r} in {path}", poll=0.001
    )


def reference_and_killed(args: list[str], root: Path, frame: int) -> tuple[Path, Path]:
    """Two runs of ``args`` side by side: one to the end, one killed (SIGKILL) right after its
    ``frame`` checkpoint; their job directories."""
    full, cut = root / "full", root / "cut"
    reference = start([*args, f"hydra.run.dir={full}"], root, root / "full.log")
    killed = start([*args, f"hydra.run.dir={cut}"], root, root / "cut.log")
    wait_for_checkpoint(cut, frame, killed)
    killed.kill()
    killed.wait()
    assert reference.wait(timeout=600) == 0, (root / "full.log").read_text()[-2000:]
    return full, cut


def rows(run_dir: Path) -> list[dict[str, str]]:
    """``evaluations.csv`` without its wall-time column."""
    with open(run_dir / "evaluations.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]


def seed_dirs(job: Path) -> list[Path]:
    return sorted(p.parent for p in job.rglob("summary.json"))


@pytest.mark.slow
@pytest.mark.parametrize(
    ("case", "kill_after"), [*((case, 500) for case in CASES), ("sac", 250), ("td3", 250)]
)
def test_sigkill_then_resume_equals_the_uninterrupted_run(tmp_path, case, kill_after):
    """``kill_after`` 250 is a checkpoint during the uniform warm-up (``learning_starts`` 375):
    the resumed collector must not draw from the exploration streams when it is built."""
    args = CASES[case]
    full, cut = reference_and_killed(args, tmp_path, kill_after)
    proc = run_script("run.py", [*args, "resume=true", f"hydra.run.dir={cut}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resumed" in proc.stdout + proc.stderr
    full_dirs, cut_dirs = seed_dirs(full), seed_dirs(cut)
    assert len(full_dirs) == len(cut_dirs) == (2 if "batch_seeds" in case else 1)
    for a, b in zip(full_dirs, cut_dirs, strict=True):
        assert [r["frame"] for r in rows(b)] == ["250", "500", "750"]
        assert rows(a) == rows(b)  # every column but the wall time, bit for bit
        summary = json.loads((b / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["frames"] == 750


def on(task: str, args: list[str]) -> list[str]:
    """``args`` with ``task=`` replaced; on a Gymnasium id the episodes are cut at the same
    length by its own key (``task.time_limit`` is dm_control's)."""
    if "-v" in task:
        args = [f"task.max_episode_steps={EPISODE}" if a.startswith("task.time_limit=") else a for a in args]
    return [f"task={task}" if a.startswith("task=") else a for a in args]


MID = 375  # checkpoints every 375 frames: mid second episode
MID_EPISODE = {
    "sac": [*CASES["sac"], f"eval.interval={MID}"],
    "td3": [*CASES["td3"], f"eval.interval={MID}"],
    "ppo": [*CASES["ppo"], "algo.frames_per_batch=125", f"eval.interval={MID}"],
    "sac-batch_seeds=2": [*CASES["sac-batch_seeds=2"], f"eval.interval={MID}"],
    # families with memory: the noisy TV's physics; the pushed object and the walk, in one run
    "sac-noisy_tv-batch_seeds=2": [
        *CASES["sac-batch_seeds=2"],
        f"eval.interval={MID}",
        "distractors=noisy_tv",
    ],
    # terminations: the seeds' episodes desynchronise, each sub-env replays its own (Gymnasium)
    "sac-Hopper-v5-batch_seeds=2": [*on("Hopper-v5", CASES["sac-batch_seeds=2"]), f"eval.interval={MID}"],
    "sac-quadruped-run": [*on("quadruped-run", CASES["sac"]), f"eval.interval={MID}"],
    "td3-integrated+random_walk": [
        *CASES["td3"],
        f"eval.interval={MID}",
        "distractors=integrated",
        "distractors.uncontrollable=random_walk",
        "+distractors.sigma=0.1",
    ],
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(MID_EPISODE))
def test_a_mid_episode_checkpoint_continues_the_same_episode_exactly(tmp_path, case):
    """SIGKILL right after the frame-375 checkpoint, then ``resume=true``: the resumed run re-steps
    the interrupted episode's actions and its ``evaluations.csv`` equals the uninterrupted run's."""
    args = MID_EPISODE[case]
    full, cut = reference_and_killed(args, tmp_path, MID)
    assert torch.load(cut / "job_state.pt", weights_only=True)["frame"] == MID
    proc = run_script("run.py", [*args, "resume=true", f"hydra.run.dir={cut}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for a, b in zip(seed_dirs(full), seed_dirs(cut), strict=True):
        assert [r["frame"] for r in rows(b)] == ["375", "750"]
        assert rows(a) == rows(b)


@pytest.mark.slow
def test_a_sigterm_at_any_frame_resumes_the_same_episode_exactly(tmp_path):
    """A signal arrives mid-episode, wherever the run is (what a preempting scheduler does); the
    episodes here are 500 steps, so that the signal has 250 frames to land in mid-episode."""
    args = [*CASES["sac"], "task.time_limit=10", "total_frames=1500", "eval.interval=500"]
    full, cut = tmp_path / "full", tmp_path / "cut"
    reference = start([*args, f"hydra.run.dir={full}"], tmp_path, tmp_path / "full.log")
    stopped = start([*args, f"hydra.run.dir={cut}"], tmp_path, tmp_path / "cut.log")
    wait_for_checkpoint(cut, 500, stopped)
    wait_for_logged_frame(cut, 750, stopped)  # some way into the second episode
    stopped.send_signal(signal.SIGTERM)
    assert stopped.wait(timeout=120) == 128 + signal.SIGTERM
    frame = torch.load(cut / "job_state.pt", weights_only=True)["frame"]
    assert 500 < frame < 1000, frame  # mid-episode
    assert reference.wait(timeout=600) == 0, (tmp_path / "full.log").read_text()[-2000:]
    proc = run_script("run.py", [*args, "resume=true", f"hydra.run.dir={cut}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert rows(cut) == rows(full)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_checkpoints_marks_interrupted_and_the_run_resumes(tmp_path, signum):
    args, job = [*CASES["sac"], "algo.learning_starts=125"], tmp_path / "job"
    proc = start([*args, f"hydra.run.dir={job}"], tmp_path, tmp_path / "run.log")
    wait_for_rows(job / "evaluations.csv", 1, proc)
    proc.send_signal(signum)
    assert proc.wait(timeout=120) == 128 + signum
    said = (tmp_path / "run.log").read_text()  # the last line is the command that resumes it
    assert said.rstrip().splitlines()[-1].startswith("resume with: absmask-run "), said[-2000:]
    assert "no checkpoint yet" not in said and "during start-up" not in said, said[-2000:]
    summary = json.loads((job / "summary.json").read_text())
    assert summary["status"] == "interrupted" and signal.Signals(signum).name in summary["error"]
    state = torch.load(job / "job_state.pt", weights_only=True)
    assert state["frame"] == summary["frames"] >= 250
    torch.load(job / "checkpoint.pt", weights_only=True)
    resumed = run_script("run.py", [*args, "resume=true", f"hydra.run.dir={job}"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    summary = json.loads((job / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["frames"] == 750
    frames = [int(r["frame"]) for r in rows(job)]
    assert frames[0] == 250 and frames[-1] == 750 and frames == sorted(set(frames))  # none lost or twice


@pytest.mark.slow
def test_a_second_sigint_exits_at_once_and_leaves_a_resumable_run(tmp_path):
    args, job = CASES["sac"], tmp_path / "job"
    proc = start([*args, f"hydra.run.dir={job}"], tmp_path, tmp_path / "run.log")
    wait_for_rows(job / "evaluations.csv", 1, proc)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130
    assert json.loads((job / "summary.json").read_text())["status"] == "interrupted"
    resumed = run_script("run.py", [*args, "resume=true", f"hydra.run.dir={job}"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert json.loads((job / "summary.json").read_text())["status"] == "completed"


@pytest.fixture(scope="module")
def completed_run(tmp_path_factory) -> Path:
    job = tmp_path_factory.mktemp("completed") / "job"
    args = [*CASES["sac"], "total_frames=250", "algo.learning_starts=125", f"hydra.run.dir={job}"]
    proc = run_script("run.py", args, job.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return job


@pytest.mark.slow
def test_resume_of_a_completed_run_is_a_no_op_that_says_so(completed_run, tmp_path):
    before = (completed_run / "evaluations.csv").read_text()
    args = [
        *CASES["sac"],
        "total_frames=250",
        "algo.learning_starts=125",
        "resume=true",
        f"hydra.run.dir={completed_run}",
    ]
    proc = run_script("run.py", args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "(completed or diverged; 250 frames); nothing to do with total_frames=250" in proc.stdout
    assert (completed_run / "evaluations.csv").read_text() == before


@pytest.mark.slow
def test_resume_with_another_config_lists_the_differences_without_a_traceback(completed_run, tmp_path):
    args = [
        *CASES["sac"],
        "total_frames=500",
        "algo.learning_starts=125",
        "algo.gamma=0.5",
        "mask=actor",
        "resume=true",
    ]
    proc = run_without_traceback([*args, f"hydra.run.dir={completed_run}", "logger=none"], tmp_path)
    assert proc.returncode == 2
    assert "algo.gamma: 0.99 -> 0.5" in proc.stderr and "mask.mode: 'critic' -> 'actor'" in proc.stderr
    assert "total_frames" not in proc.stderr.split("differs", 1)[1].split("(only")[0]  # may change
    assert "logger" not in proc.stderr.split("differs", 1)[1].split("(only")[0]
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_a_corrupt_checkpoint_is_named_in_a_clear_error(completed_run, tmp_path):
    job = tmp_path / "job"
    shutil.copytree(completed_run, job)
    data = (job / "checkpoint.pt").read_bytes()
    (job / "checkpoint.pt").write_bytes(data[: len(data) // 3])
    args = [*CASES["sac"], "total_frames=250", "algo.learning_starts=125", "resume=true"]
    proc = run_without_traceback([*args, f"hydra.run.dir={job}"], tmp_path)
    assert proc.returncode == 2
    assert (
        f"{job / 'checkpoint.pt'} is truncated or corrupt" in proc.stderr and "Traceback" not in proc.stderr
    )


@pytest.mark.slow
def test_resume_auto_in_an_empty_directory_starts_fresh_and_resume_true_refuses(tmp_path):
    """``resume=auto``: one command for a scheduler's first start and its requeues; ``resume=true``
    typed by hand into a directory with no job is a mistake, refused in one line."""
    job = tmp_path / "job"
    args = [*CASES["sac"], "total_frames=250", "algo.learning_starts=125", f"hydra.run.dir={job}"]
    refused = run_without_traceback([*args, "resume=true"], tmp_path)
    assert refused.returncode == 2 and f"hydra.run.dir={job} does not exist" in refused.stderr
    assert not job.exists()
    proc = run_script("run.py", [*args, "resume=auto"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resumed" not in proc.stdout + proc.stderr


@pytest.mark.slow
def test_a_resumed_sweep_completes_only_its_interrupted_job(tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", "seed=0,1", *CASES["sac"], f"hydra.sweep.dir={sweep}"]
    proc = start(args, tmp_path, tmp_path / "sweep.log")
    second = None
    deadline = time.monotonic() + 300
    while second is None and time.monotonic() < deadline:
        second = next((p for p in sweep.glob("1_*") if (p / "evaluations.csv").exists()), None)
        time.sleep(0.05)
    wait_for_rows(second / "evaluations.csv", 1, proc)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 143
    first = next(sweep.glob("0_*"))
    assert json.loads((first / "summary.json").read_text())["status"] == "completed"
    assert json.loads((second / "summary.json").read_text())["status"] == "interrupted"
    untouched = (first / "evaluations.csv").stat().st_mtime_ns
    resumed = run_script("run.py", [*args, "resume=true"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    output = resumed.stdout + resumed.stderr
    assert output.count("nothing to do") == 1 and output.count("resumed /") == 1
    assert (first / "evaluations.csv").stat().st_mtime_ns == untouched
    summary = json.loads((second / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["frames"] == 750


def hopper_env(seeds, **options):
    """Hopper-v5 (it terminates within tens of random steps) with 3 + 3 distractors."""
    return reacher_env(seeds, task=TaskSpec(backend="gym", id="Hopper-v5"), **options)


def run_with_resets(env, steps: int, seed: int = 0):
    """``steps`` random steps through ``step_and_maybe_reset`` (a collector's loop); the carrier."""
    torch.manual_seed(seed)
    carrier = env.reset()
    for _ in range(steps):
        carrier.set("action", env.action_spec.rand())
        _, carrier = env.step_and_maybe_reset(carrier)
    return carrier


def test_the_replay_record_is_each_sub_envs_state_before_its_own_latest_reset():
    env = reacher_env([0, 1], resumable=True)
    check_env_specs(env)
    carrier = run_with_resets(env, 5)
    before = env.base_env.rng_states()
    state = resume_state(env, carrier)
    assert [a.shape for a in state["base"]["actions"]] == [(5, 2), (5, 2)]  # the steps since the reset
    env.reset(carrier.set("_reset", torch.tensor([[False], [True]])))  # sub-env 1 only
    after = resume_state(env, carrier)["base"]
    assert [len(a) for a in after["actions"]] == [5, 0]
    same = [
        a["pos"] == b["pos"] and torch.equal(a["keys"], b["keys"])
        for a, b in zip(after["rng"], before, strict=True)
    ]
    assert same == [False, True]  # sub-env 1's state right before its reset; sub-env 0's before step 0
    assert after["rng"][0]["pos"] == state["base"]["rng"][0]["pos"]
    assert env.base_env.rng_states()[1]["pos"] != before[1]["pos"]


def ppo_reacher_env(seeds, **options):
    """reacher-hard with PPO's transforms: observation and return normalisers, action clipping."""
    return reacher_env(seeds, **ppo.env_options(compose_config(["algo=ppo"]).algo), **options)


@pytest.mark.parametrize(
    "make", [reacher_env, ppo_reacher_env, hopper_env], ids=["reacher-hard", "reacher-hard-ppo", "Hopper-v5"]
)
def test_continue_episode_puts_a_fresh_env_where_the_first_one_was_mid_episode(make, tmp_path):
    first = make([0, 1], resumable=True)
    carrier = run_with_resets(first, 97)
    torch.save(resume_state(first, carrier), tmp_path / "state.pt")  # as a checkpoint holds it
    state = torch.load(tmp_path / "state.pt", weights_only=True)
    if make is hopper_env:  # terminations: the sub-envs' episodes started at different steps
        lengths = [len(a) for a in state["base"]["actions"]]
        assert lengths[0] != lengths[1] and max(lengths) < 97
    second = make([0, 1], resumable=True)
    second.reset()  # a resumed run's env is used once before its state is loaded
    load_env_state(second, state)
    resumed = continue_episode(second, second.reset())  # after its collector's reset
    for key in ("observation", "episode_reward"):
        assert torch.equal(resumed[key], carrier[key]), key
    for _ in range(30):  # and it goes on as the first one does, through resets
        action = first.action_spec.rand()
        a, carrier = first.step_and_maybe_reset(carrier.set("action", action))
        b, resumed = second.step_and_maybe_reset(resumed.set("action", action))
        for key in ("observation", "reward", "terminated"):
            assert torch.equal(a["next", key], b["next", key]), key


def test_a_replay_on_other_physics_refuses_to_continue():
    first = hopper_env([0], resumable=True)
    state = resume_state(first, run_with_resets(first, 5))
    state["base"]["physics"][0] = "0" * 64  # what another MuJoCo build's integration gives
    with pytest.raises(PhysicsMismatchError, match="sub-env 0's physics after re-stepping its 5 recorded"):
        hopper_env([0]).base_env.load_replay_state(state["base"])


def test_a_commit_interrupted_between_two_seeds_is_finished_on_load(tmp_path):
    dirs = [tmp_path / "seed0", tmp_path / "seed1"]
    for d in dirs:
        d.mkdir()

    def job(frame: int) -> dict:
        return {"job_id": "j", "frame": frame, "seeds": [0, 1]}

    checkpoint.write(tmp_path, dirs, job(1000), [{"w": torch.ones(1)}, {"w": torch.ones(1)}])
    old_seed1 = (dirs[1] / "checkpoint.pt").read_bytes()
    checkpoint.write(tmp_path, dirs, job(2000), [{"w": torch.full((1,), 2.0)}, {"w": torch.full((1,), 2.0)}])
    # A crash after the commit of frame 2000, before seed 1's rename:
    (dirs[1] / "checkpoint.pt").rename(dirs[1] / "checkpoint.pt.partial")
    (dirs[1] / "checkpoint.pt").write_bytes(old_seed1)
    state, seeds = checkpoint.load(tmp_path, dirs)
    assert state["frame"] == 2000 and [s["w"].item() for s in seeds] == [2.0, 2.0]
    assert not (dirs[1] / "checkpoint.pt.partial").exists()
    # A crash before the commit: the partial is not the committed file, the old state stands.
    (dirs[0] / "checkpoint.pt.partial").write_bytes(old_seed1)
    state, seeds = checkpoint.load(tmp_path, dirs)
    assert state["frame"] == 2000 and seeds[0]["w"].item() == 2.0
    assert not (dirs[0] / "checkpoint.pt.partial").exists()
    (dirs[1] / "checkpoint.pt").write_bytes(old_seed1)
    with pytest.raises(
        checkpoint.CheckpointError, match=r"at frame 1000, not the checkpoint .* \(frame 2000\)"
    ):
        checkpoint.load(tmp_path, dirs)


def test_only_resume_total_frames_and_logging_may_differ():
    saved = compose_config(["task=reacher-hard"])
    assert (
        config_differences(saved, compose_config(["task=reacher-hard", "total_frames=5", "resume=true"]))
        == []
    )
    assert (
        config_differences(saved, compose_config(["task=reacher-hard", "logger=csv", "log_interval=7"])) == []
    )
    differ = config_differences(saved, compose_config(["task=reacher-hard", "seed=4", "algo.tau=0.5"]))
    assert differ == ["algo.tau: 0.005 -> 0.5", "seed: 0 -> 4"]


@pytest.mark.slow
def test_the_printed_resume_command_run_as_printed_resumes(tmp_path):
    import shlex

    args, job = [*CASES["sac"], "algo.hidden_sizes=[16,16]"], tmp_path / "job"
    proc = start([*args, f"hydra.run.dir={job}"], tmp_path, tmp_path / "run.log")
    wait_for_checkpoint(job, 250, proc)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 128 + signal.SIGTERM
    (line,) = [x for x in (tmp_path / "run.log").read_text().splitlines() if x.startswith("resume with: ")]
    command = shlex.split(line.removeprefix("resume with: "))
    assert command[0] == "absmask-run" and command[-1] == "resume=true"
    assert f"hydra.run.dir={job}" in command and "algo.hidden_sizes=[16,16]" in command
    elsewhere = tmp_path / "elsewhere"  # the command names the job by its absolute path
    elsewhere.mkdir()
    resumed = subprocess.run(
        [str(Path(sys.executable).parent / command[0]), *command[1:]],  # the installed command
        cwd=elsewhere,
        env=SCRIPT_ENV,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "resumed" in resumed.stdout + resumed.stderr
    assert json.loads((job / "summary.json").read_text())["status"] == "completed"
