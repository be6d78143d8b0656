"""Reading results back: the run directories below a sweep, as the one interface between training
and everything that reads it (the report, users' notebooks).

A run directory is any directory with a ``summary.json`` (single-seed runs and each ``seed<s>/``
of a seed batch alike; see :mod:`absmask_rl.run.records` for the files). Runs are grouped by
(algorithm, task, variant, setting): the *variant* is the paper's label of the mask mode (the
oracle, -O, is ``distractors`` with no inputs and ``mask=none``), and the *setting* is everything
else of the resolved config that could change a result (budget, distractors, hyperparameters,
evaluation protocol...), so runs of different settings are never averaged together: they form
separate groups whose differences the report names.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from absmask_rl.envs.distractors.family import family_name
from absmask_rl.methods.registry import MethodError, method_label
from absmask_rl.run import jobs
from absmask_rl.run.config import load_saved_config
from absmask_rl.run.jobs import link_error

VARIANTS = {  # mask mode -> the paper's label (Figure 1's suffixes)
    "oracle": "O",
    "none": "D",
    "actor": "A",
    "critic": "C",
    "separate": "AC",
    "shared": "shared",
    "madi": "M",
    "group_lasso": "GL",
}
AUX_VARIANTS = {"deepmdp": "DeepMDP", "dbc": "DBC"}  # aux.name -> label (an encoder, mask=none)
ORDER = [*VARIANTS.values(), *AUX_VARIANTS.values()]
# The keys that choose a method rather than a setting: they are in its label, so its runs share
# figures with the variants they are compared with.
METHOD_KEYS = ("algo.layer_norm",)


def variant_label(cfg: DictConfig) -> str:
    """The paper's label of a run's method (O, D, A, C, AC, shared, M) or a baseline's: ``GL``
    (group lasso), ``DeepMDP``, ``DBC``, ``STG-<routing>`` for stochastic gates (``STG-C``), and
    ``+LN`` for the LayerNorm networks (``D+LN``); a plugin's method: its class's label."""
    d = cfg.distractors
    oracle = cfg.mask.mode == "none" and d.n_controllable == 0 and d.n_uncontrollable == 0
    aux = OmegaConf.select(cfg, "aux.name", default="none")
    mode = "oracle" if oracle else cfg.mask.mode
    if mode == "stg":  # stochastic gates: labelled by their routing, STG-<routing>
        mode = cfg.mask.routing or "critic"
    label = AUX_VARIANTS.get(aux) or VARIANTS.get(mode) or method_label(cfg.mask)
    prefix = "STG-" if cfg.mask.get("gate", "sigmoid") == "stg" else ""
    return prefix + label + ("+LN" if cfg.algo.get("layer_norm", False) else "")


def variant_rank(label: str) -> tuple[int, str]:
    """Sort key of a variant label: the paper's order (:data:`ORDER`) of its base, then the label."""
    base = label.removeprefix("STG-").removesuffix("+LN")
    return (ORDER.index(base) if base in ORDER else len(ORDER), label)


# Keys that do not change what a run measures (or vary within a group by design).
NOT_SETTINGS = (
    "seed",
    "batch_seeds",
    "task",
    "logger",
    "log_interval",
    "resume",
    "device",
    "num_threads",
    "compile",
    "compile_mode",
)


