"""Checks on the composed config, run before any env is built: one clear error per bad value.

Unknown group choices (``task=``, ``mask=``, ``algo=``...) are rejected by Hydra itself with the
list of available options; this module checks the values inside the groups. It imports no torch
(the declarations it reads are torch-free: :mod:`~absmask_rl.methods.configs`,
:mod:`~absmask_rl.algos.configs`, :mod:`~absmask_rl.modules.options`,
:mod:`~absmask_rl.envs.tasks`, :mod:`~absmask_rl.envs.kind_specs`), so ``run.py`` answers a
bad config in a second, before torch's own seconds of import. The task and distractor options
follow :mod:`~absmask_rl.envs.option_rules`, the rules the Gymnasium env applies too.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from absmask_rl.envs.distractor_family import STRUCTURE
from absmask_rl.envs.option_rules import check_distractors, check_task_options, is_number
from absmask_rl.envs.tasks import GENERIC_GYM_HINT, TaskSpec
from absmask_rl.modules.options import ACTIVATIONS, COMPILE_MODES, PRECISIONS
from absmask_rl.run import memory_estimate
from absmask_rl.run.algorithms import AGENTS, LOOPS, SCHEMAS

EVAL_SOURCES = ("eval_env", "training_episodes")
BACKENDS = ("wandb", "csv", "tensorboard", "none")  # logger.backend (run.loggers makes each)
WANDB_MODES = ("offline", "online")


# Keys added after runs were first written, with the value an absent key means: a run directory
# saved before them resumes, evaluates and reports as the paper's family it ran.
ADDED_KEYS = {
    **{f"distractors.{k}": v for k, v in STRUCTURE.items()},
    "task.backend": "dmc",
    "task.time_limit": None,
    "algo.layer_norm": False,
    "aux.name": "none",
    "compile": False,
    "compile_mode": "default",
    "plugins": [],
}
RENAMED_KEYS = {"mask.lambda": "mask.lam"}  # old -> new (a Python keyword cannot be a dataclass field)


def with_renamed_keys(cfg: DictConfig) -> DictConfig:
    """``cfg`` with every key of :data:`RENAMED_KEYS` it has under its old name moved to the new."""
    for old, new in RENAMED_KEYS.items():
        value = OmegaConf.select(cfg, old, default="<absent>")
        if value != "<absent>":
            parent, leaf = old.rsplit(".", 1)
            with open_dict(cfg):
                OmegaConf.select(cfg, parent).pop(leaf)
                OmegaConf.update(cfg, new, value, force_add=True)
    return cfg


def with_added_keys(cfg: DictConfig) -> DictConfig:
    """``cfg`` with every key of :data:`ADDED_KEYS` it lacks set to its old meaning."""
    for key, value in ADDED_KEYS.items():
        if OmegaConf.select(cfg, key, default="<absent>") == "<absent>":
            OmegaConf.update(cfg, key, value, force_add=True)
    return cfg


def load_saved_config(path: Path) -> DictConfig:
    """A run directory's ``config.yaml``, with the keys added since it was written."""
    return with_added_keys(with_renamed_keys(OmegaConf.load(path)))


class ConfigError(ValueError):
    """A config value outside its allowed range; the message names the key, value and the rule."""


def _require(ok: bool, key: str, value: object, rule: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r} is invalid: {rule}")


def _positive_int(cfg: DictConfig, key: str, allow_zero: bool = False) -> None:
    value = _select(cfg, key)
    low = 0 if allow_zero else 1
    _require(
        isinstance(value, int) and not isinstance(value, bool) and value >= low,
        key,
        value,
        f"must be an integer >= {low}",
    )


def _hidden_sizes(cfg: DictConfig, key: str, allow_empty: bool) -> None:
    value = _select(cfg, key)
    ok = OmegaConf.is_list(value) and all(
        isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in value
    )
    _require(
        ok and (allow_empty or len(value) > 0),
        key,
        list(value) if OmegaConf.is_list(value) else value,
        "must be a list of positive integers" + ("" if allow_empty else ", not empty"),
    )


def _positive_float(cfg: DictConfig, key: str) -> None:
    value = _select(cfg, key)
    _require(is_number(value) and value > 0, key, value, "must be a finite number > 0")


def _non_negative_float(cfg: DictConfig, key: str) -> None:
    value = _select(cfg, key)
    _require(is_number(value) and value >= 0, key, value, "must be a finite number >= 0")


def _checked(rules: Callable[..., object], *args: object) -> None:
    """The shared rules of :mod:`~absmask_rl.envs.option_rules`, their ``ValueError`` as ours."""
    try:
        rules(*args)
    except ValueError as e:
        raise ConfigError(str(e)) from None


def _select(cfg: DictConfig, key: str) -> object:
    node: object = cfg
    for part in key.split("."):
        node = node[part]  # type: ignore[index]
    return node


