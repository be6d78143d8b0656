"""Stable-Baselines3's SAC on ``absmask_rl/Distracted-v0``, with the input mask trained by the critic.

The mask enters through SB3's own extension points: a policy class (a subclass of SB3's
``SACPolicy``, its options in ``policy_kwargs``) whose actor and critics get a features extractor
that gates the observation first. The critic's extractor sees ``alpha * s`` and the actor's
``alpha.detach() * s`` (-C, the paper's Eq. 2); ``phi`` joins the critic's optimizer.
``--mask none`` is SB3's plain ``MlpPolicy`` (the full agent). Needs the ``sb3`` extra
(``pip install -e .[sb3]``).

    python examples/sb3_sac.py --task cartpole-balance --mask critic --total-frames 20000
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np
import torch
from scipy.stats import mannwhitneyu
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import SACPolicy

import absmask_rl
from absmask_rl.modules.mask import InputMask, MaskedInput
from absmask_rl.modules.routing import routed


class Gated(BaseFeaturesExtractor):
    """``inner(view(s))``: the mask's view in front of SB3's usual features extractor (a flatten)."""

    def __init__(self, view: MaskedInput, inner: BaseFeaturesExtractor) -> None:
        super().__init__(inner._observation_space, inner.features_dim)
        self.view, self.inner = view, inner

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.inner(self.view(observations))


class MaskedSACPolicy(SACPolicy):
    """SB3's ``SACPolicy`` with one input mask, routed as ``mask`` says (``critic`` or ``actor``).

    The mask belongs to the policy (saved and moved with it), not to the actor or the critics, and
    each network's extractor holds a view that reads it without registering it. So SB3's target
    critic, built by ``make_critic`` and Polyak-averaged over the critic's ``parameters()``, applies
    the live mask, and the mask's parameters are added to the optimizer of the loss that trains it.
    SB3 runs each loss's ``backward`` after zeroing its own optimizer, so the gradient SAC's actor
    loss sends through the critic to a critic-trained mask is discarded before the critic's step.
    """

    def __init__(self, *args, mask: str = "critic", **kwargs) -> None:
        if mask not in ("critic", "actor"):
            raise ValueError(f"mask={mask!r} is invalid: this policy routes one mask, 'critic' or 'actor'")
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
        return super().make_actor(
            features_extractor or Gated(self.routing.actor, self.make_features_extractor())
        )

    def make_critic(self, features_extractor=None):
        return super().make_critic(
            features_extractor or Gated(self.routing.critic, self.make_features_extractor())
        )

    def _get_constructor_parameters(self) -> dict:
        return {**super()._get_constructor_parameters(), "mask": self.mask_mode}


class EpisodeReturns(BaseCallback):
    """Prints each finished episode's return (from the ``Monitor`` wrapper SB3 adds)."""

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                print(f"step={self.num_timesteps} episodic_return={info['episode']['r']:.1f}", flush=True)
        return True


def gate_auroc(alpha: np.ndarray, relevant: np.ndarray) -> float:
    """``P(alpha_relevant > alpha_distractor)``: Mann-Whitney ``U`` over ``n_relevant * n_distractors``."""
    if relevant.all() or not relevant.any():  # a projection mixes every input: none is relevant
        return float("nan")
    u = mannwhitneyu(alpha[relevant], alpha[~relevant]).statistic
    return float(u / (relevant.sum() * (~relevant).sum()))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="cartpole-balance", help="a dm_control <domain>-<task> or Gymnasium id")
    p.add_argument("--distractors", default="paper", help="a distractor family (conf/distractors/)")
    p.add_argument("--n-controllable", type=int, default=20)
    p.add_argument("--n-uncontrollable", type=int, default=20)
    p.add_argument("--mask", default="critic", choices=["none", "critic", "actor"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--total-frames", type=int, default=50_000)
    args = p.parse_args()
    gymnasium.register_envs(absmask_rl)
    env = gymnasium.make(
        "absmask_rl/Distracted-v0",
        task=args.task,
        distractors=args.distractors,
        n_controllable=args.n_controllable,
        n_uncontrollable=args.n_uncontrollable,
    )
    policy, kwargs = ("MlpPolicy", {}) if args.mask == "none" else (MaskedSACPolicy, {"mask": args.mask})
    model = SAC(
        policy,
        env,
        policy_kwargs=kwargs,
        learning_starts=min(1000, args.total_frames // 2),
        buffer_size=args.total_frames,
        seed=args.seed,
        device="cpu",
    )
    model.learn(total_timesteps=args.total_frames, callback=EpisodeReturns())
    if args.mask != "none":
        alpha = model.policy.input_mask.alpha().detach().numpy()[0]
        relevant = env.unwrapped.relevant_mask
        rel, dis, auroc = alpha[relevant].mean(), alpha[~relevant].mean(), gate_auroc(alpha, relevant)
        print(f"gates[{args.mask}]: relevant {rel:.3f}, distractors {dis:.3f}, auroc {auroc:.3f}")
    env.close()


if __name__ == "__main__":
    main()
