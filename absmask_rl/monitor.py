"""What happens around the updates, shared by every training loop: progress bar, logging,
evaluation schedule and the per-evaluation records.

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
from absmask_rl.records import RunRecords, alpha_group_means


class TrainingMonitor:
    def __init__(
        self,
        cfg: DictConfig,
        policy: TensorDictModuleBase,
        masks: MaskRouting,
        labels: Sequence[str],
        evaluator: Evaluator | None,
        records: RunRecords,
        logger: Logger | None,
        checkpoint: Callable[[], dict] | None = None,
    ) -> None:
        """``checkpoint`` returns the agent's state; it is saved after every evaluation."""
        self.policy = policy
        self.checkpoint = checkpoint
        self.masks = masks
        self.labels = list(labels)
        self.evaluator = evaluator
        self.records = records
        self.logger = logger
        self.log_interval = cfg.log_interval
        self.eval_interval = cfg.eval.interval
        self.next_log = self.log_interval
        self.next_eval = None if self.eval_interval == "episode" else self.eval_interval
        self.last_eval_frame = -1
        self.last_eval_return = float("nan")
        self._updates: list[TensorDictBase] = []
        self._episode_returns: list[torch.Tensor] = []  # since the last log
        self._unevaluated_returns: list[torch.Tensor] = []  # since the last evaluation row
        self._clock = (time.perf_counter(), 0)
        self._fps = float("nan")
        self.bar = tqdm(total=cfg.total_frames, unit="frame", dynamic_ncols=True, mininterval=1.0)

    def add_update(self, metrics: TensorDictBase) -> None:
        self._updates.append(metrics)

    def after_batch(self, data: TensorDictBase, frames: int) -> None:
        """``data``: the flat batch just collected (on CPU); ``frames``: collected so far."""
        if self._updates:
            last = self._updates[-1]
            losses = torch.stack([v.float() for k, v in last.items() if k.startswith("loss")])
            if not bool(torch.isfinite(losses).all()):
                bad = {k: v.item() for k, v in last.items() if k.startswith("loss")}
                raise FloatingPointError(f"non-finite training loss at frame {frames}: {bad}")
        done = data["next", "done"].squeeze(-1)
        episode_ended = bool(done.any())
        if episode_ended:
            returns = data["next", "episode_reward"][done].reshape(-1)
            self._episode_returns.append(returns)
            self._unevaluated_returns.append(returns)
        self.bar.update(data.numel())
        if frames >= self.next_log:
            self.log(frames)
            while self.next_log <= frames:
                self.next_log += self.log_interval
        if self.next_eval is None:
            if episode_ended:
                self.evaluate(frames)
        elif frames >= self.next_eval:
            self.evaluate(frames)
            while self.next_eval <= frames:
                self.next_eval += self.eval_interval

    def evaluate(self, frames: int) -> None:
        """One row of ``evaluations.csv``: deterministic episodes on the evaluation env or, without
        an evaluator (``eval.source=training_episodes``), the training episodes completed since
        the previous row (no row if none completed)."""
        if self.evaluator is not None:
            returns = self.evaluator(self.policy)
        elif self._unevaluated_returns:
            returns = torch.cat(self._unevaluated_returns)
            self._unevaluated_returns.clear()
        else:
            return
        row = self.records.add_evaluation(frames, returns, self.masks.alphas())
        if self.checkpoint is not None:
            self.records.save_checkpoint({**self.checkpoint(), "frame": frames})
        self.last_eval_frame = frames
        self.last_eval_return = row["return_mean"]
        self._log({"eval/return_mean": row["return_mean"], "eval/return_std": row["return_std"]}, frames)
        self.bar.set_postfix(self._postfix(), refresh=False)

    def log(self, frames: int) -> None:
        scalars: dict[str, float] = {}
        if self._updates:
            means = torch.stack(self._updates).apply(lambda x: x.float().mean(), batch_size=[])
            scalars.update({f"train/{k}": v.item() for k, v in means.items()})
            self._updates.clear()
        if self._episode_returns:
            returns = torch.cat(self._episode_returns)
            scalars["train/episode_return"] = returns.mean().item()
            self._episode_returns.clear()
        now, then = time.perf_counter(), self._clock
        scalars["train/frames_per_s"] = (frames - then[1]) / max(now - then[0], 1e-9)
        self._clock = (now, frames)
        for name, alpha in self.masks.alphas().items():
            for group, value in alpha_group_means(alpha, self.labels).items():
                if value is not None:
                    scalars[f"mask/{name}/{group}"] = value
        self._log(scalars, frames)
        self._fps = scalars["train/frames_per_s"]
        self.bar.set_postfix(self._postfix(), refresh=False)

    def finish(self, frames: int) -> None:
        if self.last_eval_frame != frames:
            self.evaluate(frames)
        self.bar.close()

    def _postfix(self) -> dict[str, str]:
        return {"fps": f"{self._fps:.0f}", "eval": f"{self.last_eval_return:.1f}"}

    def _log(self, scalars: dict[str, float], frames: int) -> None:
        if self.logger is not None:
            for name, value in scalars.items():
                self.logger.log_scalar(name, value, step=frames)
