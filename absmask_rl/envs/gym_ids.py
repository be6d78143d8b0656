"""Gymnasium ids as ``task.id`` names them: checked (registered, a continuous ``Box`` action
space, a time limit) and made, with no TorchRL, so ``run.py`` checks a task before torch is
imported."""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Mapping

import gymnasium
from gymnasium.spaces import Box


def check_gym_id(env_id: str, max_episode_steps: int | None = None, kwargs: Mapping | None = None) -> None:
    """Raise ``ValueError`` (one line) unless ``env_id`` is a registered Gymnasium id whose env
    has a continuous ``Box`` action space and a time limit."""
    module, _, bare = env_id.rpartition(":")
    if module:  # Gymnasium's "module:EnvId": the module registers the id when imported
        try:
            importlib.import_module(module)
        except Exception as e:
            raise ValueError(f"task.id={env_id!r}: module {module!r} cannot be imported ({e})") from None
        env_id = bare
    if env_id not in gymnasium.registry:
        close = difflib.get_close_matches(env_id, list(gymnasium.registry), n=3)
        hint = f" (closest: {', '.join(close)})" if close else ""
        raise ValueError(f"task.id={env_id!r} is not a registered Gymnasium id{hint}")
    env = make_gym(env_id, max_episode_steps, kwargs)
    try:
        space = env.action_space
        if not isinstance(space, Box) or len(space.shape) != 1:
            raise ValueError(
                f"task.id={env_id!r} has the action space {space}: SAC, TD3 and PPO here need a "
                "continuous, one-dimensional Box action space"
            )
        if env.spec is None or env.spec.max_episode_steps is None:
            raise ValueError(f"task.id={env_id!r} has no time limit: set task.max_episode_steps")
    finally:
        env.close()


def make_gym(
    env_id: str, max_episode_steps: int | None = None, kwargs: Mapping | None = None
) -> gymnasium.Env:
    """``gymnasium.make(env_id)`` without the passive env checker (it checks the first steps only,
    and costs on every one), with the task's ``max_episode_steps`` and ``kwargs``."""
    extra = {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}
    return gymnasium.make(env_id, disable_env_checker=True, **extra, **dict(kwargs or {}))
