"""Stable-Baselines3's SAC on ``absmask_rl/Distracted-v0``, with the input mask trained by the critic.

The mask enters through SB3's own extension points, as the package's
:class:`absmask_rl.interop.sb3.MaskedSACPolicy` (a subclass of SB3's ``SACPolicy``, its options in
``policy_kwargs``): the critic's features extractor sees ``alpha * s`` and the actor's
``alpha.detach() * s`` (-C, the paper's Eq. 2); ``phi`` joins the critic's optimizer.
``--mask none`` is SB3's plain ``MlpPolicy`` (the full agent). Needs the ``sb3`` extra
(``pip install -e .[sb3]``).

    python examples/sb3_sac.py --task cartpole-balance --mask critic --total-frames 20000
"""

from __future__ import annotations

import argparse
import sys

import gymnasium
import numpy as np
from scipy.stats import mannwhitneyu
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger

import absmask_rl
from absmask_rl.envs import configure
from absmask_rl.interop.sb3 import MaskedSACPolicy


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
    configure()  # as run.py does: a headless MuJoCo renderer without a display, before dm_control loads
    gymnasium.register_envs(absmask_rl)
    try:
        env = gymnasium.make(
            "absmask_rl/Distracted-v0",
            task=args.task,
            distractors=args.distractors,
            n_controllable=args.n_controllable,
            n_uncontrollable=args.n_uncontrollable,
        )
    except ValueError as e:  # a bad --task, --distractors or count: the env's own one line
        sys.exit(f"error: {e}")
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
    # SB3's default logger makes an empty tempdir/SB3-<time> folder on every run, even with verbose=0
    # (its configure() makes one when given none): a logger without outputs writes nothing.
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=args.total_frames, callback=EpisodeReturns())
    if args.mask != "none":
        alpha = model.policy.input_mask.alpha().detach().numpy()[0]
        relevant = env.unwrapped.relevant_mask
        rel, dis, auroc = alpha[relevant].mean(), alpha[~relevant].mean(), gate_auroc(alpha, relevant)
        print(f"gates[{args.mask}]: relevant {rel:.3f}, distractors {dis:.3f}, auroc {auroc:.3f}")
    env.close()


if __name__ == "__main__":
    main()
