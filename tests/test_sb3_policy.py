"""``absmask_rl.interop.sb3.MaskedSACPolicy``, the mask in Stable-Baselines3's SAC, as an installed
package offers it: routed to the loss it names, trained by that loss only, saved with the model."""

from __future__ import annotations

import gymnasium
import pytest
import torch

pytest.importorskip("stable_baselines3", reason="stable_baselines3 is not installed (pip install -e .[sb3])")
from stable_baselines3 import SAC  # noqa: E402
from stable_baselines3.common.logger import Logger  # noqa: E402

import absmask_rl  # noqa: E402
from absmask_rl.interop.sb3 import MaskedSACPolicy  # noqa: E402


def model(mask: str) -> SAC:
    gymnasium.register_envs(absmask_rl)
    env = gymnasium.make(
        "absmask_rl/Distracted-v0", task="cartpole-balance", n_controllable=3, n_uncontrollable=3
    )
    kwargs = {"mask": mask, "net_arch": [32, 32]}
    sac = SAC(
        MaskedSACPolicy, env, policy_kwargs=kwargs, learning_starts=40, batch_size=16, seed=0, device="cpu"
    )
    sac.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes tempdir/SB3-<time> per learn
    return sac


def in_optimizer(net, param: torch.Tensor) -> bool:
    return any(p is param for group in net.optimizer.param_groups for p in group["params"])


@pytest.mark.parametrize(("mask", "trained_by"), [("critic", "critic"), ("actor", "actor")])
def test_the_mask_joins_only_its_loss_optimizer_and_learns(mask, trained_by):
    sac = model(mask)
    policy = sac.policy
    (phi,) = policy.input_mask.parameters()
    owners = {name for name in ("actor", "critic") if in_optimizer(getattr(policy, name), phi)}
    assert owners == {trained_by}
    before = phi.detach().clone()
    sac.learn(total_timesteps=80)
    assert not torch.equal(phi.detach(), before), "the mask's loss moved no gate"


def test_the_actor_loss_leaves_a_critic_trained_mask_alone():
    policy = model("critic").policy
    obs = torch.rand(4, policy.observation_space.shape[0])
    policy.actor(obs).sum().backward()
    (phi,) = policy.input_mask.parameters()
    assert phi.grad is None or not phi.grad.any()
    policy.critic(obs, torch.zeros(4, 1))[0].sum().backward()
    assert phi.grad is not None and phi.grad.any()


def test_the_mask_is_saved_and_loaded_with_the_model(tmp_path):
    sac = model("actor")  # not the default: the mode must travel with the model
    sac.learn(total_timesteps=60)
    sac.save(tmp_path / "sac.zip")
    loaded = SAC.load(tmp_path / "sac.zip", device="cpu")
    sac.policy.save(tmp_path / "policy.pt")  # the policy alone, through its constructor parameters
    policy = MaskedSACPolicy.load(tmp_path / "policy.pt", device="cpu")
    for saved in (loaded.policy, policy):
        assert saved.mask_mode == "actor"
        assert torch.equal(saved.input_mask.alpha(), sac.policy.input_mask.alpha())


def test_an_unknown_mask_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match=r"mask='separate' is invalid.*'critic', 'actor'"):
        model("separate")
