"""The observation-independent input mask of §4 and the routing of its gradient.

``alpha = sigmoid(temperature * phi)`` with ``phi`` initialised to ``init`` (0 in the paper), and
a network sees ``alpha * s``. In actor-critic methods the paper trains one shared mask through
*one* of the two losses (Eq. 2); the other network sees ``alpha.detach() * s``.

Why the mask is not a submodule of the networks: TorchRL's ``SACLoss``/``TD3Loss`` turn the
critic into functional parameters stacked over the Q nets and give the target critic a Polyak
copy of every critic parameter. A mask registered inside the critic would then be untied from the
actor's (or duplicated per Q net) and the target critics would see a stale, soft-updated mask.
So the parameters live in :class:`InputMask`, owned by the agent, and each network is prepended a
:class:`MaskModule` holding a :class:`MaskedInput` *view* that reads the live parameters without
registering them. As a result both Q nets and their targets always apply the current online mask.
Which loss trains a mask is set by ``MaskRouting``: the views of the other network are detached,
and inside an actor loss the critic's view is detached as the critic's parameters are
(:meth:`MaskRouting.critic_fixed`), so each loss's gradient reaches exactly the masks it trains.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn

MODES = ("none", "critic", "actor", "separate", "shared", "madi", "group_lasso")  # madi.py, group_lasso.py
GATES = ("sigmoid", "stg")  # the paper's mask; stochastic gates (StochasticGates)

OBSERVATION_KEY = "observation"
ACTOR_INPUT_KEY = "actor_input"
CRITIC_INPUT_KEY = "critic_input"


class InputMask(nn.Module):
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

    def gates(self) -> Tensor:
        """The gates a network's input is multiplied by (``alpha``; stochastic ones may differ)."""
        return self.alpha()

    def forward(self, x: Tensor) -> Tensor:
        return gate(x, self.gates())

    def extra_repr(self) -> str:
        n_seeds, n_inputs = self.phi.shape
        return f"n_seeds={n_seeds}, n_inputs={n_inputs}, temperature={self.temperature}"


class StochasticGates(InputMask):
    """Stochastic gates (Yamada et al., ICML 2020, "Feature selection using stochastic gates"):
    ``z = clamp(mu + sigma * eps + 0.5, 0, 1)``, ``mu`` (stored as ``phi``, initialised to
    ``init``: 0 gives the paper mask's 0.5) per seed and input. ``eps ~ N(0, 1)`` while
    :attr:`noise` is set (an update, :meth:`MaskRouting.sampled`), else ``eps = 0``: acting,
    evaluation and the recorded gates, ``alpha = clamp(mu + 0.5, 0, 1)``. :meth:`penalty` is the
    expected number of open gates, ``sum_j Phi((mu_j + 0.5) / sigma)``, weighted by ``weight``."""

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

    def __init__(self, mask: InputMask, detach: bool) -> None:
        super().__init__()
        object.__setattr__(self, "mask", mask)
        self.detach = detach

    def apply(self, x: Tensor) -> Tensor:
        alpha = self.mask.gates()
        if self.detach:
            alpha = alpha.detach()
        return gate(x, alpha)

    forward = apply

    def extra_repr(self) -> str:
        return f"detach={self.detach}"


class MaskModule(TensorDictModuleBase):
    """``td[out_key] = view(td["observation"])``: a minimal tensordict module for the hot path.

    It does what ``TensorDictModule(view, ["observation"], [out_key])`` does, without the generic
    wrapper's per-call key handling (measured: about half of the mask's forward overhead).
    """

    def __init__(self, view: MaskedInput, out_key: str) -> None:
        super().__init__()
        self.view = view
        self.in_keys = [OBSERVATION_KEY]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        # ``apply``, not ``__call__``: no nested module dispatch on the hot path.
        tensordict.set(self.out_keys[0], self.view.apply(tensordict.get(OBSERVATION_KEY)))
        return tensordict


