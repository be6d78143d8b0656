"""The method protocol: what SAC, TD3 and PPO ask of a mask method or baseline, and nothing else.

A *method* decides what each network reads (a view of the observation, or of a latent), which of
its parameters each loss trains, what it adds to which loss, and which per-input scores it
reports (recorded as ``alpha/...`` and scored by the gate AUROC). The algorithms call only the
hooks of :class:`Method`; none tests a method's name, so a new method is a subclass in a file of
its own, registered by name (:func:`absmask_rl.methods.registry.register_method`) or named by
``mask._target_`` (the *Extending* page of the docs). Each algorithm declares the hooks it calls
(``HOOKS`` on its agent); a method that overrides a hook its algorithm does not call is refused
when the run is built (:func:`refuse_unheard`).

Why views, not submodules (the paper's §4 routing with TorchRL's losses): ``SACLoss`` and
``TD3Loss`` turn the critic into functional parameters stacked over the Q nets and give the target
critic a Polyak copy of every critic parameter. A mask registered inside the critic would be untied
from the actor's (or duplicated per Q net) and the target critics would see a stale, soft-updated
mask. So a method owns its parameters (it is an ``nn.Module``: its state is its ``state_dict``,
every tensor of which leads with the seed dimension) and each network is prepended a module that
reads them without registering them (:class:`~absmask_rl.modules.mask.MaskModule`); which loss
trains them is the routing of :func:`~absmask_rl.modules.routing.routed`, the one implementation.

The life of a method in a run: built from its config and a :class:`MethodContext` (before the
agent); ``on("setup", parts)`` when the algorithm starts building its networks (the networks'
initialisation stream, the agent's noise), then :meth:`~Method.reads` per network and
:meth:`~Method.param_groups`; ``on("attach", loss)`` once the TorchRL loss exists; then, every
update, ``inside("sampled", noise)`` and ``inside("recording", "train")`` around the losses,
``on("before_critic", batch)`` / ``on("before_actor", batch)``, ``inside("critic_fixed")``
around the actor loss, :meth:`~Method.loss_terms` per loss, and ``on("after_step")`` after the
optimizers stepped. :meth:`~Method.scores` is read by the run's records.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from absmask_rl.methods.configs import MethodConfig
from absmask_rl.modules.mask import ACTOR_INPUT_KEY, CRITIC_INPUT_KEY, OBSERVATION_KEY, Gate, MaskModule
from absmask_rl.modules.routing import LOSSES, Routed

AUX_LOSS = "aux"  # the loss_terms entry added to the update's backward (stepped by param_groups' "aux")
PHASES = ("setup", "attach", "before_critic", "before_actor", "after_step")  # on(phase): on_<phase>
CONTEXTS = ("sampled", "recording", "critic_fixed")  # inside(what)
HOOKS = ("reads", "param_groups", "loss_terms", "scores", "inside", *(f"on_{p}" for p in PHASES))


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
    """What an algorithm hands a method when it builds its networks (``on("setup", parts)``): the
    observation and action sizes, each seed's network-initialisation generator (draws from it are
    in the order of the agent's networks), the agent's per-seed noise
    (:class:`~absmask_rl.modules.networks.SeedNoise`), its precision and discount."""

    obs_dim: int
    action_dim: int
    init_generators: Sequence[torch.Generator]
    noise: Any
    precision: Any
    gamma: float
    device: torch.device | str = "cpu"


class Reads(NamedTuple):
    """What a network reads: the batch key, the module prepended to it that writes that key
    (``None``: nothing prepended) and the size of what it reads."""

    key: str
    module: nn.Module | None
    dim: int


def view_reads(network: str, view: nn.Module | None, obs_dim: int) -> Reads:
    """``network`` reads ``view``'s output (``view.apply`` of the observation, under the network's
    own input key), or the observation as it is when ``view`` is ``None``."""
    if view is None:
        return Reads(OBSERVATION_KEY, None, obs_dim)
    key = ACTOR_INPUT_KEY if network == "actor" else CRITIC_INPUT_KEY
    return Reads(key, MaskModule(view, key), obs_dim)


class Method(nn.Module):
    """A mask method or baseline. The defaults are the full agent's (``mask=none``): no view, no
    parameter, nothing added; a subclass sets what it changes.

    Its members: ``Config`` (its config dataclass, which is also its declaration:
    :mod:`~absmask_rl.methods.configs`), ``name`` (its identity, ``Config.identity``: the name its
    runs are filed and labelled under), ``config`` and ``context`` (what it was built with),
    ``masks`` (name -> :class:`~absmask_rl.modules.mask.Gate` or a state-conditioned masker,
    recorded as ``alpha/<name>``), ``routed`` (the actor's and critic's views of the masks, as
    :func:`~absmask_rl.modules.routing.routed` gives them; ``None``: the observation as it is),
    and the hooks :meth:`reads`, :meth:`param_groups`, :meth:`loss_terms`, :meth:`scores`,
    :meth:`on` and :meth:`inside`.
    """

    Config: ClassVar[type] = MethodConfig

    def __init__(self, config: Any = None, context: MethodContext | None = None) -> None:
        super().__init__()
        self.config = self.Config() if config is None else config
        self.context = context
        self.name: str = self.config.identity
        self.masks = nn.ModuleDict()
        self.routed: Routed | None = None

    def reads(self, network: str, obs_dim: int) -> Reads:
        """What ``network`` (``"actor"``, ``"critic"``) reads of an ``obs_dim`` observation: by
        default the view of :attr:`routed` (the observation as it is when there is none)."""
        return view_reads(network, getattr(self.routed, network, None), obs_dim)

    def param_groups(self) -> dict[str, list[dict]]:
        """loss -> the Adam parameter groups of the method's parameters that loss trains.
        ``"actor"``/``"critic"``: they join that network's optimizer (a group's ``lr``, if any,
        is theirs; one both losses train gets an optimizer of its own); any other name (``"aux"``):
        an optimizer of the method's own, stepped on the backward of that :meth:`loss_terms`
        entry. Every parameter leads with the seed dimension."""
        lr = getattr(self.config, "lr", None)
        groups = {}
        for loss in LOSSES:
            params = [] if self.routed is None else self.routed.parameters(loss)
            if params:
                groups[loss] = [{"params": params} if lr is None else {"params": params, "lr": lr}]
        return groups

    def loss_terms(self, loss: str, batch: TensorDictBase | None = None) -> dict[str, Tensor]:
        """Per-seed ``[n_seeds]`` terms for ``loss`` (``"critic"``, ``"actor"``, ``"aux"``): the
        entry named ``loss`` is added to it, the others are logged as ``loss_<name>``. Default:
        the penalties of the gates that ``loss`` trains (stochastic gates')."""
        view = getattr(self.routed, loss, None) if loss in LOSSES else None
        trained = [] if view is None or view.detach else [view.mask]
        terms = [p for mask in trained if isinstance(mask, Gate) and (p := mask.penalty()) is not None]
        return {} if not terms else {loss: torch.stack(terms).sum(0)}

    def scores(self, window: str = "train", reset: bool = False) -> tuple[dict, dict]:
        """``(gates, spreads)``: every recorded score, detached, ``[n_seeds, n_inputs]`` (``None``
        while a state-conditioned mask has seen no state of ``window``), and ``[n_seeds]`` per
        state-conditioned mask, its gates' spread across the states of ``window`` (``"train"``:
        the updates' batches, ``"eval"``: an evaluation's); ``reset``: start ``window`` afresh
        after reading it. Default: each gate's ``alpha``."""
        return {name: m.alpha().detach() for name, m in self.masks.items() if isinstance(m, Gate)}, {}

    def on(self, phase: str, arg: Any = None) -> None:
        """The phase hook: calls ``on_<phase>(arg)`` where a subclass defines one (:data:`PHASES`:
        ``setup`` (the :class:`AgentParts`), ``attach`` (the TorchRL loss), ``before_critic`` /
        ``before_actor`` (the batch, inside the update's precision context), ``after_step``)."""
        handler = getattr(type(self), f"on_{phase}", None)
        if handler is not None:
            handler(self, arg)

    @contextmanager
    def inside(self, what: str, arg: Any = None) -> Iterator[None]:
        """The contexts of an update (:data:`CONTEXTS`). ``"sampled"`` (``arg``: the agent's
        noise): every gate's :meth:`~absmask_rl.modules.mask.Gate.sampled`, one draw per update
        shared by its actor and critic forwards. ``"recording"`` (``arg``: a window): a
        state-conditioned mask records the gates it applies (none by default).
        ``"critic_fixed"``: the actor loss's critic is a fixed function, its view of the mask
        detached too unless the actor loss trains that mask
        (:meth:`~absmask_rl.modules.routing.Routed.critic_fixed`)."""
        with ExitStack() as stack:
            if what == "sampled":
                for mask in self.masks.values():
                    if isinstance(mask, Gate):
                        stack.enter_context(mask.sampled(arg))
            elif what == "critic_fixed" and self.routed is not None:
                stack.enter_context(self.routed.critic_fixed())
            yield


class UnheardHookError(ValueError):
    """A method overrides a hook its algorithm never calls (one line; ``run.py`` prints it)."""


def refuse_unheard(method: Method, agent: type, algorithm: str) -> None:
    """Refuse, in one line, a method that overrides a hook ``agent`` (its class) does not call
    (``agent.HOOKS``): that hook would silently do nothing in this algorithm."""
    cls = type(method)
    for hook in HOOKS:
        if getattr(cls, hook, None) is not getattr(Method, hook, None) and hook not in agent.HOOKS:
            raise UnheardHookError(
                f"mask={method.name!r} is invalid for algo={algorithm}: {cls.__name__} overrides "
                f"{hook}, which {agent.__name__} never calls (it calls: {', '.join(sorted(agent.HOOKS))})"
            )
