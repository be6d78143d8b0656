"""PPO's observation and reward normalisation (Appendix C.2; the released code's gym wrappers).

- Observation: running mean/std of the *relevant* observation only (applied before the distractors
  are appended), then clipped at ``+-obs_clip``: TorchRL's ``VecNorm`` (exact running statistics,
  ``decay=1``) followed by ``ClipTransform``.
- Reward: divided by the running std of the discounted return, then clipped at ``+-reward_clip``
  (gym's ``NormalizeReward``). No TorchRL transform scales by the *return's* statistics, so
  :class:`ReturnScaling` is written here.

Both keep statistics per sub-env: the training env has one sub-env per seed of a seed batch, so
each seed normalises by its own statistics, as it would alone. The evaluation env's ``M`` sub-envs
per seed get their seed's training statistics (:func:`copy_normalization`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import ClipTransform, Transform, TransformedEnv, VecNormV2

OBSERVATION_KEY = "observation"


class RunningNorm(VecNormV2):
    """TorchRL's ``VecNormV2``, its variance kept non-negative. ``VecNormV2`` computes the
    variance as ``E[x^2] - E[x]^2`` in float32, which rounds below zero for an input that stays
    constant (cartpole's pole angle at the start of an episode), and its ``sqrt`` is then NaN:
    the policy's actions become NaN and MuJoCo stops the run (``mjWARN_BADCTRL``). Here ``E[x^2]``
    is read as at least ``E[x]^2``, so such an input's scale is ``eps``, as an exact variance of
    zero gives; every other input is normalised exactly as by ``VecNormV2``."""

    def _norm(self, data, loc, var, count):
        return super()._norm(data, loc, var.apply(lambda v, m: torch.maximum(v, m.square()), loc), count)

    def _get_loc_scale(self, loc_only: bool = False) -> tuple:
        var = self._var
        if var is not None and self._loc is not None:
            self._var = var.apply(lambda v, m: torch.maximum(v, m.square()), self._loc)
        try:
            return super()._get_loc_scale(loc_only)
        finally:
            self._var = var


def observation_normalization(clip: float) -> list[Transform]:
    """Running standardisation of ``observation`` with exact (non-decaying) statistics of each
    sub-env (``[n_envs, obs_dim]``), then clip."""
    return [
        RunningNorm(in_keys=[OBSERVATION_KEY], decay=1.0, eps=1e-8, reduce_batch_dims=False),
        ClipTransform(in_keys=[OBSERVATION_KEY], low=-clip, high=clip),
    ]


class ReturnScaling(Transform):
    """``r / sqrt(Var[G] + eps)``, clipped, with ``G = gamma * G + r`` reset at episode starts.

    ``Var[G]`` is a running variance over every step's return of each sub-env (Welford's update);
    the statistics take the env's batch shape at its first reset.
    """

    def __init__(self, gamma: float, clip: float, eps: float = 1e-8, in_key: str = "reward") -> None:
        super().__init__(in_keys=[in_key], out_keys=[in_key])
        self.gamma, self.clip, self.eps = gamma, clip, eps
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("var", torch.ones((), dtype=torch.float64))
        self._return: torch.Tensor | None = None
        self.frozen = False

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        if self.count.shape != (*batch, 1):
            for name in ("count", "mean", "var"):
                setattr(self, name, getattr(self, name).expand(*batch, 1).clone())
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if self._return is None or reset is None:
            self._return = torch.zeros((*batch, 1), dtype=torch.float64)
        else:
            self._return = torch.where(reset.reshape(*batch, 1), 0.0, self._return)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get(self.in_keys[0])
        self._return = self._return * self.gamma + reward.double()
        if not self.frozen:
            self._update(self._return)
        scaled = reward / torch.sqrt(self.var + self.eps).to(reward.dtype)
        next_tensordict.set(self.out_keys[0], scaled.clamp(-self.clip, self.clip))
        return next_tensordict

    def _update(self, x: torch.Tensor) -> None:
        """One new return per sub-env (``x`` is ``[*batch, 1]``, like the statistics)."""
        total = self.count + 1
        delta = x - self.mean
        m2 = self.var * self.count + delta.pow(2) * self.count / total
        self.mean.copy_(self.mean + delta / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("ReturnScaling keeps a per-episode return: it runs inside an env, not on data.")

    def stream_state(self) -> dict:
        """Running statistics and the per-episode discounted returns (checkpoints)."""
        return {**{k: v.clone() for k, v in self.state_dict().items()}, "return": self._return}

    def load_stream_state(self, state: dict) -> None:
        """Statistics of any shape: a state taken before the first reset has them unbatched."""
        for name in ("count", "mean", "var"):
            setattr(self, name, state[name].clone())
        self._return = state["return"]


def copy_normalization(source: TransformedEnv, target: TransformedEnv) -> None:
    """Give ``target``'s (frozen) observation normaliser the running statistics of ``source``'s:
    each of ``source``'s sub-envs (one per seed) to ``target``'s ``M`` consecutive sub-envs of the
    same seed (``target`` is seed-major, ``[K * M]``)."""
    src = [t for t in source.transform if isinstance(t, VecNormV2)]
    dst = [t for t in target.transform if isinstance(t, VecNormV2)]
    per_seed = target.batch_size.numel() // source.batch_size.numel()
    for s, d in zip(src, dst, strict=True):
        state = s.state_dict()
        stats = state["_extra_state"]
        state["_extra_state"] = {
            key: v.repeat_interleave(per_seed, 0) if v.ndim > 0 else v.clone() for key, v in stats.items()
        }
        d.load_state_dict(state)
        d.freeze()