@dataclass
class MaskRouting:
    """Which mask each network sees, detached or not, and which optimizer trains which mask.

    ``masks`` maps a name (``"shared"``, ``"actor"``, ``"critic"``) to an :class:`InputMask`.
    ``trained_by`` maps a loss (``"actor"``, ``"critic"``) to the masks its gradient reaches. How
    a mask trained by both losses is stepped: :mod:`absmask_rl.algos.optimizers`. ``lr=None``:
    each mask at the learning rate of the optimizer that steps it.

    A method without gates (``group_lasso``, an ``aux`` encoder) has no masks; the algorithm
    registers its loss terms in ``penalties`` (loss -> ``[n_seeds]`` callables) and its
    ``[n_seeds, n_inputs]`` relevance scores in ``relevance``, recorded and scored as gates are.
    ``lasso``: the group-lasso weight (``mask=group_lasso``), ``None`` otherwise.
    """

    mode: str
    masks: dict[str, InputMask] = field(default_factory=dict)
    actor_view: MaskedInput | None = None
    critic_view: MaskedInput | None = None
    trained_by: dict[str, list[str]] = field(default_factory=dict)
    lr: float | None = None
    lasso: float | None = None
    penalties: dict[str, list[Callable[[], Tensor]]] = field(default_factory=dict)
    relevance: dict[str, Callable[[], Tensor]] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        """Every recorded gate or score: the masks', then the relevance scores'."""
        return [*self.masks, *self.relevance]

    @property
    def actor_in_key(self) -> str:
        return OBSERVATION_KEY if self.actor_view is None else ACTOR_INPUT_KEY

    @property
    def critic_in_key(self) -> str:
        return OBSERVATION_KEY if self.critic_view is None else CRITIC_INPUT_KEY

    def actor_module(self) -> MaskModule | None:
        """The tensordict module to prepend to the actor, or ``None`` without a mask."""
        return None if self.actor_view is None else MaskModule(self.actor_view, ACTOR_INPUT_KEY)

    def critic_module(self) -> MaskModule | None:
        """The tensordict module to prepend to each critic, or ``None`` without a mask."""
        return None if self.critic_view is None else MaskModule(self.critic_view, CRITIC_INPUT_KEY)

    @contextmanager
    def critic_fixed(self) -> Iterator[None]:
        """Inside an actor loss the critic is a fixed function: TorchRL's losses detach the critic's
        parameters there, and this detaches the critic's view of the mask too, unless the actor
        loss trains that mask (``mask=shared``). Without it, the actor loss
        ``-Q(alpha * s, pi(s))`` would reach the critic's mask (``mask=critic``, ``separate``)."""
        view = self.critic_view
        name = next((n for n, m in self.masks.items() if view is not None and m is view.mask), None)
        if view is None or view.detach or name in self.trained_by.get("actor", []):
            yield
            return
        view.detach = True
        try:
            yield
        finally:
            view.detach = False

    @contextmanager
    def sampled(self, noise) -> Iterator[None]:
        """Inside, every stochastic gate draws its ``eps`` (``[n_seeds, n_inputs]``, from each seed's
        own stream of ``noise``, a :class:`~absmask_rl.modules.seed_noise.SeedNoise`): one draw per
        update, shared by its actor and critic forwards. Outside, the gates are deterministic."""
        gates = [m for m in self.masks.values() if isinstance(m, StochasticGates)]
        for m in gates:
            m.noise = noise.normal(tuple(m.phi.shape), m.phi.dtype, m.phi.device)
        try:
            yield
        finally:
            for m in gates:
                m.noise = None

    def penalty(self, loss: str) -> Tensor | None:
        """``[n_seeds]``: the penalties of the stochastic gates ``loss`` trains and the registered
        ones of ``loss`` (group lasso's); ``None``: none."""
        terms = [
            self.masks[name].penalty()
            for name in self.trained_by.get(loss, [])
            if isinstance(self.masks[name], StochasticGates)
        ] + [term() for term in self.penalties.get(loss, [])]
        return None if not terms else torch.stack(terms).sum(0)

    def trained_parameters(self, loss: str) -> list[nn.Parameter]:
        """The mask parameters the gradient of ``loss`` must reach."""
        return [p for name in self.trained_by.get(loss, []) for p in self.masks[name].parameters()]

    @property
    def state_conditioned(self) -> list[str]:
        """The masks whose gates depend on the state (``madi``), not input masks."""
        return [name for name, mask in self.masks.items() if not isinstance(mask, InputMask)]

    def _record(self, window: str):
        """The actor view's record of ``window`` for a state-conditioned mask, else ``None``."""
        records = getattr(self.actor_view, "records", None)
        return None if not records else records[window]

    @contextmanager
    def recording(self, window: str) -> Iterator[None]:
        """Inside, a state-conditioned mask records the gates its actor view applies into
        ``window``'s record (``"train"``: the updates' states, ``"eval"``: an evaluation's).
        Input masks have nothing to record."""
        record = self._record(window)
        if record is None:
            yield
            return
        self.actor_view.active = record
        try:
            yield
        finally:
            self.actor_view.active = None

    def alphas(self, window: str = "train") -> dict[str, Tensor]:
        """Every mask's gates, detached, ``[n_seeds, n_inputs]`` each: an input mask's ``alpha``;
        a state-conditioned mask's (``madi``) mean gate over the states of ``window`` since
        :meth:`reset_records` (left out if there were none); a method's relevance scores."""
        out = {
            name: mask.alpha().detach() for name, mask in self.masks.items() if isinstance(mask, InputMask)
        }
        out.update({name: score().detach() for name, score in self.relevance.items()})
        record = self._record(window)
        if record is not None and record.mean() is not None:
            out[self.mode] = record.mean()
        return out

    def spreads(self, window: str = "train") -> dict[str, Tensor]:
        """``[n_seeds]`` per state-conditioned mask: its gates' spread across the states of
        ``window`` (mean over inputs of the per-input standard deviation); input masks have none."""
        record = self._record(window)
        return {} if record is None or record.spread() is None else {self.mode: record.spread()}

    def reset_records(self, window: str) -> None:
        """Start a new ``window`` of recorded states."""
        record = self._record(window)
        if record is not None:
            record.reset()

    def state_dict(self) -> dict[str, dict[str, Tensor]]:
        return {name: mask.state_dict() for name, mask in self.masks.items()}

    def seed_state_dict(self, k: int) -> dict[str, dict[str, Tensor]]:
        """Seed ``k``'s mask parameters, the seed dimension (0) kept (``phi`` of shape
        ``[1, n_inputs]``)."""
        return {
            name: {key: p.detach()[k : k + 1].clone() for key, p in mask.state_dict().items()}
            for name, mask in self.masks.items()
        }

    def load_state_dict(self, state: dict[str, dict[str, Tensor]]) -> None:
        for name, mask in self.masks.items():
            mask.load_state_dict(state[name])


