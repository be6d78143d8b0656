"""Experiment loggers through TorchRL's ``torchrl.record.loggers`` (``logger=`` config group).

``wandb`` runs offline by default (no account, no network; ``wandb sync`` uploads later) and
``logger.mode=online`` switches it on. Files go into the run directory: ``wandb/``,
``logs/scalars/<name>.csv`` or ``tensorboard/<run name>/events.out.tfevents.*``.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from torch.utils.tensorboard import SummaryWriter
from torchrl.record.loggers import CSVLogger, Logger, TensorboardLogger, WandbLogger

from absmask_rl.run import atomic

log = logging.getLogger(__name__)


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
            atomic.write_text(path, "".join(kept))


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
