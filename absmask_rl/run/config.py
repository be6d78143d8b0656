"""The run config: its schema (one dataclass per group and the root, registered with Hydra's
ConfigStore), the rules that cross fields, and the algorithms its ``algo`` group names.

Types and defaults live in the dataclasses below, nowhere else: ``conf/config.yaml`` starts from
the root schema and every ``conf/algo/<name>.yaml`` from its algorithm's
(``defaults: [/schema_sac@_here_, _self_]``), so the YAML presets only set values, and Hydra
composes a typed config (``algo.gamma=abc`` or an unknown key fails while composing, which
:func:`compose` says in one line). A field's range (``low``, ``above``, ``high``, ``choices`` in
its ``metadata``) is checked from the schema too; what is written by hand in :func:`validate` is
only what crosses fields. The ``mask`` and ``aux`` groups are the methods' own
(:func:`absmask_rl.methods.registry.checked_method`), the task and distractor options follow
:mod:`~absmask_rl.envs.tasks` and :mod:`~absmask_rl.envs.distractors.family` (the rules the
Gymnasium env applies too).

Nothing here imports torch, so ``run.py`` answers a bad config in a second, before torch's own
seconds of import. Registering the schemas is an explicit call (:func:`register_schemas`, made
by the entry points before Hydra composes), never a side effect of importing this module.
"""

import difflib
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from pkgutil import resolve_name
from typing import Any, get_type_hints

from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

from absmask_rl.envs.distractors.family import available_bytes, check_distractors, distractor_bytes
from absmask_rl.envs.tasks import GENERIC_GYM_HINT, TaskSpec, check_task_options
from absmask_rl.envs.tasks import is_number as _finite
from absmask_rl.modules.options import ACTIVATIONS, COMPILE_MODES, PRECISIONS


def _f(default: Any = MISSING, **rules: Any) -> Any:
    """A schema field with its range: ``low`` / ``high`` (inclusive), ``above`` (exclusive),
    ``choices``; a list default is copied per instance."""
    copied = {"default_factory": lambda: list(default)} if isinstance(default, list) else {"default": default}
    return field(**copied, metadata=rules)


@dataclass
class AlgoConfig:
    """The keys every algorithm has. ``builder``: the agent's builder by import path
    (``"module:function"``, imported when the run is built), ``loop``: the training loop's."""

    name: str = MISSING
    family: str = MISSING  # off_policy | on_policy (the rules that apply), or a plugin loop's
    builder: str = MISSING
    loop: str = MISSING
    total_frames: int = _f(1_000_000, low=1)
    hidden_sizes: list[int] = _f([256, 256], above=0)
    activation: str = _f("relu", choices=ACTIVATIONS)
    layer_norm: bool = False  # after every hidden layer of actor and critics (SAC, TD3)
    gamma: float = _f(0.99, low=0, high=1)
    max_grad_norm: float | None = _f(None, above=0)  # per optimizer; null: no clipping


@dataclass
class OffPolicyConfig(AlgoConfig):
    family: str = "off_policy"
    loop: str = "absmask_rl.loops.training:train_off_policy"
    num_q_nets: int = _f(2, low=1)
    tau: float = _f(0.005, above=0, high=1)  # soft target update
    batch_size: int = _f(256, low=1)
    buffer_size: int = _f(1_000_000, low=1)  # capped at total_frames
    learning_starts: int = _f(10_000, low=0)  # uniform random actions before the first update
    utd_ratio: int = _f(1, low=1)  # gradient updates per collected frame
    frames_per_batch: int = _f(1, low=1)  # frames between update rounds (1: step by step)
    actor_lr: float = _f(3.0e-4, above=0)
    critic_lr: float = _f(1.0e-3, above=0)


@dataclass
class SACConfig(OffPolicyConfig):
    """Soft Actor-Critic: the defaults are Table 1 of the paper (Appendix C.1), ``conf/algo/sac.yaml``
    sets the rest (``alpha_lr`` is not in Table 1: CleanRL's SAC uses the critic lr)."""

    name: str = "sac"
    builder: str = "absmask_rl.run.agent_builders:sac"
    alpha_lr: float = _f(1.0e-3, above=0)
    alpha_init: float = _f(1.0, above=0)
    target_entropy: Any = "auto"  # "auto" (-|A|) or a number


