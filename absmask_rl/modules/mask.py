"""The observation-independent input mask of §4 and the routing of its gradient.

``alpha = sigmoid(temperature * phi)`` with ``phi`` initialised to ``init`` (0 in the paper), and
a network sees ``alpha * s``. In actor-critic methods the paper trains one shared mask through
*one* of the two losses (Eq. 2); the other network sees ``alpha.detach() * s``.

Why the mask is not a submodule of the networks: TorchRL's ``SACLoss``/``TD3Loss`` turn the
critic into functional parameters stacked over the Q nets and give the target critic a Polyak
copy of every critic parameter. A mask registered inside the critic would then be untied from the
actor's (or duplicated per Q net) and the target critics would see a stale, soft-updated mask.
So the parameters live in :class:`InputMask`, owned by the method, and each network is prepended a
:class:`MaskModule` holding a :class:`MaskedInput` *view* that reads the live parameters without
registering them. As a result both Q nets and their targets always apply the current online mask.
Which loss trains a mask is the method's routing (:func:`absmask_rl.modules.routing.routed`): the views
of the other network are detached, and inside an actor loss the critic's view is detached as the
critic's parameters are (:meth:`absmask_rl.modules.routing.Routed.critic_fixed`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn

OBSERVATION_KEY = "observation"
ACTOR_INPUT_KEY = "actor_input"
CRITIC_INPUT_KEY = "critic_input"


@contextmanager
def setting(obj: object, name: str, value: object) -> Iterator[None]:
    """Inside, ``obj.<name>`` is ``value``; after, as it was (a view's ``detach``, a gate's draw)."""
    before = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, before)


class Gate(nn.Module):
    """The contract of a mask with one gate per (seed, input): what the views, the methods and
    the records call. A gate of your own subclasses it (the *Extending* page of the docs).

    - ``phi``: its ``[n_seeds, n_inputs]`` parameter (``routed`` compares two masks' shapes by it).
    - :meth:`alpha`: ``[n_seeds, n_inputs]``, the deterministic gates: what acting and evaluation
      apply and what is recorded as ``alpha/<name>`` and scored by the gate AUROC.
    - :meth:`gates`: what a view multiplies its input by (:class:`MaskedInput`); ``alpha()`` but
      inside :meth:`sampled`, where a stochastic gate applies its draw.
    - :meth:`sampled`: the context of one update's losses; ``noise`` is the agent's
      :class:`~absmask_rl.modules.networks.SeedNoise`, whose ``noise.normal(shape, dtype,
      device)`` draws a ``shape`` tensor (leading dim ``n_seeds``) row ``k`` from seed ``k``'s own
      stream. Draw once on entry: every ``gates()`` inside (the actor's and the critics' forwards
      of that update) must apply the same draw; outside, the gates are deterministic again.
    - :meth:`penalty`: ``[n_seeds]`` added to each loss that trains the gate, or ``None``.
    """

    phi: nn.Parameter

    def alpha(self) -> Tensor:
        raise NotImplementedError

    def gates(self) -> Tensor:
        return self.alpha()

    @contextmanager
    def sampled(self, noise) -> Iterator[None]:
        yield  # deterministic gates draw nothing

    def penalty(self) -> Tensor | None:
        return None

    def forward(self, x: Tensor) -> Tensor:
        return gate(x, self.gates())


class InputMask(Gate):
    """One learnable gate per (seed, input variable): ``alpha = sigmoid(temperature * phi)``,
    ``phi`` of shape ``[n_seeds, n_inputs]`` (one row per seed of a seed batch)."""

    def __init__(self, n_inputs: int, temperature: float = 1.0, init: float = 0.0, n_seeds: int = 1) -> None:
        super().__init__()
        if temperature <= 0:
            raise ValueError(f"mask temperature must be > 0, got {temperature}")
        self.temperature = float(temperature)
        self.phi = nn.Parameter(torch.full((n_seeds, n_inputs), float(init)))

    def alpha(self) -> Tensor:
        if self.temperature == 1.0:  # one op fewer on the hot path (the paper's setting)
            return torch.sigmoid(self.phi)
        return torch.sigmoid(self.temperature * self.phi)

    def extra_repr(self) -> str:
        n_seeds, n_inputs = self.phi.shape
        return f"n_seeds={n_seeds}, n_inputs={n_inputs}, temperature={self.temperature}"


class StochasticGates(InputMask):
    """Stochastic gates (Yamada et al., ICML 2020, "Feature selection using stochastic gates"):
    ``z = clamp(mu + sigma * eps + 0.5, 0, 1)``, ``mu`` (stored as ``phi``, initialised to
    ``init``: 0 gives the paper mask's 0.5) per seed and input. ``eps ~ N(0, 1)`` while
    :attr:`noise` is set (an update, the method's ``sampled``), else ``eps = 0``: acting,
    evaluation and the recorded gates, ``alpha = clamp(mu + 0.5, 0, 1)``. :meth:`penalty` is the
    expected number of open gates, ``sum_j Phi((mu_j + 0.5) / sigma)``, weighted by ``weight``.
    Inside :meth:`sampled`, ``eps`` is one ``[n_seeds, n_inputs]`` draw of the agent's noise."""

    def __init__(
        self, n_inputs: int, sigma: float, weight: float, init: float = 0.0, n_seeds: int = 1
    ) -> None:
        super().__init__(n_inputs, 1.0, init, n_seeds)
        if sigma <= 0 or weight < 0:
            raise ValueError(f"stochastic gates need sigma > 0 and weight >= 0, got {sigma}, {weight}")
        self.sigma, self.weight = float(sigma), float(weight)
        self.noise: Tensor | None = None

    def alpha(self) -> Tensor:
        return torch.clamp(self.phi + 0.5, 0.0, 1.0)

    def gates(self) -> Tensor:
        if self.noise is None:
            return self.alpha()
        return torch.clamp(self.phi + self.sigma * self.noise + 0.5, 0.0, 1.0)

    def sampled(self, noise) -> AbstractContextManager[None]:
        return setting(self, "noise", noise.normal(tuple(self.phi.shape), self.phi.dtype, self.phi.device))

    def penalty(self) -> Tensor:
        """``[n_seeds]``: ``weight * sum_j Phi((mu_j + 0.5) / sigma)``."""
        return self.weight * torch.special.ndtr((self.phi + 0.5) / self.sigma).sum(-1)

    def extra_repr(self) -> str:
        n_seeds, n_inputs = self.phi.shape
        return f"n_seeds={n_seeds}, n_inputs={n_inputs}, sigma={self.sigma}, weight={self.weight}"


def gate(x: Tensor, alpha: Tensor) -> Tensor:
    """``alpha[k] * x[k]`` for each seed ``k``: ``alpha`` is ``[K, n]``, ``x`` is ``[K, ..., n]`` or
    seed-major ``[K * M, n]`` (a batched env with M sub-envs per seed)."""
    k, n = alpha.shape
    if x.ndim == 2 and x.shape[0] == k:
        return x * alpha
    return (x.reshape(k, -1, n) * alpha.unsqueeze(1)).reshape(x.shape)


class MaskedInput(nn.Module):
    """``alpha * x`` (or ``alpha.detach() * x``) for a mask this module does not own.

    The mask is stored outside ``nn.Module`` registration on purpose (see the module docstring):
    it is not in ``parameters()``, ``state_dict()`` or a loss module's functional copies.
    """

    def __init__(self, mask: Gate, detach: bool) -> None:
        super().__init__()
        object.__setattr__(self, "mask", mask)
        self.detach = detach

    def apply(self, x: Tensor) -> Tensor:
        alpha = self.mask.gates()
        if self.detach:
            alpha = alpha.detach()
        return gate(x, alpha)

    forward = apply

    def detached(self) -> AbstractContextManager[None]:
        """Inside, the view reads its mask detached (the critic of an actor loss, a fixed function);
        after, as it was."""
        return setting(self, "detach", True)

    def extra_repr(self) -> str:
        return f"detach={self.detach}"


class MaskModule(TensorDictModuleBase):
    """``td[out_key] = view(td["observation"])``: a minimal tensordict module for the hot path.

    It does what ``TensorDictModule(view, ["observation"], [out_key])`` does, without the generic
    wrapper's per-call key handling (measured: about half of the mask's forward overhead).
    """

    def __init__(self, view: nn.Module, out_key: str) -> None:
        super().__init__()
        self.view = view
        self.in_keys = [OBSERVATION_KEY]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        # ``apply``, not ``__call__``: no nested module dispatch on the hot path.
        tensordict.set(self.out_keys[0], self.view.apply(tensordict.get(OBSERVATION_KEY)))
        return tensordict