def make_mask_routing(
    mode: str,
    n_inputs: int,
    temperature: float = 1.0,
    init: float = 0.0,
    lr: float | None = None,
    device: torch.device | str = "cpu",
    n_seeds: int = 1,
    gate: str = "sigmoid",
    sigma: float = 0.5,
    weight: float = 0.0,
) -> MaskRouting:
    """Build the masks and views for one of the paper's variants (§4, §5.2).

    - ``none``: no mask (the "Full" baseline, -D).
    - ``critic``: one mask, trained by the critic loss; the actor sees it detached (-C).
    - ``actor``: one mask, trained by the actor loss; the critics see it detached (-A).
    - ``separate``: an actor mask and a critic mask, each trained by its own loss (-AC).
    - ``shared``: one mask trained by both losses (the ablation that degenerates for SAC).
    - ``group_lasso``: no mask; ``weight`` is the group-lasso weight the algorithm attaches to its
      networks' first layers (:mod:`absmask_rl.modules.group_lasso`).

    ``lr=None`` steps each mask at the learning rate of the optimizer that steps it. Each mask
    holds one row of gates per seed of the batch (``n_seeds``). ``gate``: ``sigmoid`` (the
    paper's ``alpha = sigmoid(temperature * phi)``) or ``stg`` (:class:`StochasticGates` of
    ``sigma``, their penalty weighted by ``weight``), routed the same way.
    """
    if mode not in MODES:
        raise ValueError(f"mask mode must be one of {MODES}, got {mode!r}")
    if gate not in GATES:
        raise ValueError(f"mask gate must be one of {GATES}, got {gate!r}")
    if mode == "none":
        return MaskRouting(mode, lr=lr)
    if mode == "group_lasso":
        if weight < 0:
            raise ValueError(f"group lasso needs a weight >= 0, got {weight}")
        return MaskRouting(mode, lasso=float(weight))

    def new() -> InputMask:
        if gate == "stg":
            return StochasticGates(n_inputs, sigma, weight, init, n_seeds).to(device)
        return InputMask(n_inputs, temperature, init, n_seeds).to(device)

    if mode == "separate":
        actor_mask, critic_mask = new(), new()
        return MaskRouting(
            mode,
            masks={"actor": actor_mask, "critic": critic_mask},
            actor_view=MaskedInput(actor_mask, detach=False),
            critic_view=MaskedInput(critic_mask, detach=False),
            trained_by={"actor": ["actor"], "critic": ["critic"]},
            lr=lr,
        )
    mask = new()
    losses = {"critic": ["critic"], "actor": ["actor"], "shared": ["critic", "actor"]}[mode]
    return MaskRouting(
        mode,
        masks={mode: mask},
        actor_view=MaskedInput(mask, detach="actor" not in losses),
        critic_view=MaskedInput(mask, detach="critic" not in losses),
        trained_by={loss: [mode] for loss in losses},
        lr=lr,
    )