@dataclass
class TD3Config(OffPolicyConfig):
    """TD3, Table 3 of the paper (Appendix C.3), with ``conf/algo/td3.yaml``'s values."""

    name: str = "td3"
    builder: str = "absmask_rl.run.agent_builders:td3"
    policy_delay: int = _f(2, low=1)  # actor and targets update every policy_delay-th critic update
    target_noise: float = _f(0.2, low=0)  # std of the target policy smoothing noise
    target_noise_clip: float = _f(0.5, low=0)
    exploration_noise: float = _f(0.1, low=0)


@dataclass
class PPOConfig(AlgoConfig):
    """PPO, Table 2 of the paper (Appendix C.2), with ``conf/algo/ppo.yaml``'s values."""

    name: str = "ppo"
    family: str = "on_policy"
    builder: str = "absmask_rl.run.agent_builders:ppo"
    loop: str = "absmask_rl.loops.training:train_on_policy"
    gae_lambda: float = _f(0.95, low=0, high=1)
    frames_per_batch: int = _f(2000, low=1)  # rollout length
    num_minibatches: int = _f(40, low=1)
    epochs: int = _f(10, low=1)
    lr: float = _f(3.0e-4, above=0)
    anneal_lr: bool = True
    clip_epsilon: float = _f(0.2, above=0)
    clip_value: bool = True
    entropy_coeff: float = _f(0.0, low=0)
    critic_coeff: float = _f(0.5, above=0)
    normalize_advantage: bool = True
    init_log_std: float = 0.0
    normalize_observations: bool = True
    obs_clip: float = _f(10.0, above=0)
    normalize_rewards: bool = True
    reward_clip: float = _f(10.0, above=0)


@dataclass
class EvalConfig:
    """Deterministic evaluation every 10k frames, 10 episodes, on the evaluation env
    (``eval=default``); ``eval=paper`` and ``eval=training`` change it."""

    source: str = _f("eval_env", choices=("eval_env", "training_episodes"))
    interval: Any = 10_000  # frames between evaluations, or "episode"
    episodes: int = _f(10, low=1)
    max_steps: int | None = _f(None, low=1)  # null: the task's episode length
    resample_distractors: bool = True
    probe: bool = True  # the input-sensitivity probe on one more evaluation at the end (summary.json)
    video: bool = False
    video_every: int = _f(4, low=1)
    video_height: int = _f(120, low=1)
    video_width: int = _f(160, low=1)


@dataclass
class LoggerConfig:
    """The experiment logger (``backend``); wandb's ``mode``, ``project``, ``group`` and
    ``verbose`` (its banner, sync lines and closing history on the console; off, so a run's own
    lines come last)."""

    backend: str = _f("none", choices=("wandb", "csv", "tensorboard", "none"))
    mode: str = _f("offline", choices=("offline", "online"))  # wandb's
    project: str = "absmask-rl"
    group: str | None = None
    verbose: bool = False  # wandb's console output


@dataclass
class TaskConfig:
    """A dm_control task (``domain``, ``task``) or a Gymnasium id (``backend: gym``, ``id``); the
    ranges of ``velocity_scale``, ``time_limit``, ``max_episode_steps`` are
    :func:`~absmask_rl.envs.tasks.check_task_options`'."""

    name: str = MISSING
    backend: str = _f("dmc", choices=("dmc", "gym"))
    domain: str | None = None
    task: str | None = None
    id: str | None = None
    velocity_scale: float = 1.0
    time_limit: Any = None  # seconds, null: the task's own (the range: check_task_options, as the env's)
    max_episode_steps: int | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass
class DistractorsConfig:
    """The keys that say what a family is; the kinds' own options are declared by the kinds
    (:mod:`~absmask_rl.envs.distractors.family`), so this node is open to them and
    :func:`~absmask_rl.envs.distractors.family.check_distractors` checks them all."""

    family: str = "paper"
    n_controllable: int = _f(20, low=0)
    n_uncontrollable: int = _f(20, low=0)
    controllable: str = "linear"
    uncontrollable: str = "uniform"
    projection: bool = False
    reward_coupling: float = 0.0


