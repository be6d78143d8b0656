"""Tasks by name, on either backend, without building anything: every dm_control suite task and
any Gymnasium id, and the ``conf/`` presets read without Hydra.

``task=<domain>-<task>`` names a task of ``dm_control.suite.ALL_TASKS`` (``quadruped-run``,
``ball_in_cup-catch``), ``task=<id>`` one of the Gymnasium MuJoCo v5 tasks (``Hopper-v5``), and
``task=gym task.id=<id>`` any other registered Gymnasium id with a continuous ``Box`` action
space. :func:`presets` gives the config of each name and :func:`register` stores them in Hydra's
ConfigStore, so ``task=quadruped-run`` composes and ``run.py --help`` and shell completion list
them (generated from the installed dm_control's ``suite.ALL_TASKS`` rather than kept in sync by
hand in YAML); the twelve tasks of the paper keep their YAML presets in ``conf/task/`` with the
released code's velocity scales. :class:`TaskSpec` is a task config as the env builders read it
(:func:`absmask_rl.envs.lockstep.make_batch` makes its envs);
:func:`task_spec` is what ``task=<name>`` means, for code that builds the envs outside a run.

Why a module that imports no torch: ``run.py --help``, shell completion and the up-front check of
the command line need the names and the checks, and nothing of the envs.

Why the presets are read here without Hydra's ``compose`` (:func:`compose_preset`): it needs a
global initialisation (``initialize_config_dir``) that a user's own Hydra app may hold, and it is
slow to start. A ``task`` or ``distractors`` preset only lists other presets of its group in
``defaults`` (``[paper, _self_]``), so merging them in that order with OmegaConf, the library Hydra
composes with, gives the same values (the tests compare them with Hydra's composition).
"""

from __future__ import annotations

import ast
import difflib
import functools
import importlib
import importlib.util
import inspect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium
from gymnasium.spaces import Box
from omegaconf import OmegaConf

BACKENDS = ("dmc", "gym")
# The Gymnasium MuJoCo v5 tasks that deep-RL papers report (task=<id> names them directly).
MUJOCO_V5 = (
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Ant-v5",
    "Humanoid-v5",
    "HumanoidStandup-v5",
    "Swimmer-v5",
    "Reacher-v5",
    "Pusher-v5",
    "InvertedPendulum-v5",
    "InvertedDoublePendulum-v5",
)
GENERIC_GYM = "gym"  # task=gym task.id=<id>
GENERIC_GYM_HINT = (
    "task=gym needs task.id=<a Gymnasium id with a continuous Box action space>, e.g. Pendulum-v1"
)


def require(ok: bool, key: str, value: object, rule: str) -> None:
    """``ValueError`` ``"<key>=<value!r> is invalid: <rule>"`` unless ``ok``."""
    if not ok:
        raise ValueError(f"{key}={value!r} is invalid: {rule}")


def is_integer(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: object) -> bool:
    """A finite real number (not a bool): NaN and infinities make a run diverge or never end."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def closest(name: str, names: Sequence[str]) -> str:
    """`` (closest: <up to three of names>)`` for an unknown ``name``, or ``""``."""
    close = difflib.get_close_matches(name, names, n=3)
    return f" (closest: {', '.join(close)})" if close else ""


def _registers_a_task(decorator: ast.expr) -> bool:
    """``@SUITE.add(...)``, how a suite domain files a task under its function's name."""
    func = getattr(decorator, "func", None)
    return isinstance(func, ast.Attribute) and func.attr == "add" and getattr(func.value, "id", "") == "SUITE"


@functools.cache
def dmc_tasks() -> tuple[tuple[str, str], ...]:
    """``dm_control.suite.ALL_TASKS``, read from the installed suite's sources instead of
    importing it: the suite imports MuJoCo, which ``--help`` and a config error should not wait
    for. The domains are the modules the suite's ``__init__`` imports, sorted as ``ALL_TASKS``
    sorts them; a domain's tasks are its functions decorated ``@SUITE.add(...)``, in file order
    (``TaggedTasks`` files each under its function's name). Hand-written because dm_control offers
    no list without the import; ``tests/envs/test_tasks.py`` holds it equal to ``ALL_TASKS``."""
    root = Path(importlib.util.find_spec("dm_control.suite").origin).parent
    init = ast.parse((root / "__init__.py").read_text())
    domains = [
        a.name
        for n in init.body
        if isinstance(n, ast.ImportFrom) and n.module == "dm_control.suite"
        for a in n.names
    ]
    tasks = []
    for domain in sorted(domains):
        for node in ast.parse((root / f"{domain}.py").read_text()).body:
            if isinstance(node, ast.FunctionDef) and any(map(_registers_a_task, node.decorator_list)):
                tasks.append((domain, node.name))
    return tuple(tasks)


