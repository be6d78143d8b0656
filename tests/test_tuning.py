"""The baselines' tuning protocol: ``+experiment=tune_baselines`` composes every trial (each
baseline's one hyperparameter on a log-spaced grid, on tasks no reported comparison uses), the
choosing rule of :mod:`absmask_rl.report.tuning` (best mean final return, ties within one standard
error broken by AUROC) on known values, and a tiny sweep through ``run.py -m`` and ``report.py
--tuning`` end to end."""

from __future__ import annotations

import csv
import itertools
import json
import shutil
from collections import defaultdict

import numpy as np
import pytest
from hydra import compose
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf

from absmask_rl.report.results import Run
from absmask_rl.report.tuning import Trial, TuningError, choose, markdown, mean_se, tune, tuned_key
from absmask_rl.run.config import validate
from tests.conftest import CONF, TINY, compose_config, run_script
from tests.test_report import write_run

TUNING_TASKS = {"cartpole-swingup", "reacher-easy"}
METHODS = {"STG-C": "mask.lam", "GL": "mask.lam", "DBC": "aux.bisim_coef"}


def preset_hydra() -> DictConfig:
    compose_config()  # initialises Hydra on the project's config tree
    return compose(config_name="config", overrides=["+experiment=tune_baselines"], return_hydra_config=True)


def preset_axes() -> dict[str, list[str]]:
    """The preset's sweep, key -> values, expanded by Hydra's own override parser."""
    parser = OverridesParser.create()
    axes = {}
    for key, value in preset_hydra().hydra.sweeper.params.items():
        (override,) = parser.parse_overrides([f"{key}={value}"])
        axes[key] = list(override.sweep_string_iterator())
    return axes


def reported_tasks() -> set[str]:
    """The paper grid's tasks (the ``task`` presets) and every other preset's swept tasks."""
    tasks = {p.stem for p in (CONF / "task").glob("*.yaml")}
    for preset in (CONF / "experiment").glob("*.yaml"):
        if preset.stem != "tune_baselines":
            swept = OmegaConf.select(OmegaConf.load(preset), "hydra.sweeper.params.task")
            tasks |= set(str(swept).split(",")) if swept else set()
    return tasks


def test_the_preset_sweeps_every_trial_on_tuning_tasks_that_no_comparison_reports():
    axes = preset_axes()
    assert set(axes) == {"task", "+tune"}
    assert set(axes["task"]) == TUNING_TASKS and not TUNING_TASKS & reported_tasks()
    assert sorted(axes["+tune"]) == sorted(p.stem for p in (CONF / "tune").glob("*.yaml"))
    hydra_cfg = preset_hydra()
    assert "joblib" in hydra_cfg.hydra.launcher._target_  # one job per core, as baselines_small
    assert "${hydra:runtime.choices.tune}" in OmegaConf.to_container(hydra_cfg.hydra.sweep)["subdir"]


def test_every_trial_composes_to_its_method_at_its_value_with_the_stated_budget():
    axes = preset_axes()
    grids: dict[str, list[float]] = defaultdict(list)
    for trial, task in itertools.product(axes["+tune"], axes["task"]):
        cfg = compose_config(["+experiment=tune_baselines", f"+tune={trial}", f"task={task}"])
        validate(cfg)
        variant = Run(CONF, cfg, {}, np.array([]), np.array([])).variant
        assert variant in METHODS and tuned_key(variant) == METHODS[variant], trial
        value = float(OmegaConf.select(cfg, METHODS[variant]))
        assert trial.rsplit("_", 1)[1] == f"{value:.0e}".replace("e-0", "e-").replace("e+0", "e"), trial
        assert (cfg.algo.name, cfg.distractors.family, cfg.task.name) == ("sac", "paper", task)
        budget = (cfg.seed, cfg.batch_seeds, cfg.total_frames, cfg.algo.learning_starts)
        assert budget == (100, 5, 100_000, 10_000)
        assert cfg.resume is True and cfg.num_threads == 1
        if task == axes["task"][0]:
            grids[variant].append(value)
    assert set(grids) == set(METHODS)
    for variant, grid in grids.items():
        ratios = np.diff(np.log10(sorted(grid)))
        assert len(grid) >= 4 and np.allclose(ratios, ratios[0]) and ratios[0] > 0, (variant, grid)
    assert 1e-4 in grids["STG-C"] and 1e-4 in grids["GL"] and 0.5 in grids["DBC"]  # the defaults


