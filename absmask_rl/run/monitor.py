"""What happens around the updates, shared by every training loop: progress bar, logging,
evaluation schedule and the per-evaluation records, for every seed of a seed batch.

Each seed has its own records (run directory) and logger; one progress bar shows the batch.
Frames are counted per seed (every seed collects the same number, in lockstep).

Reads of the agent's tensors happen only here, at a log row (every ``log_interval`` frames: loss
scalars, and has a seed diverged? Its agent is then frozen and the others train on,
:mod:`absmask_rl.algos.agent`; the run stops only when every seed has) and at an evaluation;
never between them (``bench/bench_syncs.py`` counts them). The collected batches it reads for
episode ends live on the CPU on every device.

Memory is flat in the length of a run: between two log rows the updates' metrics are summed in
place into one preallocated tensor of every metric (:class:`RunningMeans`), episode returns into two
numbers per seed. Keeping each update's metrics until the log row (as this module once did) cost
far more than their few bytes: every small tensor that outlives an update is allocated among the
update's large temporaries, and the C allocator can neither reuse nor return the heap pages
around it, so the resident set grew by ~80 KB per kept tensor (gigabytes per 8-seed process at
``log_interval=5000``) and fell back only when the log row freed them.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.record.loggers import Logger, TensorboardLogger, WandbLogger
from tqdm import tqdm

from absmask_rl.algos.agent import Agent
from absmask_rl.evaluation.evaluator import Evaluator, filmstrip
from absmask_rl.methods.base import Method
from absmask_rl.run import jobs
from absmask_rl.run.records import RunRecords, alpha_group_means, gate_auroc

log = logging.getLogger(__name__)


class RunningMeans:
    """Per-seed means of the updates' ``[K]`` metrics since the last :meth:`pop`: the names are
    those of the first update, and every update adds its metrics, stacked, to one float64 sum
    ``[metrics, K]`` allocated then, in place; memory does not depend on how many updates a log
    row averages, and an update costs two tensor ops whatever its number of metrics."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self._sums: torch.Tensor | None = None
        self.count = 0

    def add(self, metrics: TensorDictBase) -> torch.Tensor:
        """Add one update's ``metrics``; returns them stacked, ``[metrics, K]`` (in :attr:`names`'
        order)."""
        if self._sums is None:
            self.names = list(metrics.keys())
        stacked = torch.stack([metrics.get(name).detach() for name in self.names])
        if self._sums is None:
            self._sums = torch.zeros(stacked.shape, dtype=torch.float64, device=stacked.device)
        self._sums.add_(stacked)
        self.count += 1
        return stacked

    def pop(self) -> dict[str, list[float]]:
        """``{name: [mean of seed k, ...]}`` since the last pop (empty without updates); restarts."""
        if self.count == 0:
            return {}
        means = dict(zip(self.names, (self._sums / self.count).tolist(), strict=True))
        self._sums.zero_()
        self.count = 0
        return means