def dmc_time_limit(domain: str, task: str) -> float:
    """A suite task's own episode length in seconds: the default ``time_limit`` of its factory in
    its domain's ``SUITE`` (reading it loads no env; ``inf``: episodes end only on success)."""
    from dm_control import suite  # MuJoCo: only once a task is checked or built

    return float(inspect.signature(getattr(suite, domain).SUITE[task]).parameters["time_limit"].default)


def presets(skip: Sequence[str] = ()) -> dict[str, dict]:
    """The ``task`` config of every name (but ``skip``: the names with a YAML preset)."""
    dmc = {"velocity_scale": 1.0, "time_limit": None}
    out = {
        f"{d}-{t}": {"name": f"{d}-{t}", "backend": "dmc", "domain": d, "task": t, **dmc}
        for d, t in dmc_tasks()
    }
    gym = {"backend": "gym", "velocity_scale": 1.0, "max_episode_steps": None, "kwargs": {}}
    for env_id in MUJOCO_V5:
        out[env_id] = {"name": env_id, "id": env_id, **gym}
    out[GENERIC_GYM] = {"name": "${.id}", "id": "???", **gym}
    return {k: v for k, v in out.items() if k not in set(skip)}


def conf_root() -> Path:
    """Where the presets are: the wheel's copy of ``conf/`` (``absmask_rl/_conf``, mapped there by
    pyproject.toml's package-dir) in an installed wheel, else the repository's own ``conf/`` (a
    checkout, or an editable install of one). The copy is looked for first because a wheel's
    ``site-packages/conf`` would be whatever other distribution put a ``conf`` there."""
    package = Path(__file__).resolve().parents[1]
    packaged = package / "_conf"
    return packaged if packaged.is_dir() else package.parent / "conf"


CONF = conf_root()


def register(conf_dir: Path) -> None:
    """Register every task name without a YAML preset in ``conf_dir/task`` (those keep theirs)
    with Hydra's ConfigStore."""
    from hydra.core.config_store import ConfigStore

    yaml = {p.stem for p in (Path(conf_dir) / "task").glob("*.yaml")}
    store = ConfigStore.instance()
    for name, node in presets(skip=sorted(yaml)).items():
        store.store(group="task", name=name, node=node)


def _group_dir(group: str) -> Path:
    folder = CONF / group
    if not folder.is_dir():
        raise FileNotFoundError(
            f"{folder} is missing: the presets are read from the repository's conf/ in a checkout "
            "and from absmask_rl/_conf in an installed wheel (reinstall the package)"
        )
    return folder


def preset_names(group: str) -> list[str]:
    """The YAML presets of ``conf/<group>/``."""
    return sorted(p.stem for p in _group_dir(group).glob("*.yaml"))


def compose_preset(group: str, name: str, seen: tuple[str, ...] = ()) -> dict:
    """``conf/<group>/<name>.yaml`` merged over its ``defaults`` (presets of the same group; an
    absent ``_self_`` comes last, as in Hydra 1.1+)."""
    if name in seen:
        raise ValueError(f"conf/{group}/{name}.yaml: its defaults include itself ({' -> '.join(seen)})")
    node = OmegaConf.load(_group_dir(group) / f"{name}.yaml")
    defaults = list(node.pop("defaults", []) or [])
    if "_self_" not in defaults:
        defaults.append("_self_")
    merged = OmegaConf.create({})
    for entry in defaults:
        if entry == "_self_":
            merged = OmegaConf.merge(merged, node)
        elif isinstance(entry, str) and "/" not in entry and "@" not in entry:
            merged = OmegaConf.merge(merged, compose_preset(group, entry, (*seen, name)))
        else:
            raise ValueError(f"conf/{group}/{name}.yaml: default {entry!r} is not a preset of {group}/")
    return OmegaConf.to_container(merged, resolve=True)


