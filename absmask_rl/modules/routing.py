"""The input mask and its gradient routing for any PyTorch actor-critic agent (no TorchRL).

:func:`routed` returns the two views to put in front of someone else's actor and critic. The
network whose loss trains a mask sees ``alpha * s``; the other sees ``alpha.detach() * s`` (the
paper's Eq. 2: ``phi`` is updated through one loss only), so nothing but the designated loss's
``backward`` reaches ``phi``. The four routings are those of ``mask=critic|actor|separate|shared``:

- ``critic`` (-C): one mask, trained by the critic loss; the actor sees it detached.
- ``actor`` (-A): one mask, trained by the actor loss; the critic sees it detached.
- ``separate`` (-AC): an actor mask and a critic mask, each trained by its own network's loss.
- ``shared``: one mask trained by both losses (degenerate gates and near-zero returns for SAC, §5.2).

The views are :class:`~absmask_rl.modules.mask.MaskedInput` modules: they read the mask's live
parameters without registering them, so ``phi`` is in neither network's ``parameters()``. That is
what keeps a target critic right: built around the same view (construct it again and
``load_state_dict``, as CleanRL and Stable-Baselines3 do), it applies the current online mask
rather than a Polyak-averaged copy. It also means the mask's parameters go to an optimizer
explicitly: :meth:`Routed.parameters` says which loss's optimizer gets them. A copy made with
``copy.deepcopy`` of a network holding a view holds a frozen copy of the mask.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where a view is built: this table is read before torch is imported
    from torch import nn

    from absmask_rl.modules.mask import InputMask, MaskedInput

ROUTINGS: dict[str, tuple[str, ...]] = {  # routing -> the losses that train its mask(s)
    "critic": ("critic",),
    "actor": ("actor",),
    "separate": ("actor", "critic"),  # each its own network's mask
    "shared": ("actor", "critic"),  # one mask, both losses
}
LOSSES = ("actor", "critic")


@dataclass(frozen=True)
class Routed:
    """The actor's and the critic's views of the mask(s), and which loss trains each.

    Unpacks as ``actor_view, critic_view``. ``mode`` is one of :data:`ROUTINGS`."""

    actor: MaskedInput
    critic: MaskedInput
    mode: str

    def __iter__(self) -> Iterator[MaskedInput]:
        yield self.actor
        yield self.critic

    def masks(self) -> list[InputMask]:
        """The distinct masks behind the views (two for ``separate``, else one)."""
        a, c = self.actor.mask, self.critic.mask
        return [a] if a is c else [a, c]

    def parameters(self, loss: str) -> list[nn.Parameter]:
        """The mask parameters the gradient of ``loss`` (``"actor"`` or ``"critic"``) reaches: put
        them in that loss's optimizer. For ``shared`` both losses return the same ``phi``; give it
        one optimizer of its own and step it once per update on the summed gradients (Eq. 2 with
        ``L`` the sum of the two losses), as the project's agents do."""
        if loss not in LOSSES:
            raise ValueError(f"loss={loss!r} is invalid: must be one of {LOSSES}")
        view = getattr(self, loss)
        return [] if view.detach else list(view.mask.parameters())

    def critic_fixed(self) -> AbstractContextManager[None]:
        """Wrap the actor loss in this: it detaches the critic's view unless the actor loss trains
        the critic's mask (``shared``). Without it, SAC's and TD3's actor loss ``-Q(alpha * s,
        pi(s))`` sends a gradient to the critic's mask (``critic``, ``separate``) through the
        critic, as TorchRL's losses avoid by detaching the critic's parameters there. Agents that
        zero the critic optimizer's gradients before each critic ``backward`` (CleanRL, SB3)
        discard that gradient anyway; an agent that sums the losses before one ``backward`` does
        not."""
        return nullcontext() if self.mode == "shared" else self.critic.detached()


def routed(mask: InputMask | tuple[InputMask, InputMask], trained_by: str = "critic") -> Routed:
    """The views to prepend to an actor and a critic, routed as ``trained_by`` says.

    ``mask``: an :class:`~absmask_rl.modules.mask.InputMask` (or
    :class:`~absmask_rl.modules.mask.StochasticGates`) for ``critic``, ``actor`` and ``shared``;
    a pair ``(actor_mask, critic_mask)`` of two distinct masks for ``separate``. A view maps an
    input ``[..., n]`` to ``alpha * x`` of the same shape; a mask of ``n_seeds = K`` gates a seed
    batch ``[K, ..., n]`` (or seed-major ``[K * M, n]``) seed by seed."""
    from absmask_rl.modules.mask import Gate, MaskedInput

    if trained_by not in ROUTINGS:
        raise ValueError(f"trained_by={trained_by!r} is invalid: must be one of {tuple(ROUTINGS)}")
    if trained_by == "separate":
        if not (isinstance(mask, (tuple, list)) and len(mask) == 2):
            raise ValueError("trained_by='separate' needs a pair (actor_mask, critic_mask) of two masks")
        actor_mask, critic_mask = mask
        if actor_mask is critic_mask:
            raise ValueError("trained_by='separate' needs two distinct masks (the same one is 'shared')")
    elif isinstance(mask, (tuple, list)):
        raise ValueError(f"trained_by={trained_by!r} takes one mask; a pair is for 'separate'")
    else:
        actor_mask = critic_mask = mask
    for m in (actor_mask, critic_mask):
        if not isinstance(m, Gate):
            raise TypeError(f"expected a Gate (an InputMask, say), got {type(m).__name__}")
    if actor_mask is not critic_mask and actor_mask.phi.shape != critic_mask.phi.shape:
        raise ValueError(
            f"the two masks differ in shape: {tuple(actor_mask.phi.shape)} and {tuple(critic_mask.phi.shape)}"
        )
    losses = ROUTINGS[trained_by]  # separate: each view trained by its own loss
    return Routed(
        MaskedInput(actor_mask, detach="actor" not in losses),
        MaskedInput(critic_mask, detach="critic" not in losses),
        trained_by,
    )