@dataclass
class RunConfig:
    """The root: the job's own keys, then the groups (``mask`` and ``aux`` are the methods' own)."""

    seed: int = _f(0, low=0)
    plugins: list[str] = _f([])  # modules imported first (what they register is then chosen by name)
    resume: Any = False  # true | false | auto: continue this job directory from its last checkpoint
    overwrite: bool = False  # a fresh run in a directory that holds a job trains over it
    replay_check: bool = True  # on resume, the replay buffer's files against their checksums
    batch_seeds: int = _f(1, low=1)  # seeds seed..seed+batch_seeds-1 trained together
    device: str = "cpu"  # cpu | cuda | cuda:N (envs always step on the CPU)
    precision: str = _f("fp32", choices=PRECISIONS)
    compile: bool = False  # torch.compile the seed-batched networks
    compile_mode: str = _f("default", choices=COMPILE_MODES)
    total_frames: int = _f("${algo.total_frames}", low=1)
    log_interval: int = _f(1000, low=1)  # frames between logged training scalars
    num_threads: int | None = _f(None, low=1)  # torch intra-op threads; null: torch's default
    task: TaskConfig = MISSING
    distractors: DistractorsConfig = MISSING
    eval: EvalConfig = MISSING
    logger: LoggerConfig = MISSING
    algo: Any = MISSING
    mask: Any = MISSING
    aux: Any = MISSING


ALGO_SCHEMAS = {"sac": SACConfig, "td3": TD3Config, "ppo": PPOConfig}


def _root_schema() -> DictConfig:
    root = OmegaConf.structured(RunConfig)
    root.distractors = OmegaConf.structured(DistractorsConfig)
    OmegaConf.set_struct(root.distractors, False)  # open to the kinds' options
    return root


def register_schemas() -> None:
    """Store the schemas in Hydra's ConfigStore (``schema``: the root, ``schema_<name>``),
    where the presets' defaults lists find them; called before Hydra composes."""
    store = ConfigStore.instance()
    store.store(name="schema", node=_root_schema())
    for name, schema in ALGO_SCHEMAS.items():
        store.store(name=f"schema_{name}", node=schema)


GROUP_SCHEMAS = {"task": [TaskConfig], "distractors": [DistractorsConfig], "eval": [EvalConfig]}
GROUP_SCHEMAS["algo"] = [AlgoConfig, *ALGO_SCHEMAS.values()]
INTEGRAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)|[+-]?\d+\.0*")


def integer_keys() -> set[str]:
    """The dotted keys whose schema field is an integer (``eval.interval`` too: frames, or
    ``"episode"``), in any algorithm's schema."""
    keys = {"eval.interval"}
    for prefix, schemas in [("", [RunConfig]), *((f"{g}.", s) for g, s in GROUP_SCHEMAS.items())]:
        for schema in schemas:
            hints = get_type_hints(schema)
            keys |= {prefix + f.name for f in fields(schema) if hints[f.name] in (int, int | None)}
    return keys


def _integral(number: str) -> str:
    """``"1e4"`` -> ``"10000"``; anything not an integral number in float notation unchanged."""
    value = float(number) if INTEGRAL.fullmatch(number) else None
    return str(int(value)) if value is not None and value.is_integer() else number


def integral_numbers(argv: Sequence[str]) -> list[str]:
    """Budgets as people write them: an integer key given an integral number in float notation
    (``total_frames=1e4``, ``2.5e5``, ``1000.0``; each value of a sweep's comma list) gets that
    integer, before Hydra parses it as a float its schema would refuse. A non-integral one
    (``1.5e0``) is left to the schema's one-line refusal; every other argument is unchanged."""
    keys, rewritten = integer_keys(), []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if sep and key.lstrip("+") in keys:
            arg = f"{key}={','.join(_integral(p) for p in value.split(','))}"
        rewritten.append(arg)
    return rewritten


class ConfigError(ValueError):
    """A config value outside its allowed range; the message names the key, value and the rule."""


def _require(ok: bool, key: str, value: object, rule: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r} is invalid: {rule}")


# -- composing: once per job, every failure one line -------------------------------------------


def compose(conf_dir: Path, overrides: Sequence[str]) -> DictConfig:
    """The config of ``conf_dir/config.yaml`` with the command line's ``overrides`` (Hydra's
    compose API; no directory is made). A key no group has or a value of the wrong type is
    :class:`ConfigError`, one line; another composition error (an unknown preset) is Hydra's own."""
    register_schemas()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(Path(conf_dir).resolve()), version_base=None):
            try:
                return hydra_compose(config_name="config", overrides=list(overrides))
            except Exception as e:  # Hydra's ConfigCompositionException from OmegaConf's error
                if not isinstance(e.__cause__, OmegaConfBaseException) or not e.__cause__.full_key:
                    raise
                raise _composition_error(e.__cause__, overrides) from None
    finally:
        GlobalHydra.instance().clear()