def make_gym(
    env_id: str, max_episode_steps: int | None = None, kwargs: Mapping | None = None
) -> gymnasium.Env:
    """``gymnasium.make(env_id)`` without the passive env checker (it checks the first steps only,
    and costs on every one), with the task's ``max_episode_steps`` and ``kwargs``."""
    extra = {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}
    return gymnasium.make(env_id, disable_env_checker=True, **extra, **dict(kwargs or {}))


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
        hint = closest(env_id, list(gymnasium.registry))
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


# The rules on a task config's episode length and velocity scale, in the order they are checked.
TASK_OPTION_RULES = {
    "velocity_scale": (lambda v: is_number(v) and v > 0, "must be a finite number > 0"),
    "time_limit": (lambda v: v is None or is_number(v) and v > 0, "must be null or a finite number > 0"),
    "max_episode_steps": (lambda v: v is None or is_integer(v) and v > 0, "must be null or an integer > 0"),
}


# The keys each backend reads (``name`` and ``backend`` are every task's), and the value that
# leaves each unset (``None`` for those not in ``UNSET``). One schema holds both backends' keys, so
# a key of the other backend would otherwise be accepted and ignored (``task=cartpole-balance
# task.max_episode_steps=100`` training 1000-step episodes); presets set the other backend's keys
# to these values, so only one set by hand differs. ``velocity_scale`` is DMC's: Gymnasium
# observations are not scaled (``GymSubEnv``).
BACKEND_KEYS = {
    "dmc": ("domain", "task", "velocity_scale", "time_limit"),
    "gym": ("id", "max_episode_steps", "kwargs"),
}
UNSET = {"velocity_scale": 1.0, "kwargs": {}}


def _is_unset(key: str, value: object) -> bool:
    """``value`` leaves ``key`` unset (``""`` and ``None`` too, as :class:`TaskSpec` reads them)."""
    if value is None or value == "":
        return True
    return not isinstance(value, bool) and value == UNSET.get(key)


def _naming_hint(key: str, value: object) -> str:
    """How to name the other backend's task that ``key`` (``id``, ``domain``, ``task``) was meant to set."""
    if key == "id":
        return f" (task={value} or task=gym task.id={value} trains that Gymnasium task)"
    return " (task=<domain>-<task> trains a dm_control task)" if key in ("domain", "task") else ""


def check_task_options(task: Mapping[str, object], prefix: str = "task.") -> None:
    """That the task's backend reads every key set (a key of the other backend is refused, naming
    the keys it has), then the episode length and velocity scale where the task has them
    (``prefix``: how the keys are named in the message, ``task.`` for ``run.py``, none for the
    env's keywords). A task without ``backend`` is DMC's, as in :meth:`TaskSpec.from_config`."""
    backend = task.get("backend", "dmc")
    others = [k for b, keys in BACKEND_KEYS.items() if b != backend for k in keys]
    for key in others if backend in BACKEND_KEYS else ():  # another backend: TaskSpec.check's
        if key in task and not _is_unset(key, task[key]):
            name = f"{task['name']!r}" if task.get("name") else "the task"
            rule = f"{name} is a {backend} task, whose keys are {', '.join(BACKEND_KEYS[backend])}"
            require(False, f"{prefix}{key}", task[key], rule + _naming_hint(key, task[key]))
    for key, (ok, rule) in TASK_OPTION_RULES.items():
        if key in task:
            require(ok(task[key]), f"{prefix}{key}", task[key], rule)


