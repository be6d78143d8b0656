"""The report: synthetic run directories with known curves, written by the real run records."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from absmask_rl.report.build import ReportError, build
from absmask_rl.report.build import main as report_main
from absmask_rl.report.results import load, read_run
from absmask_rl.report.statistics import bootstrap, common_grid, group_rows, markdown, on_grid, task_averaged
from absmask_rl.run.records import RunRecords, save_config
from tests.conftest import ROOT, TINY, compose_config, run_script, run_without_traceback

DOCS = ROOT / "docs" / "results-and-sweeps.md"
LABELS = ["relevant:position[0]", "relevant:velocity[0]", "controllable[0]", "uncontrollable[0]"]


def write_run(
    root: Path,
    name: str,
    returns: list[float],
    frames: list[int] | None = None,
    overrides: tuple[str, ...] = (),
    gates: list[list[float]] | None = None,
    status: str = "completed",
    diverged: dict | None = None,
) -> Path:
    """A run directory as ``run.py`` writes it, with the given evaluation returns and gates."""
    cfg = compose_config(["task=reacher-hard", "total_frames=3000", *overrides])
    mask = cfg.mask.mode
    d = root / name
    d.mkdir(parents=True)
    save_config(cfg, d)
    frames = frames or [1000 * (i + 1) for i in range(len(returns))]
    names = [] if mask == "none" else [mask]
    records = RunRecords(d, LABELS, names, seed=cfg.seed)
    for i, (frame, value) in enumerate(zip(frames, returns, strict=True)):
        g = torch.tensor(gates[i] if gates else [0.5] * len(LABELS))
        records.add_evaluation(frame, torch.tensor([value]), {m: g for m in names})
    error = None if status == "completed" else "boom"
    records.write_summary(cfg, frames[-1], status=status, error=error, diverged=diverged)
    records.close()
    return d


def test_bootstrap_of_one_seed_is_the_value_and_of_two_seeds_spans_them():
    one = bootstrap(np.array([[3.0, 4.0]]))
    assert one.n_seeds == 1 and np.allclose([one.mean, one.low, one.high], [[3, 4]] * 3)
    # Two seeds a < b: a resampled mean is a, (a+b)/2 or b with probability 1/4, 1/2, 1/4, so the
    # 2.5th percentile is a and the 97.5th is b.
    two = bootstrap(np.array([1.0, 5.0]))
    assert (float(two.mean), float(two.low), float(two.high)) == (3.0, 1.0, 5.0)
    many = bootstrap(np.arange(10.0))
    assert many.low < 4.5 < many.high and many.mean == 4.5


def test_curves_share_their_frames_or_are_interpolated_on_a_common_grid(tmp_path):
    a = read_run(write_run(tmp_path, "a", [0.0, 10.0, 20.0]))  # frames 1000, 2000, 3000
    b = read_run(write_run(tmp_path, "b", [5.0, 15.0], frames=[1500, 2500], overrides=("seed=1",)))
    assert np.array_equal(common_grid([a, a]), [1000, 2000, 3000])
    grid = common_grid([a, b])  # overlap 1500..2500, as many points as the longest run has evaluations
    assert np.allclose(grid, [1500, 2000, 2500])
    assert np.allclose(on_grid(a, grid), [5.0, 10.0, 15.0])
    assert np.allclose(on_grid(b, grid), [5.0, 10.0, 15.0])


def test_figure1_averages_each_seed_over_tasks_then_over_seeds(tmp_path):
    for task, base in (("reacher-hard", 0.0), ("cheetah-run", 100.0)):
        for seed in (0, 1):
            write_run(
                tmp_path,
                f"{task}-{seed}",
                [base + seed, base + 10 * seed],
                overrides=(f"task={task}", f"seed={seed}"),
            )
    write_run(tmp_path, "only-one-task", [7.0, 7.0], overrides=("task=cheetah-run", "seed=2"))
    groups, settings, excluded = load([tmp_path])
    assert len(settings) == 1 and not excluded
    band, seeds = task_averaged(groups, np.array([1000.0, 2000.0]))
    assert seeds == [0, 1]  # seed 2 has no reacher-hard run
    # seed 0: mean of (0, 0) and (100, 100) -> (50, 50); seed 1: (1, 10) and (101, 110) -> (51, 60)
    assert np.allclose(band.mean, [50.5, 55.0])
    assert np.allclose(band.low, [50, 50]) and np.allclose(band.high, [51, 60])


def test_runs_are_grouped_by_variant_and_setting_and_bad_runs_are_listed(tmp_path):
    write_run(tmp_path, "c0", [1.0, 2.0], overrides=("mask=critic",))
    write_run(tmp_path, "c1", [1.0, 4.0], overrides=("mask=critic", "seed=1"))
    write_run(tmp_path, "d0", [1.0, 2.0], overrides=("mask=none",))
    write_run(tmp_path, "o0", [3.0, 3.0], overrides=("mask=none", "distractors=none"))
    write_run(tmp_path, "longer", [1.0, 2.0, 3.0], overrides=("mask=critic", "total_frames=5000"))
    write_run(tmp_path, "failed", [1.0, 2.0], overrides=("mask=critic", "seed=2"), status="failed")
    write_run(tmp_path, "short", [1.0], overrides=("mask=critic", "seed=3"))
    write_run(tmp_path, "twice", [9.0, 9.0], overrides=("mask=critic", "seed=1"))
    groups, settings, excluded = load([tmp_path])
    longer = next(g for g in groups if g.runs[0].path.name == "longer")
    seeds = {g.variant: g.seeds for g in groups if g is not longer}
    assert seeds == {"C": [0, 1], "D": [0], "O": [0]}
    # The mask's own keys are part of a setting: C (and the longer C), D, O are 4 settings.
    assert len(settings) == 4
    assert longer.setting not in {g.setting for g in groups if g.variant == "C" and g is not longer}
    reasons = {e.path.name: e.reason for e in excluded}
    assert reasons["failed"].startswith("status failed") and "boom" in reasons["failed"]
    assert reasons["short"] == "1 evaluations (< 2)"
    assert "seed 1 twice" in reasons["twice"] or "seed 1 twice" in reasons.get("c1", "")
    # The oracle is compared with the distractor variants of the same base setting.
    oracle = next(g for g in groups if g.variant == "O")
    critic = next(g for g in groups if g.variant == "C" and g is not longer)
    assert oracle.runs[0].base_setting == critic.runs[0].base_setting != longer.runs[0].base_setting


def test_a_diverged_seed_stays_in_the_means_and_is_counted(tmp_path):
    write_run(tmp_path, "s0", [1.0, 3.0])
    write_run(tmp_path, "s1", [2.0, 2.0], overrides=("seed=1",), diverged={"frame": 1500, "losses": {}})
    groups, _, excluded = load([tmp_path])
    assert not excluded and [r.diverged for r in groups[0].runs] == [False, True]
    (row,) = group_rows(groups)
    assert row["seeds"] == 2 and row["diverged"] == "1/2"
    assert row["final_return"] == pytest.approx(2.5)  # (3 + 2) / 2: the diverged seed counts
    assert "| 2 | 1/2 |" in markdown(group_rows(groups))


def test_tables_give_final_best_and_auroc_means_over_seeds(tmp_path):
    perfect, chance = [0.9, 0.8, 0.1, 0.2], [0.5] * 4
    write_run(tmp_path, "s0", [1.0, 3.0, 2.0], gates=[chance, chance, perfect])
    write_run(tmp_path, "s1", [2.0, 4.0, 6.0], gates=[chance, chance, chance], overrides=("seed=1",))
    groups, _, _ = load([tmp_path])
    (row,) = group_rows(groups)
    assert row["seeds"] == 2
    assert row["final_return"] == pytest.approx(4.0)  # (2 + 6) / 2
    assert row["best_return"] == pytest.approx(4.5)  # (3 + 6) / 2
    assert row["gate_auroc"] == pytest.approx(0.75)  # (1.0 + 0.5) / 2
    assert (row["gate_auroc_low"], row["gate_auroc_high"]) == pytest.approx((0.5, 1.0))


@pytest.mark.slow
def test_the_report_writes_every_figure_and_table_and_lists_exclusions(tmp_path):
    runs = tmp_path / "sweep"
    for mask in ("none", "critic", "madi"):
        for seed in (0, 1):
            write_run(
                runs, f"{mask}{seed}", [seed, 2.0 + seed, 5.0], overrides=(f"mask={mask}", f"seed={seed}")
            )
    write_run(runs, "oracle", [3.0, 4.0, 8.0], overrides=("mask=none", "distractors=none"))
    write_run(runs, "failed", [1.0, 1.0], overrides=("seed=5",), status="failed")
    report = build([runs], runs / "report")
    out = runs / "report"
    for pattern in ("figure1_sac", "tasks_sac", "gates_sac_C_s*", "gates_sac_M_s*", "figure2_sac_*_C_s*"):
        (png,) = out.glob(f"{pattern}.png")
        assert png.stat().st_size > 0 and png.with_suffix(".pdf").exists(), pattern
    documented = re.findall(r"`((?:figure1|figure2|tasks|gates)_[a-z<>_]+)`", DOCS.read_text())
    patterns = [re.compile(re.sub(r"<[a-z]+>", "[^_]+", d)) for d in documented]
    for png in out.glob("*.png"):  # every figure under a name docs/results-and-sweeps.md gives
        assert any(p.fullmatch(png.stem) for p in patterns), f"{png.name} is not one of {documented}"
    text = (out / "report.md").read_text()
    assert "failed" in text and "status failed (boom)" in text
    assert "| sac | reacher-hard | C |" in (out / "returns.md").read_text()
    assert (
        (out / "returns.csv").read_text().count("\n") == 1 + len(report.groups) == 5
    )  # O, D, C, M(+1 setting)
    again = build([runs], out)  # the report's own directory is not read as runs
    assert len(again.groups) == len(report.groups)


def test_a_run_whose_method_class_cannot_be_imported_is_one_line_and_exit_2(tmp_path, capsys):
    run = write_run(tmp_path, "r", [1.0, 2.0])
    plugin = "mask:\n  _target_: no_such_pkg.Gate\n  mode: hard_concrete\n"  # as a plugin's run records it
    config = (run / "config.yaml").read_text().replace("mask:\n  mode: critic\n", plugin, 1)
    (run / "config.yaml").write_text(config)
    assert report_main([str(tmp_path)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: {run}: mask._target_='no_such_pkg.Gate' cannot be imported"), line


@pytest.mark.slow
def test_report_cli_errors_in_one_line_when_there_is_nothing_to_report(tmp_path):
    proc = run_script("report.py", [str(tmp_path)], tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith("error: no completed run")
    with pytest.raises(ReportError, match="--gates sac/walker-walk/C"):
        write_run(tmp_path, "r", [1.0, 2.0])
        build([tmp_path], tmp_path / "report", gates=["sac/walker-walk/C"])


def test_the_figures_of_each_base_setting_are_linked_and_titled_by_what_sets_it_apart(tmp_path):
    """Two budgets of one algorithm: two Figure 1s, each named by its budget, both in report.md."""
    write_run(tmp_path, "short", [1.0, 2.0], overrides=("mask=none",))
    write_run(tmp_path, "long", [1.0, 2.0, 3.0], overrides=("mask=none", "total_frames=5000"))
    out = tmp_path / "report"
    report = build([tmp_path], out)
    figure1 = sorted(t for t in report.figures if t.startswith("Figure 1"))
    assert figure1 == [
        "Figure 1: SAC, `total_frames=3000`, mean over tasks",
        "Figure 1: SAC, `total_frames=5000`, mean over tasks",
    ]
    text = (out / "report.md").read_text()
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == [
        "figure1_sac_base1.png",
        "figure1_sac_base2.png",
        "tasks_sac_base1.png",
        "tasks_sac_base2.png",
    ]
    assert all(f"]({png})" in text for png in pngs)  # every figure written is linked
    aggregates = (out / "aggregates.md").read_text()
    assert "SAC, `total_frames=3000`:\n" in aggregates and "SAC, `total_frames=5000`:\n" in aggregates
    assert "|\nSAC" not in aggregates  # a blank line after each table: Markdown would run them together


def test_gates_are_checked_in_one_line_before_anything_is_written(tmp_path, capsys):
    write_run(tmp_path, "r", [1.0, 2.0])
    out = tmp_path / "report"
    for gates, message in (
        ("foo", "--gates foo: expected ALGO/TASK/VARIANT, e.g. sac/cartpole-balance/C"),
        ("sac/reacher-hard/C/x", "--gates sac/reacher-hard/C/x: expected ALGO/TASK/VARIANT"),
        ("sac/reacher-hard/ZZ", "--gates sac/reacher-hard/ZZ: no completed runs of that algo/task/variant"),
    ):
        assert report_main([str(tmp_path), "--gates", gates, "--out", str(out)]) == 2
        (line,) = capsys.readouterr().err.splitlines()
        assert line.startswith(f"error: {message}"), line
        assert not out.exists()  # no figures without their report.md


def test_min_evaluations_below_one_is_refused_when_the_arguments_are_parsed(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        report_main([str(tmp_path), "--min-evaluations", "0"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1].endswith("--min-evaluations must be >= 1, got 0")


def test_nothing_to_report_names_the_runs_left_out_and_why(tmp_path, capsys):
    run = write_run(tmp_path, "r", [1.0, 2.0])
    (run / "summary.json").write_text("{")
    assert report_main([str(run)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("error: no completed run with >= 2 evaluations"), line
    assert f"(1 left out: {run}: unreadable: JSONDecodeError: " in line


def test_rliable_aggregates_and_probability_of_improvement_by_hand(tmp_path):
    from absmask_rl.report.statistics import aggregates

    finals = {  # variant -> task -> final return of seeds 0, 1
        "critic": {"reacher-hard": [500.0, 600.0], "cheetah-run": [200.0, 200.0]},
        "none": {"reacher-hard": [100.0, 550.0], "cheetah-run": [200.0, 300.0]},
    }
    for mask, tasks in finals.items():
        for task, values in tasks.items():
            for seed, final in enumerate(values):
                write_run(
                    tmp_path,
                    f"{mask}-{task}-{seed}",
                    [0.0, final],
                    overrides=(f"mask={mask}", f"task={task}", f"seed={seed}"),
                )
    groups, _, _ = load([tmp_path])
    variants = {
        "SAC-C": [g for g in groups if g.variant == "C"],
        "SAC-D": [g for g in groups if g.variant == "D"],
    }
    rows = {r["variant"]: r for r in aggregates(variants, baseline="SAC-D", reps=200)}
    c = rows["SAC-C"]
    assert (c["tasks"], c["seeds"]) == (2, 2)
    # Scores /1000: 0.5, 0.6 (reacher), 0.2, 0.2 (cheetah). Mean 0.375; median (rliable's: of the
    # per-task means 0.55 and 0.2) 0.375; IQM: the middle half of the four, (0.2 + 0.5) / 2.
    assert c["mean"] == pytest.approx(0.375) and c["median"] == pytest.approx(0.375)
    assert c["iqm"] == pytest.approx(0.35) and c["optimality_gap"] == pytest.approx(0.625)
    assert c["mean_low"] <= c["mean"] <= c["mean_high"]
    # P(C > D): reacher 3 of 4 pairs; cheetah (0.2 vs 0.2: a half, 0.2 vs 0.3: 0) twice -> 1/4; mean 0.5.
    assert c["p_improvement_over_D"] == pytest.approx(0.5)
    assert rows["SAC-D"]["p_improvement_over_D"] is None
    # rliable resamples with numpy's global generator: the intervals are seeded all the same (the
    # same again, whatever that generator's state), and the caller's state is given back.
    np.random.seed(1)
    before = np.random.get_state()[1].copy()
    again = {r["variant"]: r for r in aggregates(variants, baseline="SAC-D", reps=200)}
    assert np.array_equal(np.random.get_state()[1], before)
    assert again == rows


@pytest.mark.slow
def test_a_parallel_sweep_with_a_failing_job_completes_and_reports(tmp_path):
    """joblib, 2 jobs at a time: 2 masks x seeds 0, 1 and -1 (a bad seed: those two jobs fail)."""
    sweep = tmp_path / "sweep"
    args = ["-m", "hydra/launcher=local", "hydra.launcher.n_jobs=2", "task=reacher-hard", "mask=none,critic"]
    args += ["seed=0,1,-1", *TINY, "total_frames=450", "eval.interval=150", f"hydra.sweep.dir={sweep}"]
    proc = run_script("run.py", args, tmp_path)
    assert proc.returncode == 1, proc.stderr[-3000:]  # the sweep ran to its end, then reports the failure
    assert "seed=-1 is invalid" in proc.stderr
    summaries = sorted(sweep.rglob("summary.json"))
    assert len(summaries) == 4 and all('"completed"' in p.read_text() for p in summaries)
    config = OmegaConf.load(summaries[0].parent / "config.yaml")
    assert config.num_threads == 1  # one torch thread per parallel job
    proc = run_script("report.py", [str(sweep)], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = sweep / "report"
    for name in ("figure1_sac.png", "tasks_sac.png", "returns.csv", "aggregates.csv", "report.md"):
        assert (out / name).exists(), name
    text = (out / "report.md").read_text()
    assert text.count("no summary.json: still running, or stopped before writing one") == 2
    assert "| sac | SAC-C | 1 | 2 |" in text  # two seeds of -C, with P(> -D)


@pytest.mark.slow
def test_the_slurm_preset_composes_for_submitit(tmp_path):
    proc = run_script("run.py", ["hydra/launcher=slurm", "--cfg", "hydra"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "SlurmLauncher" in proc.stdout and "cpus_per_task: 2" in proc.stdout
    assert "max_num_timeout: 20" in proc.stdout


@pytest.mark.slow
def test_a_bad_job_does_not_stop_a_sequential_sweep(tmp_path):
    """Hydra's basic launcher runs the jobs one after the other: the first one's bad seed fails it
    (a ConfigError, not an exit of the whole process), the second still runs. Run as a user runs
    it, without the suite's HYDRA_FULL_ERROR=1 (which re-raises config errors anyway)."""
    sweep = tmp_path / "sweep"
    args = ["-m", "task=reacher-hard", "seed=-1,0", *TINY, "total_frames=450", f"hydra.sweep.dir={sweep}"]
    proc = run_without_traceback(args, tmp_path)
    assert proc.returncode == 1 and "seed=-1 is invalid" in proc.stderr
    (summary,) = sweep.rglob("summary.json")
    assert '"completed"' in summary.read_text()