class TrainingMonitor:
    def __init__(
        self,
        cfg: DictConfig,
        agent: Agent,
        method: Method,
        labels: Sequence[str],
        evaluator: Evaluator | None,
        records: Sequence[RunRecords],
        loggers: Sequence[Logger | None],
    ) -> None:
        """``records`` and ``loggers``: one per seed; ``checkpoint(frames)``, set once the experiment
        is built, commits a checkpoint of the whole experiment after every evaluation; ``agent``:
        its ``actor`` is the policy evaluated, its ``health`` and ``freeze`` say and freeze the seeds
        that diverged."""
        self.policy: TensorDictModuleBase = agent.actor
        self.agent = agent
        self.checkpoint: Callable[[int], None] | None = None
        self.method = method
        self.labels = list(labels)
        self.evaluator = evaluator
        self.records = list(records)
        self.loggers = list(loggers)
        self.n_seeds = len(self.records)
        self.log_interval = cfg.log_interval
        self.eval_interval = cfg.eval.interval
        self.next_log = self.log_interval
        self.next_eval = None if self.eval_interval == "episode" else self.eval_interval
        self.last_eval_frame = -1
        self.last_eval_return = float("nan")
        self._means = RunningMeans()
        # The divergence check's host side: updates so far, (updates, frames) at the end of each
        # batch since the last check, and each seed's metrics of the update it stopped at.
        self._updates = 0
        self._batch_ends: list[tuple[int, int]] = []
        self._loss_names: list[str] = []
        self._loss_rows: torch.Tensor | None = None  # rows of the losses in the stacked metrics
        self._stop_losses: torch.Tensor | None = None  # [losses, K]
        # Training episodes since the last log row (sum, count) and since the last evaluation row.
        self._episode_sums = [[0.0, 0] for _ in range(self.n_seeds)]
        self._unevaluated_returns: list[list[float]] = [[] for _ in range(self.n_seeds)]
        self._clock = (time.perf_counter(), 0)
        self._fps = float("nan")
        self._desc = f"{self.n_seeds} seeds" if self.n_seeds > 1 else ""
        self.learning_starts = int(cfg.algo.get("learning_starts", 0))
        # The estimate is tqdm's moving average of recent speed (smoothing), so once learning
        # starts it follows the learning phase's speed, not the random warm-up's.
        self.bar = tqdm(
            total=cfg.total_frames,
            desc=self._phase_desc(0),
            unit="frame",
            dynamic_ncols=True,
            mininterval=1.0,
            smoothing=0.3,
        )

    @property
    def frames(self) -> int:
        """Frames collected so far by each seed."""
        return self.bar.n

    def add_update(self, metrics: TensorDictBase) -> None:
        """``metrics``: one update's ``[K]`` scalars (one per seed); summed, not kept."""
        stacked = self._means.add(metrics)
        self._updates += 1
        # on the device: the losses a seed stopped with, read at the check
        if self._loss_rows is None:  # their rows, as an index on the device: no copy per update
            self._loss_names = [name for name in self._means.names if name.startswith("loss")]
            rows = [self._means.names.index(name) for name in self._loss_names]
            self._loss_rows = torch.tensor(rows, dtype=torch.long, device=stacked.device)
        if self._loss_names:
            losses = stacked.index_select(0, self._loss_rows)
            if self._stop_losses is None:
                self._stop_losses = losses
            else:
                torch.where(self.agent.health.stopped_now, losses, self._stop_losses, out=self._stop_losses)

    def after_batch(self, data: TensorDictBase, frames: int) -> None:
        """``data``: the batch just collected (on CPU), ``[K, T]``: seeds, then time;
        ``frames``: collected so far by each seed. Last, a pending SIGTERM or SIGINT raises
        :class:`~absmask_rl.run.jobs.Interrupted` (after this batch's evaluation and
        checkpoint), so a loop stops cleanly without knowing about signals."""
        if not self._batch_ends or self._batch_ends[-1][0] != self._updates:
            self._batch_ends.append((self._updates, frames))
        done = data["next", "done"].reshape(self.n_seeds, -1)
        episode_ended = bool(done.any())
        if episode_ended:
            returns = data["next", "episode_reward"].reshape(self.n_seeds, -1)
            for k in range(self.n_seeds):
                if done[k].any():
                    ended = returns[k][done[k]].tolist()
                    self._episode_sums[k][0] += sum(ended)
                    self._episode_sums[k][1] += len(ended)
                    self._unevaluated_returns[k].extend(ended)
        if (self.bar.n < self.learning_starts) != (frames < self.learning_starts):
            self.bar.set_description_str(self._phase_desc(frames), refresh=False)
        self.bar.update(frames - self.bar.n)
        if frames >= self.next_log:
            self.log(frames)
            while self.next_log <= frames:
                self.next_log += self.log_interval
        if self.next_eval is None:
            # DMC episodes have a fixed length, so the seeds of a batch end theirs together.
            if episode_ended:
                self.evaluate(frames)
        elif frames >= self.next_eval:
            while self.next_eval <= frames:  # first: the checkpoint the evaluation commits holds it
                self.next_eval += self.eval_interval
            self.evaluate(frames)
        try:
            jobs.check_signals()
        except jobs.Interrupted:
            self._check_divergence()  # the checkpoint the interruption commits knows every stop
            raise

    def _phase_desc(self, frames: int) -> str:
        """The bar's label: the seeds, and ``warm-up`` during the random frames before learning."""
        warm = "warm-up (random actions)" if frames < self.learning_starts else ""
        return " ".join(x for x in (self._desc, warm) if x)

    def _check_divergence(self) -> None:
        """Freeze every seed that stopped since the last check (one line in the log each, with
        the frame and losses of the update it stopped at); when none is left training, stop the
        run. Called by every log row and evaluation (one host read each), and before an
        interruption's checkpoint; between them a stopped seed is held on the device
        (:class:`~absmask_rl.algos.agent.SeedHealth`)."""
        ends, self._batch_ends = self._batch_ends, []  # kept only until the next check
        health = self.agent.health
        newly = health.newly_diverged()
        if not newly:
            return
        stop = [] if self._stop_losses is None else self._stop_losses.tolist()
        losses = dict(zip(self._loss_names, stop, strict=True))
        for k, update in newly:
            frame = next(f for n, f in ends if n > update)  # the batch whose updates it stopped in
            seed_losses = {name: _json_number(values[k]) for name, values in losses.items()}
            self.agent.freeze(k, {"frame": frame, "losses": seed_losses})
            log.warning(
                "seed %d diverged at frame %d (a non-finite loss or gradient; its losses %s): its "
                "agent is frozen from there on, the other seeds train on",
                self.records[k].seed,
                frame,
                seed_losses,
            )
        if health.all_diverged():
            seeds = [r.seed for r in self.records]
            last = max(info["frame"] for info in health.diverged.values())
            raise FloatingPointError(f"every seed diverged (seeds {seeds}; the last at frame {last})")

    def evaluate(self, frames: int) -> None:
        """One row of each seed's ``evaluations.csv``: deterministic episodes on the evaluation env
        or, without an evaluator (``eval.source=training_episodes``), the training episodes
        completed since the previous row (no row for a seed if none completed). A state-conditioned
        mask's (``madi``) alpha is its mean gate over the evaluation's states (without an
        evaluator: over the batches sampled since the last training log)."""
        self._check_divergence()
        window = "train"
        if self.evaluator is not None:
            window = "eval"  # its record is empty: the previous evaluation's was reset once read
            with self.method.inside("recording", window):
                returns: list[torch.Tensor | None] = list(self.evaluator(self.policy))
            if self.evaluator.recorder is not None:
                self._write_videos(frames)
        else:
            returns = [torch.tensor(r) if r else None for r in self._unevaluated_returns]
            self._unevaluated_returns = [[] for _ in range(self.n_seeds)]
        alphas, spreads = _seen(*self.method.scores(window, reset=window == "eval"))
        means = []
        for k, seed_returns in enumerate(returns):
            if seed_returns is None:
                continue
            row = self.records[k].add_evaluation(
                frames,
                seed_returns,
                {n: a[k] for n, a in alphas.items()},
                {n: s[k] for n, s in spreads.items()},
            )
            self._log(
                k, {"eval/return_mean": row["return_mean"], "eval/return_std": row["return_std"]}, frames
            )
            means.append(row["return_mean"])
        if means:
            self.last_eval_frame = frames
            self.last_eval_return = sum(means) / len(means)
            self.bar.set_postfix(self._postfix(), refresh=False)
            if self.checkpoint is not None:
                self.checkpoint(frames)

    def _write_videos(self, frames: int) -> None:
        """Each seed's recorded episode as ``<run dir>/videos/eval_frame<frames>.mp4``, logged to
        wandb as a video and to TensorBoard as a strip of frames (it shows no mp4)."""
        recorder = self.evaluator.recorder
        for k, (records, logger) in enumerate(zip(self.records, self.loggers, strict=True)):
            if not recorder.frames[k]:
                continue
            path = recorder.write(k, records.run_dir / "videos" / f"eval_frame{frames}.mp4")
            if isinstance(logger, WandbLogger):
                import wandb  # imported by make_logger already

                video = wandb.Video(str(path), format="mp4")
                logger.experiment.log({"eval/video": video, "trainer/step": frames})
            elif isinstance(logger, TensorboardLogger):
                strip = filmstrip(recorder.frames[k])
                logger.experiment.add_images("eval/video", strip, global_step=frames, dataformats="NHWC")
        recorder.clear()

    def log(self, frames: int) -> None:
        self._check_divergence()
        means = self._means.pop()
        per_seed = [
            {f"train/{name}": values[k] for name, values in means.items()} for k in range(self.n_seeds)
        ]
        for k, sums in enumerate(self._episode_sums):
            if sums[1]:
                per_seed[k]["train/episode_return"] = sums[0] / sums[1]
                sums[:] = [0.0, 0]
        now, then = time.perf_counter(), self._clock
        fps = (frames - then[1]) / max(now - then[0], 1e-9)
        self._clock = (now, frames)
        # A state-conditioned mask: its mean gate (and spread) over the batches sampled since the last log.
        alphas, spreads = _seen(*self.method.scores("train", reset=True))
        spread_values = {name: s.tolist() for name, s in spreads.items()}
        for k in range(self.n_seeds):
            per_seed[k]["train/frames_per_s"] = fps
            for name, alpha in alphas.items():
                for group, value in alpha_group_means(alpha[k], self.labels).items():
                    if value is not None:
                        per_seed[k][f"mask/{name}/{group}"] = value
                auroc = gate_auroc(alpha[k], self.labels)
                if auroc is not None:
                    per_seed[k][f"mask/{name}/auroc"] = auroc
            for name, values in spread_values.items():
                per_seed[k][f"mask/{name}/spread"] = values[k]
            self._log(k, per_seed[k], frames)
        self._fps = fps
        self.bar.set_postfix(self._postfix(), refresh=False)

    def state_dict(self) -> dict:
        """The evaluation and logging schedule (a checkpoint's); pending per-update metrics are
        not kept: at the default intervals a checkpoint follows a log."""
        return {
            "frames": self.frames,
            "next_log": self.next_log,
            "next_eval": self.next_eval,
            "last_eval_frame": self.last_eval_frame,
            "last_eval_return": self.last_eval_return,
        }

    def load_state_dict(self, state: dict) -> None:
        self.next_log, self.next_eval = state["next_log"], state["next_eval"]
        self.last_eval_frame, self.last_eval_return = state["last_eval_frame"], state["last_eval_return"]
        # The bar starts where the run stopped, its rate counted from there (tqdm's ``initial``).
        self.bar.initial = self.bar.n = self.bar.last_print_n = state["frames"]
        self.bar.set_description_str(self._phase_desc(state["frames"]), refresh=False)
        self.bar.refresh()
        self._clock = (time.perf_counter(), state["frames"])

    def finish(self, frames: int) -> None:
        if self.last_eval_frame != frames:
            self.evaluate(frames)
        self.bar.close()

    def _postfix(self) -> dict[str, str]:
        """Speed and last evaluation return, each once known (a resumed run has no speed until
        its first log row)."""
        many = self.n_seeds > 1  # frames of all seeds together, and the seeds' mean evaluation return
        postfix = {}
        if not math.isnan(self._fps):
            postfix["fps"] = f"{self._fps:.0f}x{self.n_seeds}" if many else f"{self._fps:.0f}"
        if not math.isnan(self.last_eval_return):
            postfix["eval(mean)" if many else "eval"] = f"{self.last_eval_return:.1f}"
        return postfix

    def _log(self, k: int, scalars: dict[str, float], frames: int) -> None:
        logger = self.loggers[k]
        if logger is not None:
            for name, value in scalars.items():
                logger.log_scalar(name, value, step=frames)


def _seen(gates: dict, spreads: dict) -> tuple[dict, dict]:
    """The scores of :meth:`~absmask_rl.methods.base.Method.scores` that exist (a
    state-conditioned mask that has seen no state of the window has none)."""
    return (
        {n: g for n, g in gates.items() if g is not None},
        {n: s for n, s in spreads.items() if s is not None},
    )


def _json_number(value: float) -> float | str:
    """``value``, or its name (``"nan"``, ``"inf"``) where JSON has no number for it."""
    return value if math.isfinite(value) else str(value)