def _composition_error(e: OmegaConfBaseException, overrides: Sequence[str]) -> ConfigError:
    key = str(e.full_key)
    if isinstance(e, (ConfigAttributeError, ConfigKeyError)):
        parent, prefix = getattr(e, "parent_node", None), key.rpartition(".")[0]
        keys = [f"{prefix}.{k}" if prefix else str(k) for k in (parent.keys() if parent is not None else ())]
        close = difflib.get_close_matches(key, keys, n=3)
        hint = f" (did you mean {' or '.join(close)}?)" if close else ""
        return ConfigError(f"{key} is not a config key{hint}; absmask-run --cfg job lists every key")
    given = {o.split("=", 1)[0].lstrip("+~"): o.split("=", 1)[1] for o in overrides if "=" in o}
    value = given.get(key, (re.findall(r"Value '(.*?)'", str(e)) or ["?"])[0])
    schema, leaf = getattr(e, "object_type", None), key.rsplit(".", 1)[-1]
    spec = next((f for f in fields(schema) if f.name == leaf), None) if is_dataclass(schema) else None
    rule = _rule(spec, get_type_hints(schema)[leaf]) if spec else "of the schema's type"
    shown = value if value[:1] in "-+.0123456789[{" else repr(value)  # a number or a list as given
    return ConfigError(f"{key}={shown} is invalid: must be {rule}")


def _rule(spec: Any, hint: Any) -> str:
    """What a field's type and range allow, in words: ``a finite number > 0``."""
    r = spec.metadata
    if "choices" in r:
        return f"one of {list(r['choices'])}"
    base = list if getattr(hint, "__origin__", None) is list else getattr(hint, "__args__", (hint,))[0]
    if base is list:
        return "a list of positive integers, not empty"
    words = {int: "an integer", bool: "true or false", str: "a string"}.get(base, "a finite number")
    if "high" in r:
        low = f"[{r['low']}" if "low" in r else f"({r['above']}"
        return f"{words} in {low}, {r['high']}]"
    return words + (f" >= {r['low']}" if "low" in r else "") + (f" > {r['above']}" if "above" in r else "")


def load_saved_config(path: Path) -> DictConfig:
    """A run directory's ``config.yaml``, typed by the root schema (one format: a run directory
    of another schema version is refused by its ``schema_version``, not read here)."""
    return OmegaConf.merge(_root_schema(), OmegaConf.load(path))


# -- the rules ---------------------------------------------------------------------------------


def _check_fields(schema: type, node: DictConfig, prefix: str) -> None:
    """Every field of ``node`` within the range its ``schema`` field declares (a float finite)."""
    hints, names = get_type_hints(schema), [f.name for f in fields(schema)]
    for extra in [k for k in node if k not in names and prefix]:  # a +key= the schema lacks
        close = difflib.get_close_matches(extra, names, n=1)
        hint = f" (did you mean {prefix}{close[0]}?)" if close else ""
        raise ConfigError(f"{prefix}{extra} is not a config key{hint}; allowed: {', '.join(names)}")
    for f in fields(schema):
        value, rules = node.get(f.name), f.metadata
        base = getattr(hints[f.name], "__args__", (hints[f.name],))[0]
        if value is None or f.name not in node or not (rules or base is float):
            continue
        if "choices" in rules:
            ok = value in rules["choices"]
        else:
            items = list(value) if OmegaConf.is_list(value) else [value]
            ok = bool(items) and all(_in_range(v, rules) for v in items)
        shown = list(value) if OmegaConf.is_list(value) else value
        _require(ok, f"{prefix}{f.name}", shown, f"must be {_rule(f, hints[f.name])}")


def _in_range(v: object, r: Mapping[str, Any]) -> bool:
    return _finite(v) and r.get("low", v) <= v <= r.get("high", v) and v > r.get("above", v - 1)  # type: ignore[operator]


