"""The method protocol: what SAC, TD3 and PPO ask of a mask method or baseline, and nothing else.

A *method* decides what each network reads (a view of the observation, or of a latent), which of
its parameters each loss trains, what it adds to which loss, and which per-input relevance scores
it reports (recorded as ``alpha/...`` and scored by the gate AUROC). The algorithms call only the
hooks of :class:`Method`; none tests a method's name, so a new method is a subclass in a file of
its own, registered by name (:func:`absmask_rl.methods.register_method`) or named by
``mask._target_`` (the *Extending* page of the docs).

Why views, not submodules (the paper's §4 routing with TorchRL's losses): ``SACLoss`` and
``TD3Loss`` turn the critic into functional parameters stacked over the Q nets and give the target
critic a Polyak copy of every critic parameter. A mask registered inside the critic would be untied
from the actor's (or duplicated per Q net) and the target critics would see a stale, soft-updated
mask. So a method owns its parameters and each network is prepended a module that reads them
without registering them (:class:`~absmask_rl.modules.mask.MaskModule`); which loss trains them is
in :attr:`Method.trained_by` and in which view is detached.

The life of a method in a run: built from its config and a :class:`MethodContext` (before the
agent); :meth:`Method.setup` when the algorithm starts building its networks (the networks'
initialisation stream, the agent's noise); :meth:`Method.attach` once the TorchRL loss exists; then,
every update, :meth:`~Method.sampled` and :meth:`~Method.recording` around the losses,
:meth:`~Method.before_critic` / :meth:`~Method.before_actor`, :meth:`~Method.critic_fixed` around
the actor loss, :meth:`~Method.penalty` per loss, :meth:`~Method.auxiliary_loss`, and
:meth:`~Method.after_step` after the optimizers stepped.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from absmask_rl.methods.specs import ALL_ALGORITHMS, MethodConfig, MethodSpec, shown  # noqa: F401 (re-exported)
from absmask_rl.modules.mask import (
    ACTOR_INPUT_KEY,
    CRITIC_INPUT_KEY,
    OBSERVATION_KEY,
    InputMask,
    MaskedInput,
    MaskModule,
    StochasticGates,
)

AUX_LOSS = "aux"  # the key of :meth:`Method.auxiliary_loss` that is added to the backward


@dataclass(frozen=True)
class MethodContext:
    """What a method is built with: the number of inputs (the observation's size), the seed batch's
    size, the device, the algorithm's name, and each seed's ``masker`` generator (the one stream of
    a method's own randomness: a masker's initial weights, say)."""

    n_inputs: int
    n_seeds: int
    device: torch.device | str = "cpu"
    algorithm: str = "sac"
    generators: Sequence[torch.Generator] = ()


@dataclass
class AgentParts:
    """What an algorithm hands a method when it builds its networks (:meth:`Method.setup`): the
    observation and action sizes, each seed's network-initialisation generator (draws from it are
    in the order of the agent's networks), the agent's per-seed noise
    (:class:`~absmask_rl.modules.seed_noise.SeedNoise`), its precision and discount."""

    obs_dim: int
    action_dim: int
    init_generators: Sequence[torch.Generator]
    noise: Any
    precision: Any
    gamma: float
    device: torch.device | str = "cpu"


class Method(MethodSpec):
    """A mask method or baseline. The defaults are the full agent's (``mask=none``): no view, no
    parameter, nothing added; a subclass sets what it changes.

    Class attributes (its declaration, :class:`~absmask_rl.methods.specs.MethodSpec`): ``name``
    (the registry key, ``mask.mode``), ``Config`` (the dataclass schema of its config entry),
    ``algorithms`` (those it supports; the others are refused before anything is built,
    :meth:`check`, with ``requires`` saying why), ``label`` (what ``report.py`` calls its runs;
    ``None``: its mode). A plugin's subclass declares them on itself and overrides ``check`` for
    its own rules; the built-ins inherit theirs from :mod:`~absmask_rl.methods.specs`.

    Instance attributes an algorithm reads: ``masks`` (name -> module whose gates are recorded as
    ``alpha/<name>``; its parameters are checkpointed and sliced per seed on dim 0),
    ``actor_view`` / ``critic_view`` (what is prepended to the networks, ``None``: the observation
    as it is), ``trained_by`` (loss -> the mask names its gradient reaches), ``lr`` (the masks'
    learning rate, ``None``: their optimizer's), ``relevance`` (name -> ``[n_seeds, n_inputs]``
    score callables, recorded and scored as gates are).
    """

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.entry_point = None  # an implementation is its own (a spec's entry_point names one)

    def __init__(self, config: Any = None, context: MethodContext | None = None) -> None:
        self.config = config
        self.context = context
        self.mode = str(getattr(config, "mode", None) or self.name)
        self.masks: dict[str, nn.Module] = {}
        self.actor_view: nn.Module | None = None
        self.critic_view: nn.Module | None = None
        self.trained_by: dict[str, list[str]] = {}
        self.lr: float | None = getattr(config, "lr", None) if config is not None else None
        self.relevance: dict[str, Callable[[], Tensor]] = {}

    # -- what the networks read ---------------------------------------------------------------
    def input_dim(self, obs_dim: int) -> int:
        """The size of what the networks read (an encoder's latent; default: the observation)."""
        return obs_dim

    @property
    def actor_in_key(self) -> str:
        return OBSERVATION_KEY if self.actor_view is None else ACTOR_INPUT_KEY

    @property
    def critic_in_key(self) -> str:
        return OBSERVATION_KEY if self.critic_view is None else CRITIC_INPUT_KEY

    def actor_module(self) -> nn.Module | None:
        """The tensordict module prepended to the actor, or ``None``."""
        return None if self.actor_view is None else MaskModule(self.actor_view, ACTOR_INPUT_KEY)

    def critic_module(self) -> nn.Module | None:
        """The tensordict module prepended to each critic, or ``None``."""
        return None if self.critic_view is None else MaskModule(self.critic_view, CRITIC_INPUT_KEY)

    # -- building the agent -------------------------------------------------------------------
    def setup(self, parts: AgentParts) -> None:
        """Called before the algorithm builds its networks (build what they read here)."""

    def attach(self, loss: nn.Module) -> None:
        """Called once the algorithm's TorchRL loss module exists (its functional parameters)."""

    def optimizers(self) -> dict[str, tuple[list[dict], list[int]]]:
        """Optimizers of the method's own, beyond the masks (which join the losses' optimizers):
        name -> (Adam param groups, each parameter's seed dimension in order)."""
        return {}

    def trained_parameters(self, loss: str) -> list[nn.Parameter]:
        """The mask parameters the gradient of ``loss`` must reach."""
        return [p for name in self.trained_by.get(loss, []) for p in self.masks[name].parameters()]

    # -- an update ----------------------------------------------------------------------------
    @contextmanager
    def sampled(self, noise) -> Iterator[None]:
        """Inside, every stochastic gate draws its ``eps`` (``[n_seeds, n_inputs]``, from each
        seed's own stream of ``noise``): one draw per update, shared by its actor and critic
        forwards. Outside, the gates are deterministic."""
        gates = [m for m in self.masks.values() if isinstance(m, StochasticGates)]
        for m in gates:
            m.noise = noise.normal(tuple(m.phi.shape), m.phi.dtype, m.phi.device)
        try:
            yield
        finally:
            for m in gates:
                m.noise = None

    def before_critic(self, batch: TensorDictBase) -> None:
        """Called before the critic loss, inside the update's precision context."""

    def before_actor(self, batch: TensorDictBase) -> None:
        """Called between the critic loss and the actor loss."""

    @contextmanager
    def critic_fixed(self) -> Iterator[None]:
        """Inside an actor loss the critic is a fixed function: TorchRL's losses detach the
        critic's parameters there, and this detaches the critic's view of the mask too, unless the
        actor loss trains that mask (``mask=shared``). Without it, the actor loss
        ``-Q(alpha * s, pi(s))`` would reach the critic's mask (``mask=critic``, ``separate``)."""
        view = self.critic_view
        name = next((n for n, m in self.masks.items() if view is not None and m is view.mask), None)
        if view is None or view.detach or name in self.trained_by.get("actor", []):
            yield
            return
        view.detach = True  # any view with a detach flag (a plugin's, MaDi's masker view)
        try:
            yield
        finally:
            view.detach = False

    def penalty(self, loss: str) -> Tensor | None:
        """``[n_seeds]`` added to ``loss`` (``"actor"``, ``"critic"``), ``None``: nothing. The
        default: the penalties of the masks ``loss`` trains that have one (stochastic gates')."""
        terms = [
            self.masks[name].penalty()
            for name in self.trained_by.get(loss, [])
            if hasattr(self.masks[name], "penalty")
        ]
        return None if not terms else torch.stack(terms).sum(0)

    def auxiliary_loss(self, batch: TensorDictBase) -> dict[str, Tensor]:
        """Per-seed ``[n_seeds]`` terms of an auxiliary loss, logged as ``loss_<name>``; the entry
        ``"aux"`` is added to the update's backward (SAC). Default: none."""
        return {}

    def after_step(self) -> None:
        """Called after the optimizers stepped (a target encoder's Polyak update, say)."""

    # -- what is recorded ---------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Every recorded gate or score: the masks', then the relevance scores'."""
        return [*self.masks, *self.relevance]

    @property
    def state_conditioned(self) -> list[str]:
        """The masks whose gates depend on the state (``madi``), not input masks."""
        return [name for name, mask in self.masks.items() if not isinstance(mask, InputMask)]

    def _record(self, window: str):
        records = getattr(self.actor_view, "records", None)
        return None if not records else records[window]

    @contextmanager
    def recording(self, window: str) -> Iterator[None]:
        """Inside, a state-conditioned mask records the gates its actor view applies into
        ``window``'s record (``"train"``: the updates' states, ``"eval"``: an evaluation's)."""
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
        a state-conditioned mask's mean gate over the states of ``window`` since
        :meth:`reset_records` (left out if there were none); the relevance scores."""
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
        ``window``; input masks have none."""
        record = self._record(window)
        return {} if record is None or record.spread() is None else {self.mode: record.spread()}

    def reset_records(self, window: str) -> None:
        record = self._record(window)
        if record is not None:
            record.reset()

    # -- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, dict[str, Tensor]]:
        """The masks' parameters (a method's other modules are registered with the loss module
        in :meth:`attach`, and checkpointed with it)."""
        return {name: mask.state_dict() for name, mask in self.masks.items()}

    def seed_state_dict(self, k: int) -> dict[str, dict[str, Tensor]]:
        """Seed ``k``'s mask parameters, the seed dimension (0) kept."""
        return {
            name: {key: p.detach()[k : k + 1].clone() for key, p in mask.state_dict().items()}
            for name, mask in self.masks.items()
        }

    def load_state_dict(self, state: Mapping[str, Mapping[str, Tensor]]) -> None:
        for name, mask in self.masks.items():
            mask.load_state_dict(state[name])


def routed_views(
    masks: Mapping[str, nn.Module], trained_by: Mapping[str, Sequence[str]], actor: str, critic: str
) -> tuple[MaskedInput, MaskedInput]:
    """The actor's and critic's views of masks ``actor`` and ``critic``: each detached unless its
    own loss trains that mask (the paper's Eq. 2 routing)."""
    return (
        MaskedInput(masks[actor], detach=actor not in trained_by.get("actor", [])),
        MaskedInput(masks[critic], detach=critic not in trained_by.get("critic", [])),
    )