@dataclass(frozen=True)
class TaskSpec:
    """A task and how its envs are made. DMC: ``domain``, ``task``, ``velocity_scale`` (the
    released code divides the ``velocity`` keys by it) and ``time_limit`` (seconds per episode;
    ``None``: the task's own). Gymnasium: ``id``, ``max_episode_steps`` (``None``: the id's
    registered ``TimeLimit``) and ``kwargs`` for ``gymnasium.make``."""

    domain: str = ""
    task: str = ""
    velocity_scale: float = 1.0
    backend: str = "dmc"
    id: str = ""
    time_limit: float | None = None
    max_episode_steps: int | None = None
    kwargs: Mapping = field(default_factory=dict)

    @classmethod
    def from_config(cls, task: Mapping) -> TaskSpec:
        """From a resolved ``task`` group (keys absent from older configs read as DMC's)."""
        return cls(
            domain=str(task.get("domain") or ""),
            task=str(task.get("task") or ""),
            velocity_scale=float(task.get("velocity_scale", 1.0)),
            backend=str(task.get("backend", "dmc")),
            id=str(task.get("id") or ""),
            time_limit=task.get("time_limit"),
            max_episode_steps=task.get("max_episode_steps"),
            kwargs=dict(task.get("kwargs") or {}),
        )

    @property
    def name(self) -> str:
        return self.id if self.backend == "gym" else f"{self.domain}-{self.task}"

    def check(self) -> None:
        """Raise ``ValueError`` (one line naming the value and the allowed ones) unless the
        task exists on its backend and can be trained here."""
        if self.backend not in BACKENDS:
            raise ValueError(f"task.backend={self.backend!r} is invalid: must be one of {BACKENDS}")
        if self.backend == "gym":
            if not self.id:
                raise ValueError(f"task.id is missing: {GENERIC_GYM_HINT}")
            check_gym_id(self.id, self.max_episode_steps, self.kwargs)
            return
        if (self.domain, self.task) not in dmc_tasks():
            hint = closest(self.name, [f"{domain}-{task}" for domain, task in dmc_tasks()])
            raise ValueError(f"{self.name!r} is not a dm_control suite task{hint}")
        if self.time_limit is None and math.isinf(dmc_time_limit(self.domain, self.task)):
            raise ValueError(
                f"{self.name} has no time limit (its episodes end only on success): set "
                "task.time_limit to an episode length in seconds"
            )


def task_spec(name: str, time_limit: float | None = None, max_episode_steps: int | None = None) -> TaskSpec:
    """The task ``task=<name>`` of ``run.py`` (its YAML preset where ``conf/task/`` has one, with
    the released code's velocity scale; else the generated one), or any registered Gymnasium id
    with a continuous ``Box`` action space (``task=gym task.id=<id>``). ``time_limit`` (seconds,
    dm_control) and ``max_episode_steps`` (Gymnasium) override the task's episode length as
    ``task.time_limit`` and ``task.max_episode_steps`` do, under the same rules
    (:func:`check_task_options`). ``ValueError`` for anything else."""
    name = str(name)
    yaml = preset_names("task")
    generated = presets(skip=yaml)
    if name in yaml:
        config = compose_preset("task", name)
    elif name in generated and name != GENERIC_GYM:
        config = generated[name]
    elif name != GENERIC_GYM and (":" in name or name in gymnasium.registry):  # "module:EnvId" too
        config = {"name": name, "id": name, "backend": "gym", "max_episode_steps": None, "kwargs": {}}
    else:
        hint = closest(name, [*yaml, *(n for n in generated if n != GENERIC_GYM)])
        raise ValueError(
            f"task={name!r} is not a task{hint}; allowed: a dm_control suite task <domain>-<task> "
            f"(cheetah-run), a Gymnasium MuJoCo v5 id ({', '.join(MUJOCO_V5[:3])}, ...) or any "
            "registered Gymnasium id with a continuous Box action space"
        )
    if str(config.get("id", "")).split(":")[-1].startswith("absmask_rl/"):
        raise ValueError(f"task={name!r} is this env itself; name the task it should distract")
    backend = config.get("backend", "dmc")
    lengths = {"time_limit": time_limit, "max_episode_steps": max_episode_steps}
    given = {k: v for k, v in lengths.items() if v is not None}
    for key, value in given.items():
        on, other = ("dmc", "max_episode_steps") if key == "time_limit" else ("gym", "time_limit")
        if backend != on:
            raise ValueError(
                f"{key}={value!r} is for {on} tasks; task={name!r} is a {backend} task: use {other}"
            )
    check_task_options({**config, **given}, prefix="")
    if time_limit is not None:
        config["time_limit"] = float(time_limit)
    if max_episode_steps is not None:
        config["max_episode_steps"] = int(max_episode_steps)
    spec = TaskSpec.from_config(config)
    try:
        spec.check()
    except ValueError as e:  # the stack's words name run.py's keys
        words = str(e).replace("set task.time_limit", "pass time_limit")
        raise ValueError(
            words.replace("set task.max_episode_steps", "register it with max_episode_steps")
        ) from None
    return spec
