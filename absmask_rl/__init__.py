"""absmask-rl. Importing the package registers its Gymnasium environment,
``absmask_rl/Distracted-v0`` (:class:`absmask_rl.interop.gymnasium_env.DistractedEnv`), the way
Gymnasium 1.x packages do: ``gymnasium.make("absmask_rl:absmask_rl/Distracted-v0", ...)`` imports
this package first. Only Gymnasium is imported here; torch, TorchRL and the envs load when the env
is made."""

ENV_ID = "absmask_rl/Distracted-v0"


def _register_envs() -> None:
    import gymnasium

    if ENV_ID not in gymnasium.registry:  # a re-import (importlib.reload) registers nothing twice
        gymnasium.register(id=ENV_ID, entry_point="absmask_rl.interop.gymnasium_env:DistractedEnv")


_register_envs()