def trial(
    value: float, returns: list[float], aurocs: tuple[float, ...] = (), task: str = "a", method: str = "STG-C"
) -> Trial:
    """A synthetic trial: one method at ``value`` on ``task``, with these seeds' results."""
    seeds = tuple(range(len(returns)))
    return Trial(method, "mask.lam", value, task, seeds, tuple(returns), tuple(aurocs))


def test_mean_and_standard_error():
    assert mean_se([90.0, 110.0]) == (100.0, 10.0)  # std (ddof 1) 14.14 / sqrt 2
    assert mean_se([7.0]) == (7.0, 0.0)


def test_the_best_mean_return_wins_when_no_other_value_is_within_one_standard_error():
    c = choose([trial(1e-4, [90, 110], (0.6, 0.6)), trial(1e-3, [80, 90], (1.0, 1.0)), trial(1e-2, [0, 2])])
    assert c.value == 1e-4 and c.tied == (1e-4,)
    assert "no other value within one s.e." in c.reason


def test_a_tie_within_one_standard_error_goes_to_the_higher_auroc():
    # 1e-4: 100 +- 10; 1e-3: 95, within one s.e., with the higher AUROC; 1e-2: 80, outside, AUROC 1.
    trials = [
        trial(1e-4, [90, 110], (0.6, 0.6)),
        trial(1e-3, [94, 96], (0.9, 0.8)),
        trial(1e-2, [79, 81], (1.0, 1.0)),
    ]
    c = choose(trials)
    assert c.value == 1e-3 and set(c.tied) == {1e-4, 1e-3}
    assert "highest AUROC" in c.reason
    # The same, but the best's AUROC is the higher: the best stays.
    c = choose([trial(1e-4, [90, 110], (0.95, 0.95)), *trials[1:]])
    assert c.value == 1e-4 and set(c.tied) == {1e-4, 1e-3}
    # A value without an AUROC loses a tie to one with it.
    c = choose([trial(1e-4, [90, 110]), *trials[1:]])
    assert c.value == 1e-3


def test_the_score_is_the_mean_over_tasks_and_a_value_missing_a_task_is_never_chosen():
    trials = [
        trial(1e-4, [100, 100], task="a"),
        trial(1e-4, [0, 0], task="b"),  # score 50
        trial(1e-3, [60, 60], task="a"),
        trial(1e-3, [60, 60], task="b"),  # score 60: the best over both tasks
        trial(1e-2, [900, 900], task="a"),  # not run on b
    ]
    c = choose(trials)
    assert c.value == 1e-3 and c.tasks == ("a", "b")
    missing = next(s for s in c.scores if s.value == 1e-2)
    assert missing.missing == ("b",) and not missing.complete
    both = next(s for s in c.scores if s.value == 1e-4)
    assert both.mean == 50 and both.se == 0


def test_choose_refuses_trials_of_two_methods_or_the_same_task_twice():
    with pytest.raises(TuningError, match="one method's trials"):
        choose([trial(1e-4, [1.0]), trial(1e-4, [1.0], method="GL")])
    with pytest.raises(TuningError, match="more than one trial on"):
        choose([trial(1e-4, [1.0]), trial(1e-4, [2.0])])


GOOD = [0.9, 0.8, 0.1, 0.2]  # tests.test_report's labels: two task inputs, then two distractors


