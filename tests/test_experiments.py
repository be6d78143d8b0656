"""The paper's grids as Hydra experiment presets (``python run.py -m +experiment=<name>``): every
job each preset sweeps composes to a config that passes validation, and the grids have the
paper's sizes. Sweep values are expanded with Hydra's own override parser, as its basic sweeper
expands them."""

from __future__ import annotations

import itertools

import pytest
from hydra import compose
from hydra.core.override_parser.overrides_parser import OverridesParser

from absmask_rl.run.cli import launcher_threads
from absmask_rl.run.config import validate
from tests.conftest import CONF, compose_config

# preset -> (jobs, runs: jobs x seeds per job, algo, distractor counts)
PRESETS = {
    "grid_sac": (60, 600, "sac", 40),
    "grid_sac_oracle": (12, 120, "sac", 0),
    "grid_td3": (60, 600, "td3", 40),
    "grid_td3_oracle": (12, 120, "td3", 0),
    "grid_ppo": (60, 600, "ppo", 40),
    "grid_ppo_oracle": (12, 120, "ppo", 0),
    "small_cpu": (4, 16, "sac", 40),
    "baselines_small": (16, 48, "sac", 40),  # 8 methods x 2 tasks, 3 seeds a job
    "distractor_families": (44, 132, "sac", 40),
    "distractor_scaling": (16, 80, "sac", (24, 72, 240, 720)),  # 1:1 .. 30:1 of 24 relevant inputs
    "tune_baselines": (24, 120, "sac", 40),  # 12 trials x 2 tuning tasks, 5 seeds a job
    "breakdown_map": (60, 180, "sac", (40, 45)),  # 2 tasks x 5 families x 3 ratios x 2 masks
}


SINGLE_RUNS = ("quickstart",)  # one run, no sweep: tests/test_startup.py runs it


def test_every_preset_is_tested():
    assert sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")) == sorted([*PRESETS, *SINGLE_RUNS])


@pytest.mark.parametrize("preset", SINGLE_RUNS)
def test_a_single_run_preset_is_a_valid_config(preset):
    validate(compose_config([f"+experiment={preset}"]))


def sweep_jobs(preset: str) -> list[list[str]]:
    compose_config()  # initialises Hydra on the project's config tree
    hydra_cfg = compose(config_name="config", overrides=[f"+experiment={preset}"], return_hydra_config=True)
    parser = OverridesParser.create()
    axes = []
    for key, value in hydra_cfg.hydra.sweeper.params.items():
        override = parser.parse_overrides([f"{key}={value}"])[0]
        axes.append([f"{key}={v}" for v in override.sweep_string_iterator()])
    return [list(combo) for combo in itertools.product(*axes)]


@pytest.mark.slow
@pytest.mark.parametrize("preset", list(PRESETS))
def test_every_job_of_a_preset_is_a_valid_config_of_the_paper_grid(preset):
    jobs, runs, algo, distractors = PRESETS[preset]
    combos = sweep_jobs(preset)
    assert len(combos) == jobs
    # Jobs that differ only in their seed share a config otherwise: each distinct one is composed once.
    distinct = {tuple(o for o in combo if not o.startswith("seed=")) for combo in combos}
    total_runs, variants = 0, set()
    for combo in sorted(distinct):
        cfg = compose_config([f"+experiment={preset}", *combo])
        validate(cfg)
        assert cfg.algo.name == algo and cfg.resume is True
        total = cfg.distractors.n_controllable + cfg.distractors.n_uncontrollable
        assert total in distractors if isinstance(distractors, tuple) else total == distractors
        total_runs += cfg.batch_seeds * len(combos) // len(distinct)
        variants.add(cfg.mask.mode)
    assert total_runs == runs
    if preset.startswith("grid_") and not preset.endswith("oracle"):
        tasks = {o for c in combos for o in c if o.startswith("task=")}
        assert len(tasks) == 12 and len(variants) == 5
    if preset.endswith("oracle"):
        assert variants == {"none"}
    if preset == "distractor_families":
        families = {o for c in combos for o in c if o.startswith("distractors=")}
        presets = {f"distractors={p.stem}" for p in (CONF / "distractors").glob("*.yaml") if p.stem != "none"}
        assert families == presets and variants == {"none", "critic"}
    if preset == "breakdown_map":
        counts = set()
        for combo in sorted(distinct):
            d = compose_config([f"+experiment={preset}", *combo]).distractors
            counts.add((d.family, d.n_controllable, d.n_uncontrollable))
        assert len(counts) == 15 and {(c, u) for _, c, u in counts} == {(20, 20), (5, 40), (40, 5)}


# launcher -> (cpus_per_task, gpus_per_node, torch threads per job); ray_cluster needs the ray extra
LAUNCHERS = {"local": (None, None, 1), "slurm": (2, None, 2), "slurm_per_core": (1, None, 1)}
LAUNCHERS["slurm_gpu"] = (4, 1, 4)


@pytest.mark.parametrize("launcher", sorted(LAUNCHERS))
def test_every_launcher_preset_composes_with_its_threads(launcher):
    compose_config()
    hydra_cfg = compose(
        config_name="config", overrides=[f"hydra/launcher={launcher}"], return_hydra_config=True
    ).hydra.launcher
    cpus, gpus, threads = LAUNCHERS[launcher]
    assert hydra_cfg.get("cpus_per_task") == cpus and hydra_cfg.get("gpus_per_node") == gpus
    assert launcher_threads(hydra_cfg) == threads


def test_every_launcher_preset_is_tested():
    presets = {p.stem for p in (CONF / "hydra" / "launcher").glob("*.yaml")}
    assert presets == {*LAUNCHERS, "ray_cluster"}
