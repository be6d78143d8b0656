"""The ``algo`` group's schemas: one dataclass per algorithm, as ``conf/algo/<name>.yaml`` has it.

OmegaConf checks an ``algo`` entry against its schema before any rule compares its values
(:func:`absmask_rl.run.config.validate`), so ``algo.gamma=abc`` or an unknown ``algo.*`` key is one
line naming the key and the type; the rules across fields (``batch_size`` within the replay
capacity, ``num_minibatches`` dividing the rollout) stay in the run's config checks. A plugin's
algorithm brings its own schema (:func:`absmask_rl.run.algorithms.register_algorithm`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class NetworksConfig:
    name: str = "sac"
    family: str = "off_policy"  # off_policy | on_policy: the loop
    total_frames: int = 1_000_000
    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    activation: str = "relu"
    layer_norm: bool = False
    gamma: float = 0.99
    max_grad_norm: float | None = None


@dataclass
class OffPolicyConfig(NetworksConfig):
    num_q_nets: int = 2
    tau: float = 0.005
    batch_size: int = 256
    buffer_size: int = 1_000_000
    learning_starts: int = 10_000
    utd_ratio: int = 1
    frames_per_batch: int = 1
    actor_lr: float = 3.0e-4
    critic_lr: float = 1.0e-3


@dataclass
class SACConfig(OffPolicyConfig):
    alpha_lr: float = 1.0e-3
    alpha_init: float = 1.0
    target_entropy: Any = "auto"  # "auto" or a number


@dataclass
class TD3Config(OffPolicyConfig):
    name: str = "td3"
    policy_delay: int = 2
    target_noise: float = 0.2
    target_noise_clip: float = 0.5
    exploration_noise: float = 0.1


@dataclass
class PPOConfig(NetworksConfig):
    name: str = "ppo"
    family: str = "on_policy"
    gae_lambda: float = 0.95
    frames_per_batch: int = 2000
    num_minibatches: int = 40
    epochs: int = 10
    lr: float = 3.0e-4
    anneal_lr: bool = True
    clip_epsilon: float = 0.2
    clip_value: bool = True
    entropy_coeff: float = 0.0
    critic_coeff: float = 0.5
    normalize_advantage: bool = True
    init_log_std: float = 0.0
    normalize_observations: bool = True
    obs_clip: float = 10.0
    normalize_rewards: bool = True
    reward_clip: float = 10.0