@dataclass
class Run:
    """One seed's run directory, read."""

    path: Path
    config: DictConfig
    summary: dict
    frames: np.ndarray  # [n_evaluations]
    returns: np.ndarray  # [n_evaluations] mean evaluation return
    gates: dict[str, np.ndarray] = field(default_factory=dict)  # mask -> [n_evaluations, n_inputs]
    labels: list[str] = field(default_factory=list)
    probe: dict | None = None  # evaluate.py --probe's evaluate/evaluation.json, when there is one

    @property
    def diverged(self) -> bool:
        """Its agent went non-finite and was frozen (``summary.json``'s ``diverged`` frame)."""
        return self.summary.get("status") == "diverged"

    @property
    def family(self) -> str:
        """The distractor family (``conf/distractors/``, and what the run changed of it:
        :func:`~absmask_rl.envs.distractors.family.family_name`); ``-`` for the oracle."""
        return "-" if self.variant == "O" else family_name(self.config.distractors)

    @property
    def algo(self) -> str:
        return self.config.algo.name

    @property
    def backend(self) -> str:
        """``dmc`` or ``gym``: the task's backend."""
        return str(self.config.task.backend)

    @property
    def task(self) -> str:
        return self.config.task.name

    @property
    def seed(self) -> int:
        return int(self.config.seed)

    @property
    def variant(self) -> str:
        """The run's label (:func:`variant_label`)."""
        return variant_label(self.config)

    def _settings(self) -> dict[str, object]:
        cfg = OmegaConf.to_container(self.config, resolve=True)
        for key in NOT_SETTINGS:
            cfg.pop(key, None)
        cfg["mask"] = {k: v for k, v in cfg["mask"].items() if k != "mode"}  # mode: the variant
        if self.variant == "O":
            cfg.pop("distractors")  # none by definition
        return _flatten(cfg)

    @property
    def setting(self) -> str:
        """Everything of the config but the seed, the task, the mask mode and what does not change
        results, as sorted ``key=value`` lines: runs with equal settings may be averaged."""
        return "\n".join(f"{k}={v}" for k, v in sorted(self._settings().items()))

    @property
    def base_setting(self) -> str:
        """:attr:`setting` without the mask's and the distractors' keys: the runs whose variants
        are compared in one figure (the oracle with the distractor variants)."""
        kept = {
            k: v
            for k, v in self._settings().items()
            if not k.startswith(("mask.", "distractors.", "aux.")) and k not in METHOD_KEYS
        }
        return "\n".join(f"{k}={v}" for k, v in sorted(kept.items()))


def differences(settings: Sequence[str]) -> list[dict[str, str]]:
    """Per setting (:attr:`Run.setting` text), the ``key: value`` pairs in which the settings
    differ (``(absent)`` where a setting lacks the key)."""
    parsed = [dict(line.split("=", 1) for line in s.splitlines()) for s in settings]
    keys = sorted(set().union(*parsed))
    differ = [k for k in keys if len({p.get(k) for p in parsed}) > 1]
    return [{k: p.get(k, "(absent)") for k in differ} for p in parsed]