@pytest.mark.slow
def test_variants_that_differ_only_in_their_own_mask_keys_share_one_base_setting(tmp_path):
    runs = tmp_path / "sweep"
    for mask in ("none", "critic"):
        write_run(runs, mask, [1.0, 2.0], overrides=(f"mask={mask}",))
    report = build([runs], runs / "report")
    assert len(report.settings) == 2  # -D has no mask.init, -C has
    text = (runs / "report" / "report.md").read_text()
    assert "All runs share one base setting" in text
    assert not any("settings [" in title for title in report.figures)


def test_every_baseline_has_its_label_and_shares_the_methods_base_setting(tmp_path):
    methods = {
        "C": ("mask=critic",),
        "D": ("mask=none",),
        "STG-C": ("mask=stg",),
        "STG-AC": ("mask=stg", "mask.routing=separate"),
        "GL": ("mask=group_lasso",),
        "D+LN": ("mask=none", "algo.layer_norm=true"),
        "C+LN": ("mask=critic", "algo.layer_norm=true"),
        "DeepMDP": ("mask=none", "aux=deepmdp"),
        "DBC": ("mask=none", "aux=dbc"),
    }
    for label, overrides in methods.items():
        write_run(tmp_path, label, [1.0, 2.0], overrides=overrides)
    groups, _, _ = load([tmp_path])
    assert sorted(g.variant for g in groups) == sorted(methods)
    assert {g.variant: g.runs[0].path.name for g in groups} == {m: m for m in methods}
    assert len({g.runs[0].base_setting for g in groups}) == 1  # one figure compares them all
    report = build([tmp_path], tmp_path / "report")
    assert any("Figure 1" in title for title in report.figures)