def test_runs_are_read_grouped_by_value_and_task_and_mixed_budgets_are_refused(tmp_path):
    for task, value, seed in itertools.product(("reacher-hard", "cheetah-run"), (1e-4, 1e-3), (0, 1)):
        final = 10.0 + (50 if value == 1e-3 else 0) + seed
        overrides = ("mask=stg", f"mask.lam={value}", f"task={task}", f"seed={seed}")
        # The final evaluation, not the best: the first is higher.
        name = f"{task}-{value}-{seed}"
        write_run(tmp_path, name, [final + 100, final], overrides=overrides, gates=[GOOD] * 2)
    write_run(tmp_path, "critic", [0.0, 999.0])  # -C: not tuned, listed
    result = tune([tmp_path])
    (c,) = result.choices
    assert (c.method, c.key, c.value, c.tasks) == ("STG-C", "mask.lam", 1e-3, ("cheetah-run", "reacher-hard"))
    best = next(s for s in c.scores if s.value == 1e-3)
    assert best.mean == pytest.approx(60.5) and best.auroc == pytest.approx(1.0)
    assert result.ignored == {"C": 1}
    text = markdown(result)
    cells = "60.5 +- 0.5 (1.000) | 60.5 +- 0.5 (1.000) | 60.5 +- 0.4 | 1.000 | 2"
    assert f"| 0.001 | {cells} | **chosen** |" in text
    assert "seeds 0-1" in text and "3000 frames per seed" in text
    # A value at another sigma (a method's key), then another method at another budget: refused.
    sigma = ("mask=stg", "mask.lam=0.01", "mask.sigma=0.3")
    other = write_run(tmp_path, "sigma", [0.0, 1.0], overrides=sigma)
    with pytest.raises(TuningError, match=r"STG-C: its trials differ in more than mask.lam: .'mask.sigma'"):
        tune([tmp_path])
    shutil.rmtree(other)
    write_run(tmp_path, "longer", [0.0, 1.0], overrides=("mask=group_lasso", "total_frames=6000"))
    with pytest.raises(TuningError, match=r"the methods' trials differ in \['total_frames'\]"):
        tune([tmp_path])


def test_directories_without_a_tuned_method_are_one_line(tmp_path):
    write_run(tmp_path, "critic", [0.0, 1.0])
    with pytest.raises(TuningError, match=r"variants found: \['C'\]; tuned: STG-<routing>, GL, DBC"):
        tune([tmp_path])


TRIALS = ["stg_1e-3", "group_lasso_1e-3", "dbc_5e-1"]


@pytest.mark.slow
def test_a_tiny_tuning_sweep_runs_and_its_table_is_written(tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", "+experiment=tune_baselines", f"+tune={','.join(TRIALS)}", *TINY, "batch_seeds=2"]
    args += ["algo.hidden_sizes=[32,32]", "hydra.launcher.n_jobs=1", f"hydra.sweep.dir={sweep}"]
    proc = run_script("run.py", args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = sorted(p.name.split("_", 1)[1] for p in sweep.iterdir() if p.is_dir())
    assert jobs == sorted(f"{t}_{m}" for t in TUNING_TASKS for m in TRIALS)
    finals: dict[tuple[str, str], list[float]] = defaultdict(list)
    for path in sweep.rglob("summary.json"):
        summary = json.loads(path.read_text())
        finals[(path.parent.parent.name.split("_", 1)[1], summary["task"])].append(summary["final_return"])
    assert len(finals) == 6 and all(len(v) == 2 for v in finals.values())

    proc = run_script("report.py", [str(sweep), "--tuning"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "chosen: DBC aux.bisim_coef=0.5, GL mask.lam=0.001, STG-C mask.lam=0.001" in proc.stdout
    text = (sweep / "report" / "tuning.md").read_text()
    for heading in ("## DBC: `aux.bisim_coef`", "## GL: `mask.lam`", "## STG-C: `mask.lam`"):
        assert heading in text
    assert "| value | cartpole-swingup | reacher-easy | score | AUROC | seeds | |" in text
    assert text.count("**chosen**") == 3 and "seeds 100-101" in text
    with open(sweep / "report" / "tuning.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 9  # 3 methods x (2 tasks + their mean)
    method_of = {"STG-C": "stg_1e-3", "GL": "group_lasso_1e-3", "DBC": "dbc_5e-1"}
    for row in table:
        if row["task"] != "mean":
            expected = np.mean(finals[(f"{row['task']}_{method_of[row['method']]}", row["task"])])
            assert float(row["final_return"]) == pytest.approx(expected), row
            assert 0 <= float(row["gate_auroc"]) <= 1