def _flatten(d: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def read_run(path: Path) -> Run:
    """The run in ``path`` (a directory with ``summary.json``, ``config.yaml`` and
    ``evaluations.csv``)."""
    path = Path(path)
    linked = link_error(path)
    if linked is not None:  # a link could point the report at any file: the run is left out
        raise ValueError(linked)
    summary = json.loads((path / "summary.json").read_text())
    config = load_saved_config(path / "config.yaml")
    jobs.load_plugins(config.get("plugins"))  # a plugin's method names its own label
    try:
        variant_label(config)  # a method class named by import path, which names its label
    except MethodError as e:  # never a run filed under a label that is not its method's
        raise jobs.PluginError(f"{path}: {e}") from e
    with open(path / "evaluations.csv", newline="") as f:
        header, *rows = list(csv.reader(f)) or [[]]
    columns = {c: [r[i] for r in rows] for i, c in enumerate(header)}
    frames = np.array([int(x) for x in columns.get("frame", [])], dtype=np.int64)
    returns = np.array([float(x) for x in columns.get("return_mean", [])])
    gates: dict[str, list[str]] = {}  # mask -> its inputs' labels, from the alpha/<mask>/<label> columns
    for c in header:
        if c.startswith("alpha/"):
            mask, label = c.removeprefix("alpha/").split("/", 1)
            gates.setdefault(mask, []).append(label)
    labels = next(iter(gates.values()), [])
    gate_values = {  # [n_evaluations, n_inputs]
        mask: np.array([[float(x) for x in columns[f"alpha/{mask}/{label}"]] for label in names]).T.copy()
        for mask, names in gates.items()
    }
    probe_path = path / "evaluate" / "evaluation.json"
    probe = json.loads(probe_path.read_text()) if probe_path.exists() else None
    if probe is not None and probe.get("sensitivity") is None:
        probe = None  # an evaluation without --probe
    return Run(path, config, summary, frames, returns, gate_values, list(labels), probe)


def find_runs(dirs: list[Path], skip: Path | None = None) -> list[Path]:
    """Every run directory below ``dirs`` (those with a ``summary.json``), sorted; none below
    ``skip`` (the report's own output)."""
    found = set()
    for d in dirs:
        d = Path(d)
        if not d.exists():
            raise FileNotFoundError(f"{d} does not exist")
        for summary in d.rglob("summary.json"):
            if skip is None or Path(skip).resolve() not in summary.resolve().parents:
                found.add(summary.parent)
    return sorted(found)


def find_unstarted(dirs: list[Path], skip: Path | None = None) -> list[Path]:
    """Directories below ``dirs`` where a run should have a ``summary.json`` and has none: Hydra
    job directories (with ``.hydra/``) without any, and run directories (a seed's saved
    ``config.yaml``) without their own. Jobs still running, or that stopped before writing one
    (a bad config, an error while building the experiment, a SIGKILL, a full disk)."""
    found = set()
    for d in dirs:
        candidates = [h.parent for h in Path(d).rglob(".hydra")]
        candidates += [c.parent for c in Path(d).rglob("config.yaml") if c.parent.name != ".hydra"]
        for job in candidates:
            if skip is not None and Path(skip).resolve() in job.resolve().parents:
                continue
            if (job / "config.yaml").exists() and ".hydra" not in job.parts:
                if not (job / "summary.json").exists():
                    found.add(job)
            elif not any(job.glob("seed*/config.yaml")) and not any(job.rglob("summary.json")):
                found.add(job)  # stopped before its seeds' directories were written
    return sorted(found)


@dataclass
class Group:
    """The runs of one (algo, task, variant, setting), one per seed."""

    algo: str
    task: str
    variant: str
    setting: int  # index into the report's list of distinct settings
    runs: list[Run]

    @property
    def seeds(self) -> list[int]:
        return [r.seed for r in self.runs]

    def run(self, seed: int) -> Run:
        """The run of ``seed``."""
        return next(r for r in self.runs if r.seed == seed)

    @property
    def family(self) -> str:
        return self.runs[0].family

    @property
    def backend(self) -> str:
        return self.runs[0].backend


# A diverged seed (its agent went non-finite and was frozen; :mod:`absmask_rl.algos.agent`)
# is reported with the returns its frozen policy was evaluated to, never dropped.
REPORTED = ("completed", "diverged")


@dataclass
class Excluded:
    path: Path
    reason: str


def load(dirs: list[Path], min_evaluations: int = 2, skip: Path | None = None):
    """``(groups, settings, excluded)``: the completed (and diverged) runs below ``dirs`` grouped
    by (algo, task, variant, setting); ``settings`` lists the distinct settings (a group's
    ``setting`` indexes it); ``excluded`` names every run left out and why (a job that never
    started, unreadable, neither completed nor diverged, too few evaluations, a seed twice in one
    group)."""
    runs: list[Run] = []
    excluded = [
        Excluded(job, "no summary.json: still running, or stopped before writing one (see its run.log)")
        for job in find_unstarted(dirs, skip)
    ]
    for path in find_runs(dirs, skip):
        try:
            run = read_run(path)
        except (OSError, ValueError, KeyError) as e:
            excluded.append(Excluded(path, f"unreadable: {type(e).__name__}: {e}"))
            continue
        status = run.summary.get("status")
        if status not in REPORTED:
            error = run.summary.get("error")
            excluded.append(Excluded(path, f"status {status}" + (f" ({error})" if error else "")))
        elif len(run.frames) < min_evaluations:
            excluded.append(Excluded(path, f"{len(run.frames)} evaluations (< {min_evaluations})"))
        else:
            runs.append(run)
    settings = list(dict.fromkeys(run.setting for run in runs))  # in order of first appearance
    by_key: dict[tuple, list[Run]] = {}
    for run in runs:
        key = (run.algo, run.task, run.variant, settings.index(run.setting))
        group = by_key.setdefault(key, [])
        twin = next((r for r in group if r.seed == run.seed), None)
        if twin is not None:
            excluded.append(Excluded(run.path, f"seed {run.seed} twice in {key[:3]}; kept {twin.path}"))
            continue
        group.append(run)
    groups = [Group(*key, sorted(rs, key=lambda r: r.seed)) for key, rs in sorted(by_key.items())]
    return groups, settings, excluded
