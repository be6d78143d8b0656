"""The input mask in Stable-Baselines3's SAC, through SB3's own extension points: a policy class
(a subclass of SB3's ``SACPolicy``, its options in ``policy_kwargs``) whose actor and critics get
a features extractor that gates the observation first::

    from stable_baselines3 import SAC
    from absmask_rl.interop.sb3 import MaskedSACPolicy
    model = SAC(MaskedSACPolicy, env, policy_kwargs={"mask": "critic"})

With ``mask="critic"`` the critic's extractor sees ``alpha * s`` and the actor's
``alpha.detach() * s`` (-C, the paper's Eq. 2) and ``phi`` joins the critic's optimizer;
``"actor"`` the other way round (-A). Needs the ``sb3`` extra (``pip install absmask-rl[sb3]``);
``examples/sb3_sac.py`` trains it on ``absmask_rl/Distracted-v0``.
"""

from __future__ import annotations

import warnings

import torch
from gymnasium import spaces

try:
    with warnings.catch_warnings():  # SB3's import silences tqdm's experimental warning process-wide
        from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
        from stable_baselines3.sac.policies import SACPolicy
except ImportError as error:  # an optional extra: say which one
    raise ImportError(
        "absmask_rl.interop.sb3 needs Stable-Baselines3: pip install 'absmask-rl[sb3]'"
    ) from error

from absmask_rl.modules.mask import InputMask, MaskedInput
from absmask_rl.modules.routing import routed

MODES = ("critic", "actor")


class Gated(BaseFeaturesExtractor):
    """``inner(view(s))``: the mask's view in front of SB3's usual features extractor (a flatten)."""

    def __init__(self, view: MaskedInput, inner: BaseFeaturesExtractor, space: spaces.Space) -> None:
        super().__init__(space, inner.features_dim)
        self.view, self.inner = view, inner

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.inner(self.view(observations))


class MaskedSACPolicy(SACPolicy):
    """SB3's ``SACPolicy`` with one input mask, routed as ``mask`` says (``critic`` or ``actor``).

    The mask belongs to the policy (saved, loaded and moved with it), not to the actor or the
    critics, and each network's extractor holds a view that reads it without registering it. So
    SB3's target critic, built by ``make_critic`` and Polyak-averaged over the critic's
    ``parameters()``, applies the live mask, and the mask's parameters are added to the optimizer
    of the loss that trains it. SB3 runs each loss's ``backward`` after zeroing its own optimizer,
    so the gradient SAC's actor loss sends through the critic to a critic-trained mask is discarded
    before the critic's step.
    """

    def __init__(self, *args, mask: str = "critic", **kwargs) -> None:
        if mask not in MODES:
            raise ValueError(f"mask={mask!r} is invalid: this policy routes one mask, one of {MODES}")
        if kwargs.get("share_features_extractor"):
            raise ValueError("share_features_extractor=True would give the critic the actor's view")
        self.mask_mode = mask
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        (n_inputs,) = self.observation_space.shape
        self.input_mask = InputMask(n_inputs)  # phi = 0: every gate at 0.5
        self.routing = routed(self.input_mask, self.mask_mode)
        super()._build(lr_schedule)
        for loss, net in (("actor", self.actor), ("critic", self.critic)):
            if self.routing.parameters(loss):
                net.optimizer.add_param_group({"params": self.routing.parameters(loss)})

    def make_actor(self, features_extractor=None):
        view = Gated(self.routing.actor, self.make_features_extractor(), self.observation_space)
        return super().make_actor(features_extractor or view)

    def make_critic(self, features_extractor=None):
        view = Gated(self.routing.critic, self.make_features_extractor(), self.observation_space)
        return super().make_critic(features_extractor or view)

    def _get_constructor_parameters(self) -> dict:
        return {**super()._get_constructor_parameters(), "mask": self.mask_mode}
