"""What happens around the updates, shared by every training loop: progress bar, logging,
evaluation schedule and the per-evaluation records, for every seed of a seed batch.

Each seed has its own records (run directory) and logger; one progress bar shows the batch.
Frames are counted per seed (every seed collects the same number, in lockstep).

Host syncs happen only here: one per collected batch (is the last update's loss finite? a NaN
must stop the run before a NaN policy acts in the env), one per ``log_interval`` frames (loss
scalars) and at evaluations; never per update.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.record.loggers import Logger
from tqdm import tqdm

from absmask_rl.evaluation import Evaluator
from absmask_rl.modules.mask import MaskRouting
from absmask_rl.records import RunRecords, alpha_group_means, gate_auroc


class TrainingMonitor:
    def __init__(
        self,
        cfg: DictConfig,
        policy: TensorDictModuleBase,
        masks: MaskRouting,
        labels: Sequence[str],
        evaluator: Evaluator | None,
        records: Sequence[RunRecords],
        loggers: Sequence[Logger | None],
        checkpoint: Callable[[int], None] | None = None,
    ) -> None:
        """``records`` and ``loggers``: one per seed; ``checkpoint(frames)`` commits a checkpoint of
        the whole experiment, after every evaluation; ``policy`` is the one evaluated."""
        self.policy = policy
        self.checkpoint = checkpoint
        self.masks = masks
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
        self._updates: list[TensorDictBase] = []
        self._episode_returns: list[list[torch.Tensor]] = [[] for _ in range(self.n_seeds)]
        self._unevaluated_returns: list[list[torch.Tensor]] = [[] for _ in range(self.n_seeds)]
        self._clock = (time.perf_counter(), 0)
        self._fps = float("nan")
        desc = f"{self.n_seeds} seeds" if self.n_seeds > 1 else None
        self.bar = tqdm(total=cfg.total_frames, desc=desc, unit="frame", dynamic_ncols=True, mininterval=1.0)

    @property
    def frames(self) -> int:
        """Frames collected so far by each seed."""
        return self.bar.n

    def add_update(self, metrics: TensorDictBase) -> None:
        """``metrics``: one update's ``[K]`` scalars (one per seed)."""
        self._updates.append(metrics)

    def after_batch(self, data: TensorDictBase, frames: int) -> None:
        """``data``: the batch just collected (on CPU), ``[K, T]``: seeds, then time;
        ``frames``: collected so far by each seed."""
        if self._updates:
            self._check_finite(self._updates[-1], frames)
        done = data["next", "done"].reshape(self.n_seeds, -1)
        episode_ended = bool(done.any())
        if episode_ended:
            returns = data["next", "episode_reward"].reshape(self.n_seeds, -1)
            for k in range(self.n_seeds):
                if done[k].any():
                    self._episode_returns[k].append(returns[k][done[k]])
                    self._unevaluated_returns[k].append(returns[k][done[k]])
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

    def _check_finite(self, metrics: TensorDictBase, frames: int) -> None:
        losses = torch.stack([v.float() for k, v in metrics.items() if k.startswith("loss")])
        finite = torch.isfinite(losses).all(0)
        if not bool(finite.all()):
            bad_seeds = [self.records[k].seed for k in range(self.n_seeds) if not finite[k]]
            bad = {k: v.tolist() for k, v in metrics.items() if k.startswith("loss")}
            raise FloatingPointError(f"non-finite training loss at frame {frames} (seed {bad_seeds}): {bad}")

    def evaluate(self, frames: int) -> None:
        """One row of each seed's ``evaluations.csv``: deterministic episodes on the evaluation env
        or, without an evaluator (``eval.source=training_episodes``), the training episodes
        completed since the previous row (no row for a seed if none completed). A state-conditioned
        mask's (``madi``) alpha is its mean gate over the evaluation's states (without an
        evaluator: over the batches sampled since the last training log)."""
        window = "train"
        if self.evaluator is not None:
            window = "eval"
            self.masks.reset_records(window)
            with self.masks.recording(window):
                returns: list[torch.Tensor | None] = list(self.evaluator(self.policy))
        else:
            returns = [torch.cat(r) if r else None for r in self._unevaluated_returns]
            for r in self._unevaluated_returns:
                r.clear()
        alphas, spreads = self.masks.alphas(window), self.masks.spreads(window)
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

    def log(self, frames: int) -> None:
        per_seed: list[dict[str, float]] = [{} for _ in range(self.n_seeds)]
        if self._updates:
            means = torch.stack(self._updates).apply(lambda x: x.float().mean(0), batch_size=[])
            values = {k: v.tolist() for k, v in means.items()}
            for k in range(self.n_seeds):
                per_seed[k].update({f"train/{name}": v[k] for name, v in values.items()})
            self._updates.clear()
        for k, returns in enumerate(self._episode_returns):
            if returns:
                per_seed[k]["train/episode_return"] = torch.cat(returns).mean().item()
                returns.clear()
        now, then = time.perf_counter(), self._clock
        fps = (frames - then[1]) / max(now - then[0], 1e-9)
        self._clock = (now, frames)
        # A state-conditioned mask: its mean gate (and spread) over the batches sampled since the last log.
        alphas, spreads = self.masks.alphas("train"), self.masks.spreads("train")
        self.masks.reset_records("train")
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
        self.bar.n = self.bar.last_print_n = state["frames"]  # the bar starts where the run stopped
        self.bar.refresh()
        self._clock = (time.perf_counter(), state["frames"])

    def finish(self, frames: int) -> None:
        if self.last_eval_frame != frames:
            self.evaluate(frames)
        self.bar.close()

    def _postfix(self) -> dict[str, str]:
        postfix = {"fps": f"{self._fps:.0f}", "eval": f"{self.last_eval_return:.1f}"}
        if self.n_seeds > 1:  # frames of all seeds together, and the seeds' mean evaluation return
            postfix = {"fps": f"{self._fps:.0f}x{self.n_seeds}", "eval(mean)": postfix["eval"]}
        return postfix

    def _log(self, k: int, scalars: dict[str, float], frames: int) -> None:
        logger = self.loggers[k]
        if logger is not None:
            for name, value in scalars.items():
                logger.log_scalar(name, value, step=frames)