def _validate_compile(cfg: DictConfig, device: str) -> None:
    enabled, mode = cfg.get("compile", False), cfg.get("compile_mode", "default")
    _require(isinstance(enabled, bool), "compile", enabled, "must be true or false")
    _require(mode in COMPILE_MODES, "compile_mode", mode, f"must be one of {COMPILE_MODES}")
    if enabled and mode == "reduce-overhead":
        _require(device.startswith("cuda"), "compile_mode", mode, "uses CUDA graphs: it needs device=cuda")


def validate(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` on the first invalid value."""
    algos = sorted(AGENTS)
    _require(cfg.algo.name in AGENTS, "algo.name", cfg.algo.name, f"must be one of {algos}")
    _typed(cfg, "algo", SCHEMAS.get(cfg.algo.name))  # types before any rule compares values
    _require(isinstance(cfg.seed, int) and cfg.seed >= 0, "seed", cfg.seed, "must be an integer >= 0")
    _require(
        isinstance(cfg.resume, bool) or cfg.resume == "auto",
        "resume",
        cfg.resume,
        "must be true, false or auto (or a job directory: resume=<dir>)",
    )
    for key in ("replay_check", "overwrite"):
        value = cfg.get(key, key == "replay_check")
        _require(isinstance(value, bool), key, value, "must be true or false")
    _require(
        not (cfg.get("overwrite", False) and cfg.resume),
        "overwrite",
        True,
        "starts a job over, resume continues it: give one of them",
    )
    _positive_int(cfg, "batch_seeds")
    _require(cfg.precision in PRECISIONS, "precision", cfg.precision, f"must be one of {PRECISIONS}")
    device = str(cfg.device)
    _require(
        device == "cpu" or device.startswith("cuda"), "device", device, "must be 'cpu', 'cuda' or 'cuda:N'"
    )
    if device.startswith("cuda"):
        import torch

        _require(torch.cuda.is_available(), "device", device, "CUDA is not available on this machine")

    _validate_compile(cfg, device)
    _validate_task(cfg)
    _validate_distractors(cfg)
    _validate_method(cfg)
    _validate_algo(cfg)
    _validate_eval(cfg)
    _positive_int(cfg, "log_interval")
    too_large = memory_estimate.too_large(cfg)  # after the types: it multiplies them
    if too_large is not None:
        raise ConfigError(too_large)
    if cfg.num_threads is not None:
        _positive_int(cfg, "num_threads")
    _require(
        cfg.logger.backend in BACKENDS, "logger.backend", cfg.logger.backend, f"must be one of {BACKENDS}"
    )
    if cfg.logger.backend == "wandb":
        _require(
            cfg.logger.mode in WANDB_MODES, "logger.mode", cfg.logger.mode, f"must be one of {WANDB_MODES}"
        )


def _validate_task(cfg: DictConfig) -> None:
    """The task exists on its backend (closest names when it does not), with a continuous
    action space and a time limit."""
    _checked(check_task_options, OmegaConf.to_container(cfg.task, resolve=True))
    kwargs = OmegaConf.select(cfg, "task.kwargs")
    _require(kwargs is None or OmegaConf.is_dict(kwargs), "task.kwargs", kwargs, "must be a mapping")
    if OmegaConf.select(cfg, "task.backend") == "gym" and OmegaConf.is_missing(cfg.task, "id"):
        raise ConfigError(f"task.id is missing: {GENERIC_GYM_HINT}")
    try:
        TaskSpec.from_config(OmegaConf.to_container(cfg.task, resolve=True)).check()
    except ValueError as e:
        raise ConfigError(str(e)) from None


def _validate_distractors(cfg: DictConfig) -> None:
    _checked(check_distractors, OmegaConf.to_container(cfg.distractors, resolve=True))


def _typed(cfg: DictConfig, group: str, schema: type | None) -> None:
    """``cfg[group]`` against its dataclass ``schema`` (types, unknown keys), one line if not."""
    if schema is None:
        return
    from absmask_rl.methods.registry import MethodError, typed_config

    try:
        typed_config(schema, cfg[group], group)
    except MethodError as e:
        raise ConfigError(str(e)) from None


def _validate_method(cfg: DictConfig) -> None:
    """The method's own checks: its config entry against its dataclass (types, unknown keys), then
    its rules (:meth:`absmask_rl.methods.base.Method.check`, the algorithms it supports included)."""
    from absmask_rl.methods.registry import MethodError, checked_method

    try:
        checked_method(cfg)
    except MethodError as e:
        raise ConfigError(str(e)) from None


def _validate_algo(cfg: DictConfig) -> None:
    a = cfg.algo
    _require(a.family in LOOPS, "algo.family", a.family, f"must be one of {sorted(LOOPS)}")
    _positive_int(cfg, "total_frames")
    _require(0 <= a.gamma <= 1, "algo.gamma", a.gamma, "must be in [0, 1]")
    _require(
        a.activation in ACTIVATIONS, "algo.activation", a.activation, f"must be one of {list(ACTIVATIONS)}"
    )
    _hidden_sizes(cfg, "algo.hidden_sizes", allow_empty=False)
    layer_norm = a.get("layer_norm", False)
    _require(isinstance(layer_norm, bool), "algo.layer_norm", layer_norm, "must be true or false")
    _require(
        not (layer_norm and a.name == "ppo"),
        "algo.layer_norm",
        layer_norm,
        "is for SAC and TD3 (PPO's MLPs follow the paper's Appendix C.2)",
    )
    if a.max_grad_norm is not None:
        _positive_float(cfg, "algo.max_grad_norm")
    if a.family == "off_policy":
        _validate_off_policy(cfg)
    if a.name == "sac":
        for key in ("alpha_lr", "alpha_init"):
            _positive_float(cfg, f"algo.{key}")
        _require(
            a.target_entropy == "auto" or is_number(a.target_entropy),
            "algo.target_entropy",
            a.target_entropy,
            "must be 'auto' or a finite number",
        )
    if a.family == "on_policy":
        _validate_on_policy(cfg)
    if a.name == "td3":
        _positive_int(cfg, "algo.policy_delay")
        for key in ("target_noise", "target_noise_clip", "exploration_noise"):
            _non_negative_float(cfg, f"algo.{key}")


def _validate_off_policy(cfg: DictConfig) -> None:
    a = cfg.algo
    for key in ("batch_size", "buffer_size", "utd_ratio", "frames_per_batch", "num_q_nets"):
        _positive_int(cfg, f"algo.{key}")
    _positive_int(cfg, "algo.learning_starts", allow_zero=True)
    for key in ("actor_lr", "critic_lr", "tau"):
        _positive_float(cfg, f"algo.{key}")
    _require(a.tau <= 1, "algo.tau", a.tau, "must be in (0, 1]")
    _require(
        cfg.total_frames > a.learning_starts,
        "total_frames",
        cfg.total_frames,
        f"must be greater than algo.learning_starts={a.learning_starts} (no update would ever run)",
    )
    _require(
        a.batch_size <= min(a.buffer_size, cfg.total_frames),
        "algo.batch_size",
        a.batch_size,
        "must not exceed the replay capacity min(algo.buffer_size, total_frames)",
    )


def _validate_on_policy(cfg: DictConfig) -> None:
    a = cfg.algo
    for key in ("frames_per_batch", "num_minibatches", "epochs"):
        _positive_int(cfg, f"algo.{key}")
    _require(
        a.frames_per_batch % a.num_minibatches == 0,
        "algo.num_minibatches",
        a.num_minibatches,
        f"must divide algo.frames_per_batch={a.frames_per_batch}",
    )
    for key in ("lr", "clip_epsilon", "critic_coeff", "obs_clip", "reward_clip"):
        _positive_float(cfg, f"algo.{key}")
    _require(0 <= a.gae_lambda <= 1, "algo.gae_lambda", a.gae_lambda, "must be in [0, 1]")
    _non_negative_float(cfg, "algo.entropy_coeff")
    _require(is_number(a.init_log_std), "algo.init_log_std", a.init_log_std, "must be a finite number")
    for key in (
        "anneal_lr",
        "clip_value",
        "normalize_advantage",
        "normalize_observations",
        "normalize_rewards",
    ):
        _require(isinstance(a[key], bool), f"algo.{key}", a[key], "must be true or false")


def _validate_eval(cfg: DictConfig) -> None:
    e = cfg.eval
    _require(e.source in EVAL_SOURCES, "eval.source", e.source, f"must be one of {EVAL_SOURCES}")
    interval_ok = e.interval == "episode" or (isinstance(e.interval, int) and e.interval > 0)
    _require(interval_ok, "eval.interval", e.interval, "must be a positive number of frames or 'episode'")
    _require(
        not (e.interval == "episode" and cfg.task.get("backend", "dmc") == "gym"),
        "eval.interval",
        e.interval,
        "'episode' needs fixed-length episodes (DMC's); Gymnasium episodes end when the agent "
        "falls, at a different step for each seed: give a number of frames",
    )
    if e.source == "training_episodes":
        video = e.get("video", False)
        _require(video is False, "eval.video", video, "needs eval.source=eval_env (an env to render)")
        return
    _positive_int(cfg, "eval.episodes")
    if e.max_steps is not None:  # null: the task's episode length
        _positive_int(cfg, "eval.max_steps")
    video = e.get("video", False)
    _require(isinstance(video, bool), "eval.video", video, "must be true or false")
    for key in ("video_every", "video_height", "video_width"):
        if key in e:
            _positive_int(cfg, f"eval.{key}")
    _require(
        isinstance(e.resample_distractors, bool),
        "eval.resample_distractors",
        e.resample_distractors,
        "must be true or false",
    )