def validate(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` on the first invalid value: each group's ranges, then the task's
    and the family's rules, the method's, those across fields, and the job's memory."""
    a = cfg.algo
    schema = OmegaConf.get_type(a) if OmegaConf.get_type(a) is not dict else SCHEMAS.get(a.name)
    families = sorted({"off_policy", "on_policy", *LOOPS})
    _require(a.family in families, "algo.family", a.family, f"must be one of {families}")
    if schema is not None and OmegaConf.get_type(a) is dict:  # a plugin's schema: its types too
        try:
            OmegaConf.merge(OmegaConf.structured(schema), a)
        except OmegaConfBaseException as e:
            e.full_key = f"algo.{e.full_key}"
            raise _composition_error(e, []) from None
    for group, node, prefix in ((RunConfig, cfg, ""), (schema, a, "algo."), (EvalConfig, cfg.eval, "eval.")):
        if group is not None:
            _check_fields(group, node, prefix)
    _check_fields(LoggerConfig, cfg.logger, "logger.")
    if cfg.task.backend == "gym" and cfg.task.id is None:  # a "???" merged onto the schema's null
        raise ConfigError(f"task.id is missing: {GENERIC_GYM_HINT}")
    task = OmegaConf.to_container(cfg.task, resolve=True)
    from absmask_rl.methods.registry import checked_method

    try:
        check_task_options(task)
        TaskSpec.from_config(task).check()  # it exists, continuous actions, a time limit
        check_distractors(OmegaConf.to_container(cfg.distractors, resolve=True))
        checked_method(cfg)  # the method's entry, its rules and the algorithms it supports
    except ValueError as e:  # MethodError and the option rules' one line
        raise ConfigError(str(e)) from None
    for ok, key, value, rule in _across_fields(cfg):
        _require(ok, key, value, rule)
    problem = device_error(str(cfg.device))
    _require(problem is None, "device", cfg.device, str(problem))
    too_large = memory_needed(cfg)
    if too_large is not None:
        raise ConfigError(too_large)


def device_error(device: str) -> str | None:
    """Why ``device`` cannot be trained or evaluated on here, or ``None`` (``run.py``'s rule, and
    ``evaluate.py --device``'s): torch itself would fail only once the agent is built."""
    if not (device == "cpu" or device == "cuda" or re.fullmatch(r"cuda:\d+", device)):
        return "must be 'cpu', 'cuda' or 'cuda:N'"
    if device != "cpu":
        import torch

        if not torch.cuda.is_available():
            return "CUDA is not available on this machine"
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            return f"this machine has {torch.cuda.device_count()} CUDA device(s)"
    return None


def _across_fields(cfg: DictConfig) -> list[tuple[bool, str, object, str]]:
    """``(ok, key, value, rule)`` of every rule that reads more than one field (or more than a
    field's type and range), in the order they are reported."""
    a, e, device, frames = cfg.algo, cfg.eval, str(cfg.device), cfg.total_frames
    off, on, gym = a.family == "off_policy", a.family == "on_policy", cfg.task.backend == "gym"
    # fmt: off
    return [
        (isinstance(cfg.resume, bool) or cfg.resume == "auto", "resume", cfg.resume,
         "must be true, false or auto (or a job directory: resume=<dir>)"),
        (not (cfg.overwrite and cfg.resume), "overwrite", True,
         "starts a job over, resume continues it: give one of them"),
        (not cfg.compile or cfg.compile_mode != "reduce-overhead" or device.startswith("cuda"),
         "compile_mode", cfg.compile_mode, "uses CUDA graphs: it needs device=cuda"),
        (not (a.get("layer_norm") and a.name == "ppo"), "algo.layer_norm", True,
         "is for SAC and TD3 (PPO's MLPs follow the paper's Appendix C.2)"),
        (not on or cfg.precision in ("fp32", "auto"), "precision", cfg.precision,
         "is for SAC's and TD3's updates: PPO trains in fp32 (precision=auto gives it fp32)"),
        (a.get("target_entropy", "auto") == "auto" or _finite(a.target_entropy), "algo.target_entropy",
         a.get("target_entropy"), "must be 'auto' or a finite number"),
        (not off or frames > a.learning_starts, "total_frames", frames,
         f"must be greater than algo.learning_starts={a.get('learning_starts')} (no update would ever run)"),
        (not off or a.batch_size <= min(a.buffer_size, frames), "algo.batch_size", a.get("batch_size"),
         "must not exceed the replay capacity min(algo.buffer_size, total_frames)"),
        (not on or a.frames_per_batch % a.num_minibatches == 0, "algo.num_minibatches",
         a.get("num_minibatches"), f"must divide algo.frames_per_batch={a.get('frames_per_batch')}"),
        (e.interval == "episode" or (isinstance(e.interval, int) and e.interval > 0), "eval.interval",
         e.interval, "must be a positive number of frames or 'episode'"),
        (not (e.interval == "episode" and gym), "eval.interval", e.interval,
         "'episode' needs fixed-length episodes (DMC's); Gymnasium episodes end when the agent falls, "
         "at a different step for each seed: give a number of frames"),
        (not (e.video and e.source == "training_episodes"), "eval.video", e.video,
         "needs eval.source=eval_env (an env to render)"),
    ]
    # fmt: on


# -- the job's memory, estimated before anything is built --------------------------------------

# A seed's sub-envs (one training env, ``eval.episodes`` evaluation envs) hold about ENV_BYTES each
# (measured: 12.6 MB per dm_control env on cheetah-run and humanoid-run alike, mostly MuJoCo's
# ``mjData`` arena) plus their distractor inputs' ``distractor_bytes``; its networks with their
# gradients, target copies and Adam moments a few MB at the paper's sizes. The replay buffer is
# memory-mapped on disk (TorchRL's ``LazyMemmapStorage``) and counts only through the page cache,
# which the kernel gives back, so it is left out.
ENV_BYTES = 13_000_000
TASK_INPUTS = 100  # an upper bound of a task's own inputs (the obs size is known only once built)
ACTIONS = 21  # humanoid's, an upper bound of the action size


def _mlp(sizes: list[int]) -> int:
    return sum(i * o + o for i, o in zip(sizes[:-1], sizes[1:], strict=True))


def memory_estimate(cfg: DictConfig) -> tuple[int, int, int]:
    """``(sub-envs per seed, bytes per seed, bytes of the job)`` for the job ``cfg`` describes."""
    d, a = cfg.distractors, cfg.algo
    envs = 1 + (int(cfg.eval.episodes) if cfg.eval.source == "eval_env" else 0)
    counts = int(d.n_controllable), int(d.n_uncontrollable)
    obs, hidden = TASK_INPUTS + sum(counts), [int(h) for h in a.hidden_sizes]
    critic = _mlp([obs + ACTIONS, *hidden, 1]) * int(a.get("num_q_nets", 1))
    networks = 4 * (4 * _mlp([obs, *hidden, 2 * ACTIONS]) + 5 * critic)  # weights, grads, Adam; targets
    per_seed = envs * (ENV_BYTES + distractor_bytes(*counts)) + networks
    return envs, per_seed, per_seed * int(cfg.batch_seeds)


def memory_needed(cfg: DictConfig) -> str | None:
    """The one line that refuses a job larger than this machine's available memory, or ``None``:
    a ``batch_seeds`` too large is refused now instead of building for minutes while memory climbs."""
    available = available_bytes()
    envs, per_seed, total = memory_estimate(cfg)
    if available is None or total <= available:
        return None
    return (
        f"batch_seeds={cfg.batch_seeds} needs about {total / 1e9:.1f} GB ({per_seed / 1e6:.0f} MB per seed: "
        f"{envs} env{'s' if envs > 1 else ''} and its networks), this machine has {available / 1e9:.1f} GB "
        f"available: at most batch_seeds={max(1, available // per_seed)} here (sweep over seed= for more)"
    )


# -- the algorithms a config names -------------------------------------------------------------

AGENTS: dict[str, Callable] = {}  # a plugin's builders by algo.name (register_algorithm)
LOOPS: dict[str, Callable] = {}  # a plugin's loops by algo.family (register_loop)
SCHEMAS: dict[str, type] = {}  # a plugin's algo schemas by algo.name


def agent_builder(algo: DictConfig) -> Callable:
    """``build(cfg, method, env, seeds) -> agent`` of ``algo.name``: a plugin's registered one,
    else the one ``algo.builder`` names by import path (imported now)."""
    return AGENTS.get(algo.name) or resolve_name(algo.builder)


def training_loop(algo: DictConfig) -> Callable:
    """``loop(cfg, env, agent, monitor, replay)`` of ``algo.family``: a plugin's registered one,
    else the one ``algo.loop`` names by import path."""
    return LOOPS.get(algo.family) or resolve_name(algo.loop)


def register_algorithm(name: str, build: Callable, schema: type | None = None) -> Callable:
    """Make ``algo.name=<name>`` build its agent with ``build(cfg, method, env, seeds)``;
    ``schema``: the dataclass its ``algo`` entry is checked against (``None``: its preset's own,
    e.g. ``defaults: [/schema_sac@_here_, _self_]``, or unchecked)."""
    AGENTS[name] = build
    if schema is not None:
        SCHEMAS[name] = schema
    return build


def register_loop(family: str, loop: Callable) -> Callable:
    """Make ``algo.family=<family>`` train with ``loop(cfg, env, agent, monitor, replay)``."""
    LOOPS[family] = loop
    return loop
