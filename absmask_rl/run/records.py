"""The run-directory contract: the files every run writes, read later by sweep aggregation, and
the experiment loggers beside them.

Files (``SCHEMA_VERSION`` 6; documented in ``docs/run-directory.md``, changed only with a version
bump; a release reads its own version only):

- ``config.yaml``: the resolved Hydra config.
- ``evaluations.csv``: one row per evaluation, written as soon as it happens (a crash keeps it):
  ``frame, wall_time_s, episodes, return_mean, return_std, return_min, return_max`` then one column
  ``alpha/<mask>/<label>`` per mask and input dimension (no alpha columns for ``mask=none``), and
  for a state-conditioned mask (``madi``) ``gate_spread/<mask>`` (the gates' spread across states),
  then ``alpha_mean/<mask>/<group>``: each mask's mean gate over every input group present
  (relevant, controllable, uncontrollable, redundant, mixed) and over all distractors
  (``distractor``), so a family whose distractor gates stay near their start shows even where the
  AUROC is high because the relevant gates rose.
- ``summary.json``: final and best evaluation return, final alpha per label, mean alpha per input
  group, the final gates' relevant-vs-distractor AUROC, the input sensitivity of the policy and
  critics at the end (``input_sensitivity``, :mod:`absmask_rl.evaluation.sensitivity`), wall
  time, frames/s and the run's status
  (``completed``, ``failed``, ``interrupted``, or ``diverged``: a seed whose agent went
  non-finite and was frozen, with ``diverged: {frame, losses}``).
- ``checkpoint.pt`` (and the job's ``job_state.pt`` and ``replay/``): see
  :mod:`absmask_rl.run.checkpoint`.

Experiment loggers go through TorchRL's ``torchrl.record.loggers`` (``logger=`` config group).
``wandb`` runs offline by default (no account, no network; ``wandb sync`` uploads later) and
``logger.mode=online`` switches it on. Files go into the run directory: ``wandb/``,
``logs/scalars/<name>.csv`` or ``tensorboard/<run name>/events.out.tfevents.*``.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor
from torch.utils.tensorboard import SummaryWriter
from torchrl.record.loggers import CSVLogger, Logger, TensorboardLogger, WandbLogger

from absmask_rl.envs.distractors.family import family_name, limit_of, structure_of
from absmask_rl.envs.distractors.transform import input_groups, is_distractor, label_group
from absmask_rl.run.jobs import write_bytes, write_text

log = logging.getLogger(__name__)

SCHEMA_VERSION = 6  # of the whole run directory: these files, the checkpoint's and the replay's
EVAL_COLUMNS = ("frame", "wall_time_s", "episodes", "return_mean", "return_std", "return_min", "return_max")


def save_config(cfg: DictConfig, run_dir: Path) -> None:
    write_text(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))


def distractor_summary(d: DictConfig) -> dict:
    """The family, its block kinds and counts, and ``limit``: why it is a limit case (``None``:
    a case an input mask should solve)."""
    st = structure_of(d)
    return {
        "family": family_name(d),  # paper+uncontrollable=lorenz where a kind was overridden
        "n_controllable": d.n_controllable,
        "n_uncontrollable": d.n_uncontrollable,
        "controllable": st["controllable"],
        "uncontrollable": st["uncontrollable"],
        "projection": st["projection"],
        "reward_coupling": st["reward_coupling"],
        "limit": limit_of(st["uncontrollable"], st["projection"], st["reward_coupling"]),
    }


def alpha_group_means(alpha: Tensor, labels: Sequence[str]) -> dict[str, float | None]:
    """Mean gate over the relevant, controllable and uncontrollable inputs and over all distractor
    inputs (None: empty), plus the ``redundant`` and ``mixed`` groups of the families that have them."""
    values = alpha.detach().cpu().tolist()
    return {
        g: sum(values[i] for i in idx) / len(idx) if idx else None for g, idx in input_groups(labels).items()
    }


def gate_auroc(alpha: Tensor, labels: Sequence[str]) -> float | None:
    """How well the gates separate relevant inputs from distractors: the probability that a
    relevant input's gate exceeds a distractor's (ties count half), i.e. the area under the ROC
    curve of the gate as a relevant-vs-distractor score; 1 is a perfect mask, 0.5 no better than
    chance. ``None`` without relevant inputs or without distractors. Computed as the Mann-Whitney
    U statistic over the number of (relevant, distractor) pairs (scipy)."""
    values = alpha.detach().cpu().double().numpy()
    relevant = [v for v, label in zip(values, labels, strict=True) if label_group(label) == "relevant"]
    distractor = [v for v, label in zip(values, labels, strict=True) if is_distractor(label)]
    if not relevant or not distractor:
        return None
    from scipy.stats import mannwhitneyu  # here: scipy.stats costs every run.py 0.5 s at import

    u = mannwhitneyu(relevant, distractor, alternative="two-sided").statistic
    return float(u) / (len(relevant) * len(distractor))


class RunRecords:
    """Writes ``evaluations.csv`` and ``summary.json`` into ``run_dir``.

    ``resume_frame``: a resumed run keeps the rows up to that frame (a checkpoint's), drops the
    ones written after it (they are made again) and continues the wall clock from ``wall_time_s``.
    """

    def __init__(
        self,
        run_dir: Path,
        labels: Sequence[str],
        mask_names: Sequence[str],
        seed: int = 0,
        spread_names: Sequence[str] = (),
        resume_frame: int | None = None,
        wall_time_s: float = 0.0,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.seed = seed
        self.labels = list(labels)
        self.mask_names = list(mask_names)
        self.spread_names = list(spread_names)
        self.groups = [g for g, idx in input_groups(self.labels).items() if idx]  # those with inputs
        self.start = time.perf_counter() - wall_time_s
        self.final_alphas: dict[str, Tensor] = {}
        self.final_spreads: dict[str, float] = {}
        columns = (
            list(EVAL_COLUMNS)
            + [f"alpha/{m}/{label}" for m in self.mask_names for label in self.labels]
            + [f"gate_spread/{m}" for m in self.spread_names]
            + [f"alpha_mean/{m}/{g}" for m in self.mask_names for g in self.groups]
        )
        kept = self._rows_until(resume_frame, columns) if resume_frame is not None else []
        # The header and the rows kept from before a resume are written atomically (a crash here
        # must not lose the rows up to the checkpoint), then every evaluation appends its row.
        text = io.StringIO()
        csv.writer(text).writerows([columns, *([row[c] for c in columns] for row in kept)])
        write_text(self.run_dir / "evaluations.csv", text.getvalue())
        self._file = open(self.run_dir / "evaluations.csv", "a", newline="")
        self._writer = csv.writer(self._file)
        self.evaluations: list[dict[str, float]] = [{c: float(row[c]) for c in EVAL_COLUMNS} for row in kept]
        if kept:
            last = kept[-1]
            self.final_alphas = {
                m: torch.tensor([float(last[f"alpha/{m}/{label}"]) for label in self.labels])
                for m in self.mask_names
            }
            self.final_spreads = {m: float(last[f"gate_spread/{m}"]) for m in self.spread_names}

    def _rows_until(self, frame: int, columns: list[str]) -> list[dict[str, str]]:
        path = self.run_dir / "evaluations.csv"
        if not path.exists():
            return []
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames != columns:
                raise ValueError(f"{path} has other columns than this run writes; it cannot be resumed")
            return [row for row in reader if int(row["frame"]) <= frame]

    def committed_bytes(self) -> torch.Tensor:
        """``evaluations.csv`` as written so far (flushed), as bytes for a checkpoint."""
        self._file.flush()
        return torch.from_numpy(
            np.frombuffer((self.run_dir / "evaluations.csv").read_bytes(), np.uint8).copy()
        )  # torch.frombuffer refuses an empty buffer

    @property
    def wall_time(self) -> float:
        return time.perf_counter() - self.start

    def add_evaluation(
        self,
        frame: int,
        returns: Tensor,
        alphas: Mapping[str, Tensor],
        spreads: Mapping[str, Tensor] | None = None,
    ) -> dict[str, float]:
        """``alphas``: ``[n_inputs]`` per mask; ``spreads``: a scalar per state-conditioned mask."""
        returns = returns.detach().double().cpu()
        row = {
            "frame": frame,
            "wall_time_s": round(self.wall_time, 3),
            "episodes": returns.numel(),
            "return_mean": returns.mean().item(),
            "return_std": returns.std(unbiased=False).item(),
            "return_min": returns.min().item(),
            "return_max": returns.max().item(),
        }
        self.evaluations.append(row)
        self.final_alphas = {m: a.detach().cpu() for m, a in alphas.items()}
        alpha_values = [v for m in self.mask_names for v in self.final_alphas[m].tolist()]
        spreads = spreads or {}
        self.final_spreads = {m: float(spreads[m]) for m in self.spread_names}
        spread_values = [self.final_spreads[m] for m in self.spread_names]
        means = {m: alpha_group_means(self.final_alphas[m], self.labels) for m in self.mask_names}
        mean_values = [means[m][g] for m in self.mask_names for g in self.groups]
        self._writer.writerow([row[c] for c in EVAL_COLUMNS] + alpha_values + spread_values + mean_values)
        self._file.flush()
        return row

    def write_summary(
        self,
        cfg: DictConfig,
        frames: int,
        status: str,
        error: str | None = None,
        diverged: dict | None = None,
        sensitivity: dict | None = None,
    ) -> dict:
        """``diverged``: the seed's divergence (``{"frame", "losses"}``), which makes its status
        ``diverged`` whatever became of the job; ``sensitivity``: its input sensitivity at the end
        of training (:func:`absmask_rl.evaluation.sensitivity.agent_sensitivity`)."""
        returns = [e["return_mean"] for e in self.evaluations]
        wall = self.wall_time
        summary = {
            "schema_version": SCHEMA_VERSION,
            "status": "diverged" if diverged is not None else status,
            "error": error,
            "diverged": diverged,
            "algo": cfg.algo.name,
            "task": cfg.task.name,
            "mask": cfg.mask.mode,
            "distractors": distractor_summary(cfg.distractors),
            "seed": cfg.seed,
            "frames": frames,
            "evaluations": len(returns),
            "final_return": returns[-1] if returns else None,
            "best_return": max(returns) if returns else None,
            "final_alpha": {
                m: dict(zip(self.labels, a.tolist(), strict=True)) for m, a in self.final_alphas.items()
            },
            "alpha_group_mean": {m: alpha_group_means(a, self.labels) for m, a in self.final_alphas.items()},
            "gate_auroc": {m: gate_auroc(a, self.labels) for m, a in self.final_alphas.items()},
            "final_gate_spread": dict(self.final_spreads),
            "input_sensitivity": sensitivity,
            "wall_time_s": round(wall, 3),
            "frames_per_s": frames / wall if wall > 0 else None,
        }
        write_text(self.run_dir / "summary.json", json.dumps(summary, indent=2))
        return summary

    def close(self) -> None:
        self._file.close()


def check_evaluations(run_dir: Path, saved: torch.Tensor) -> str | None:
    """Before a resume touches it: ``run_dir``'s ``evaluations.csv`` is made exactly the bytes its
    checkpoint committed (``saved``). Whatever follows them (rows a stopped run wrote after the
    checkpoint, a torn row, a copied one) is dropped; a file that is missing or differs within
    them is rebuilt from the checkpoint's copy. Returns the one line saying what was done
    (``None``: nothing)."""
    path = Path(run_dir) / "evaluations.csv"
    committed = saved.numpy().tobytes()
    rows = max(0, committed.count(b"\n") - 1)
    data = path.read_bytes() if path.exists() else None
    if data == committed:
        return None
    write_bytes(path, committed)
    if data is not None and data.startswith(committed):
        extra = data[len(committed) :]
        lines = extra.count(b"\n") + (not extra.endswith(b"\n"))
        return (
            f"{path}: dropped {lines} line(s) after the checkpoint's {rows} evaluation rows (written "
            "after it, torn or copied): the resumed run writes its own again"
        )
    state = "missing" if data is None else "damaged (it differs from the checkpoint's copy)"
    return f"{path} was {state}: rebuilt from the checkpoint ({rows} evaluation rows)"


def make_logger(
    cfg: DictConfig,
    run_dir: Path,
    exp_name: str,
    batch: int = 1,
    wandb_id: str | None = None,
    resume_frame: int | None = None,
) -> Logger | None:
    """One seed's logger, writing into its run directory. In a seed batch (``batch > 1``) every
    seed is its own wandb run, all runs of a job in one wandb group (``logger.group``, or the
    job's name without the seed). ``wandb_id``: a resumed run continues that wandb run (offline,
    wandb writes a second ``offline-run-*`` directory with the same id; ``wandb sync`` both).
    ``resume_frame``: TensorBoard hides the events a lost process logged after that checkpoint
    (``SummaryWriter(purge_step=...)``), since the resumed run logs those frames again."""
    logger = cfg.logger
    if logger.backend == "none":
        return None
    if logger.backend == "csv":
        return CSVLogger("logs", log_dir=str(run_dir))
    if logger.backend == "tensorboard":
        tb = TensorboardLogger(exp_name, log_dir=str(Path(run_dir) / "tensorboard"))
        if resume_frame is not None:  # TorchRL's logger has no purge_step: reopen its writer with one
            log_dir = tb.experiment.log_dir
            tb.experiment.close()
            tb.experiment = SummaryWriter(log_dir, purge_step=resume_frame + 1)
        return tb
    import wandb  # here: it costs every run.py 0.7 s at import, whatever its logger

    batched = {} if wandb_id is None else {"id": wandb_id, "resume": "allow"}
    if batch > 1:
        job = f"{cfg.algo.name}-{cfg.task.name}-{cfg.mask.mode}"
        batched |= {"reinit": "create_new", "group": logger.group or job}
    return WandbLogger(
        exp_name,
        offline=logger.mode == "offline",
        save_dir=str(run_dir),
        project=logger.project,
        **({"group": logger.group} | batched),
        config=OmegaConf.to_container(cfg, resolve=True),
        log_env_packages=False,
        settings=wandb.Settings(silent=not logger.verbose),
    )


def truncate_csv_logs(run_dir: Path, frame: int) -> None:
    """Drop the CSV logger's rows after ``frame`` (a resumed run logs them again), and any row a
    crash or an edit damaged (not ``<frame>,<number>``), said once per file in the log."""
    for path in (Path(run_dir) / "logs" / "scalars").rglob("*.csv"):
        lines = path.read_text(errors="replace").splitlines(keepends=True)
        rows = [(_log_row_frame(line), line) for line in lines]
        kept = [line for f, line in rows if f is not None and f <= frame]
        damaged = sum(f is None for f, _ in rows)
        if damaged:
            log.warning("%s: %d damaged rows dropped (they are not <frame>,<value>)", path, damaged)
        if len(kept) != len(lines):
            write_text(path, "".join(kept))


def _log_row_frame(line: str) -> int | None:
    """The frame of a CSV logger row ``<frame>,<value>\n``; ``None`` for a damaged row."""
    parts = line.rstrip("\n").split(",")
    try:
        float(parts[1])
        return int(parts[0]) if len(parts) == 2 and line.endswith("\n") else None
    except (ValueError, IndexError):
        return None


def close_logger(logger: Logger | None) -> None:
    """Flush and close the backend (wandb needs ``finish`` to write its offline run; TensorBoard's
    writer buffers events until it is closed)."""
    if isinstance(logger, WandbLogger):
        logger.experiment.finish()
    elif isinstance(logger, TensorboardLogger):
        logger.experiment.close()
