"""Per-seed random streams for acting (SAC, TD3, PPO), SAC's reparameterised samples and TD3's
target-policy smoothing noise.

Why not the global generator: in a seed batch every seed must draw its own noise, from its own
``exploration`` stream, so that seed ``s`` draws the same numbers whether it runs alone or in a
batch and whichever seeds run beside it. TorchRL's ``TanhNormal``, ``AdditiveGaussianModule`` and
the collector's random warm-up policy all draw one tensor for the whole batch from the global
generator. :class:`SeedNoise` keeps one generator per seed and draws each seed's slice from it
(hand-written: no library offers per-slice generators); the cost is K small draws per call.

SAC's Gaussian noise ``eps`` is an *input* of the policy, the ``noise`` entry of a tensordict, and
:class:`SeedTanhNormal` reparameterises with it (``u = loc + scale * eps``) instead of drawing: the
agent draws it per seed before each update (:class:`NoiseInput` does when acting), so the loss
itself draws nothing and a test can hand a batch and a lone seed the same noise.

TD3's target-policy smoothing noise is drawn inside ``TD3Loss.value_loss`` by ``randn_like`` from
the global generator; :class:`SmoothingNoise` at the end of TD3's actor adds each seed's own
clipped noise instead, while the agent's update holds it (TorchRL's own draw is scaled by a
``policy_noise`` of 0, so it adds nothing).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor
from torch import distributions as D
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import IndependentNormal, TanhNormal

ACTION_KEY = "action"
NOISE_KEY = "noise"


class SeedNoise:
    """One generator per seed; every draw has the seed dimension first (``shape[0] == K``)."""

    def __init__(self, generators: Sequence[torch.Generator]) -> None:
        self.generators = list(generators)

    @property
    def n_seeds(self) -> int:
        return len(self.generators)

    def _draw(self, fn, shape: Sequence[int], dtype: torch.dtype, device: torch.device) -> Tensor:
        if shape[0] != self.n_seeds:
            raise ValueError(
                f"a draw for {self.n_seeds} seeds needs a leading dim of {self.n_seeds}, got {shape}"
            )
        gen_device = self.generators[0].device
        slices = [fn(tuple(shape[1:]), generator=g, dtype=dtype, device=gen_device) for g in self.generators]
        return torch.stack(slices).to(device, non_blocking=True)

    def normal(self, shape: Sequence[int], dtype: torch.dtype, device: torch.device) -> Tensor:
        return self._draw(torch.randn, shape, dtype, device)

    def uniform(self, shape: Sequence[int], dtype: torch.dtype, device: torch.device) -> Tensor:
        return self._draw(torch.rand, shape, dtype, device)

    def state_dict(self) -> list[Tensor]:
        return [g.get_state() for g in self.generators]

    def load_state_dict(self, states: Sequence[Tensor]) -> None:
        for g, s in zip(self.generators, states, strict=True):
            g.set_state(s)


class _GivenNoiseNormal(D.Normal):
    """``loc + scale * eps`` with a given ``eps`` (rsample and sample)."""

    def __init__(self, loc: Tensor, scale: Tensor, eps: Tensor) -> None:
        super().__init__(loc, scale, validate_args=False)
        self.eps = eps

    def rsample(self, sample_shape: Sequence[int] = ()) -> Tensor:
        if len(sample_shape):
            raise ValueError("a given-noise sample is one sample per element (no sample_shape)")
        return self.loc + self.eps.to(self.loc.dtype) * self.scale

    def sample(self, sample_shape: Sequence[int] = ()) -> Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)


class SeedTanhNormal(TanhNormal):
    """TorchRL's ``TanhNormal`` (bounds, safe tanh, log-prob correction unchanged) whose Gaussian
    sample is ``loc + scale * noise`` with ``noise`` read from the tensordict (the actor's
    ``noise`` in-key), drawn per seed by the agent."""

    def __init__(self, loc: Tensor, scale: Tensor, noise: Tensor, **kwargs) -> None:
        self.noise = noise
        super().__init__(loc, scale, **kwargs)

    def update(self, loc: Tensor, scale: Tensor) -> None:
        super().update(loc, scale)
        if not isinstance(self.root_dist, _GivenNoiseNormal):
            normal = _GivenNoiseNormal(self.loc, self.scale, self.noise)
            self.base_dist = D.Independent(normal, self._event_dims) if self._event_dims > 0 else normal


class SeedNormal(IndependentNormal):
    """TorchRL's ``IndependentNormal`` (PPO's policy) whose samples draw each seed's Gaussian noise
    from its own stream (``noise``, passed through ``distribution_kwargs``): ``loc`` is
    ``[K, ..., action_dim]`` or seed-major ``[K * M, action_dim]``. Log-probabilities and entropy
    are TorchRL's; the loss never samples."""

    def __init__(self, loc: Tensor, scale: Tensor, noise: SeedNoise, **kwargs) -> None:
        self.noise = noise
        super().__init__(loc, scale, **kwargs)

    def rsample(self, sample_shape: Sequence[int] = ()) -> Tensor:
        if len(sample_shape):
            raise ValueError("a per-seed sample is one sample per element (no sample_shape)")
        loc, scale = self.base_dist.loc, self.base_dist.scale
        k = self.noise.n_seeds
        eps = self.noise.normal((k, loc.numel() // k), loc.dtype, loc.device).reshape(loc.shape)
        return loc + eps * scale

    def sample(self, sample_shape: Sequence[int] = ()) -> Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)


class NoiseInput(TensorDictModuleBase):
    """Writes the ``noise`` entry SAC's actor reparameterises with: a per-seed standard normal
    draw of shape ``[*batch, action_dim]`` when acting, zeros under
    ``ExplorationType.DETERMINISTIC`` (evaluation draws nothing, so it never shifts the
    exploration stream)."""

    def __init__(self, action_dim: int, noise: SeedNoise) -> None:
        super().__init__()
        self.in_keys = []
        self.out_keys = [NOISE_KEY]
        self.action_dim = action_dim
        self.noise = noise

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        shape = (*tensordict.batch_size, self.action_dim)
        device = tensordict.device or torch.device("cpu")
        if exploration_type() == ExplorationType.DETERMINISTIC:
            eps = torch.zeros(shape, device=device)
        else:
            eps = self.noise.normal(shape, torch.float32, device)
        tensordict.set(NOISE_KEY, eps)
        return tensordict


class GaussianActionNoise(TensorDictModuleBase):
    """TD3's exploration: ``clip(a + N(0, sigma^2), low, high)`` with per-seed noise; the bare
    action under ``ExplorationType.DETERMINISTIC`` (evaluation), as TorchRL's
    ``AdditiveGaussianModule``."""

    def __init__(self, sigma: float, low: Tensor, high: Tensor, noise: SeedNoise) -> None:
        super().__init__()
        self.in_keys = [ACTION_KEY]
        self.out_keys = [ACTION_KEY]
        self.sigma = float(sigma)
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.noise = noise

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() in (ExplorationType.RANDOM, None):
            action = tensordict.get(ACTION_KEY)
            eps = self.noise.normal(action.shape, action.dtype, action.device)
            tensordict.set(ACTION_KEY, torch.clamp(action + self.sigma * eps, self.low, self.high))
        return tensordict


class WarmupPolicy(TensorDictModuleBase):
    """The acting policy of an off-policy run: uniform random actions while ``warmup`` is set (the
    first ``learning_starts`` frames, Appendix C), then ``policy``.

    Only ``action`` is written to the collected data, so the replay buffer does not store the
    policy's intermediate entries (masked inputs, ``loc``, ``scale``). Outside
    ``ExplorationType.RANDOM`` (the collector's construction call) a warm-up action is the middle
    of the action box and draws nothing, so building a collector again on resume leaves the
    exploration streams where the checkpoint left them.
    """

    def __init__(self, policy: TensorDictModuleBase, low: Tensor, high: Tensor, noise: SeedNoise) -> None:
        super().__init__()
        self.policy = policy
        self.in_keys = list(policy.in_keys)
        self.out_keys = [ACTION_KEY]
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.noise = noise
        self.warmup = True

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.warmup:
            shape = (*tensordict.batch_size, self.low.shape[-1])
            if exploration_type() in (ExplorationType.RANDOM, None):
                u = self.noise.uniform(shape, self.low.dtype, self.low.device)
            else:
                u = torch.full(shape, 0.5, dtype=self.low.dtype, device=self.low.device)
            action = self.low + (self.high - self.low) * u
        else:
            action = self.policy(tensordict.select(*self.in_keys)).get(ACTION_KEY)
        tensordict.set(ACTION_KEY, action)
        return tensordict


class SmoothingNoise(TensorDictModuleBase):
    """TD3's target-policy smoothing, ``a + clip(sigma * eps, -c, c)``, with ``eps`` drawn per
    seed (:meth:`drawn`) for one target computation; the identity outside it (acting, evaluation,
    the actor loss). The last module of TD3's actor, so it acts on the target actor's action
    inside ``TD3Loss.value_loss``, which then clamps to the bounds as it would its own noise."""

    def __init__(self, sigma: float, clip: float, noise: SeedNoise) -> None:
        super().__init__()
        self.in_keys = [ACTION_KEY]
        self.out_keys = [ACTION_KEY]
        self.sigma, self.clip = float(sigma), float(clip)
        self.noise = noise
        self.eps: Tensor | None = None

    @contextmanager
    def drawn(self, shape: Sequence[int], device: torch.device) -> Iterator[None]:
        """Inside, the actor adds one fresh per-seed draw of ``shape`` (``[K, B, action_dim]``)."""
        if self.sigma == 0:  # TD3 without smoothing draws nothing
            yield
            return
        eps = self.noise.normal(shape, torch.float32, device)
        self.eps = (eps * self.sigma).clamp(-self.clip, self.clip)
        try:
            yield
        finally:
            self.eps = None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.eps is not None:
            action = tensordict.get(ACTION_KEY)
            tensordict.set(ACTION_KEY, action + self.eps.to(action.dtype))
        return tensordict
