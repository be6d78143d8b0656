"""A distractor family, checked before torch is imported: which kind fills each block, what each
kind reads from the ``distractors`` group, the rules on its values, and the presets
(``conf/distractors/<family>.yaml``).

**One declaration per kind.** A built-in kind's ``distractors.*`` options are declared here, once
(:data:`BUILT_IN`), with the import path of its class (as Hydra's ``_target_``); the class takes
them from here (:func:`~absmask_rl.envs.distractors.kinds.declared`) and states none itself. A
plugin's kind is a ``Kind`` subclass registered by name (:func:`register_kind`) or named by its
import path, and declares its options with its class attributes. So ``run.py`` answers a bad
family option before torch's own seconds of import, from this module alone.

**The same rules everywhere.** ``run.py`` (:func:`absmask_rl.run.config.validate`) and the
Gymnasium env ``absmask_rl/Distracted-v0`` (:mod:`absmask_rl.interop.gymnasium_env`) call
:func:`check_distractors` before they build anything, so a value one refuses the other refuses
too, with the same one line (``<key>=<value> is invalid: <rule>``).

``limit`` names the families where an input mask should not suffice or "relevant" is not well
defined; the run's ``summary.json`` and the README label them so.
"""

from __future__ import annotations

import difflib
import functools
import importlib
import os
from collections.abc import Mapping
from dataclasses import dataclass, field

from absmask_rl.envs.tasks import compose_preset, dmc_tasks, is_integer, is_number, preset_names, require

PAPER_OPTIONS = {
    "weight_low": 0.0,
    "weight_high": None,
    "bias_low": 1.0,
    "bias_high": 2.0,
    "mean_low": 1.0,
    "mean_high": 2.0,
    "delta": 1.0,
}

# The keys that say what a family is, with the paper's values: what a key absent from a run saved
# before the families existed means.
STRUCTURE = {
    "family": "paper",
    "controllable": "linear",
    "uncontrollable": "uniform",
    "projection": False,
    "reward_coupling": 0.0,
}
COUNTS = ("n_controllable", "n_uncontrollable")
BLOCK_NAMES = ("controllable", "uncontrollable")

LIMITS = {
    "projection": "negative control: the inputs are a random mixing of task state and distractors; "
    "no per-input mask can separate them",
    "state_correlated": "limit: the distractors are noisy functions of the task state (redundant, "
    "not needed), so 'irrelevant' is not well defined",
    "reward_coupled": "limit: the uncontrollable distractors add to the reward (relevant for value "
    "prediction, irrelevant for control)",
}

# One distractor input's bytes in one env: about 180 measured on the Gymnasium env (its label,
# parameters, state and observation slot; cartpole-balance, 10**6 inputs), plus a linear kind's row
# of W for up to 21 actions (humanoid's).
INPUT_BYTES = 300
RANGES = (("weight_low", "weight_high"), ("bias_low", "bias_high"), ("mean_low", "mean_high"))
_AT_LEAST_0 = (lambda v: is_number(v) and v >= 0, "must be a number >= 0")
_THETA = (lambda v: is_number(v) and 0 < v <= 1, "must be in (0, 1] (theta = 1: i.i.d.)")
# The rules on one option's value, in the order they are checked (after the ranges).
OPTION_RULES = {
    "delta": _AT_LEAST_0,
    "sigma": _AT_LEAST_0,
    "weight_scale": _AT_LEAST_0,
    "theta_low": _THETA,
    "theta_high": _THETA,
    "rho": (lambda v: is_number(v) and 0 <= v < 1, "must be in [0, 1)"),
    "gain": (is_number, "must be a number"),
    "marginal_frames": (lambda v: is_integer(v) and v >= 1, "must be an integer >= 1"),
}
_KINDS = "absmask_rl.envs.distractors.kinds"


@dataclass(frozen=True)
class KindSpec:
    """A kind's ``distractors.*`` options: ``options`` (numbers unless in ``text_options``, or
    null when in ``optional_options``), and its class or that class's ``"module:Class"`` path."""

    options: tuple[str, ...] = ()
    text_options: tuple[str, ...] = ()
    optional_options: tuple[str, ...] = ()
    entry_point: str | type = ""

    @classmethod
    def of(cls, kind: type) -> KindSpec:
        """The declaration a ``Kind`` subclass makes with its class attributes."""
        return cls(tuple(kind.options), tuple(kind.text_options), tuple(kind.optional_options), kind)

    def load(self) -> type:
        """The kind's class (a built-in's module imported now)."""
        if isinstance(self.entry_point, type):
            return self.entry_point
        module, _, attr = self.entry_point.partition(":")
        return getattr(importlib.import_module(module), attr)


_LINEAR = ("weight_low", "weight_high", "bias_low", "bias_high")
_AROUND_MEAN = ("mean_low", "mean_high")
BUILT_IN: dict[str, dict[str, KindSpec]] = {
    "controllable": {
        "linear": KindSpec(_LINEAR, (), ("weight_high",), f"{_KINDS}:Linear"),
        "integrated": KindSpec((*_LINEAR, "rho"), (), ("weight_high",), f"{_KINDS}:Integrated"),
    },
    "uncontrollable": {
        "uniform": KindSpec((*_AROUND_MEAN, "delta"), entry_point=f"{_KINDS}:Uniform"),
        "gaussian": KindSpec((*_AROUND_MEAN, "sigma"), entry_point=f"{_KINDS}:Gaussian"),
        "random_walk": KindSpec((*_AROUND_MEAN, "delta", "sigma"), entry_point=f"{_KINDS}:RandomWalk"),
        "ou": KindSpec(
            (*_AROUND_MEAN, "theta_low", "theta_high", "sigma"), entry_point=f"{_KINDS}:OrnsteinUhlenbeck"
        ),
        "switching": KindSpec(("gain",), entry_point=f"{_KINDS}:Switching"),
        "noisy_tv": KindSpec(
            ("tv_domain", "tv_task", "gain"), ("tv_domain", "tv_task"), entry_point=f"{_KINDS}:NoisyTV"
        ),
        "marginal": KindSpec(("marginal_frames", "gain"), entry_point=f"{_KINDS}:Marginal"),
        "state_correlated": KindSpec(("weight_scale", "sigma"), entry_point=f"{_KINDS}:StateCorrelated"),
    },
}
# Kinds a plugin registered (``register_kind``), by block; they shadow a built-in of the same name.
REGISTERED: dict[str, dict[str, type]] = {block: {} for block in BLOCK_NAMES}


def kind_names(block: str) -> list[str]:
    """The names ``distractors.<block>=`` takes."""
    return sorted({*BUILT_IN[block], *REGISTERED[block]})


def _kind_base() -> type:
    return importlib.import_module(_KINDS).Kind


def kind_spec(block: str, name: str) -> KindSpec:
    """The kind ``name`` of ``block``: a registered name, or a ``Kind`` subclass's import path
    (``my_pkg.kinds.Sinusoid``, imported now); ``ValueError`` (one line) for neither."""
    if name in REGISTERED[block]:
        return KindSpec.of(REGISTERED[block][name])
    if name in BUILT_IN[block]:
        return BUILT_IN[block][name]
    if "." in name:
        module, _, attr = name.rpartition(".")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ValueError(f"distractors.{block}={name!r} cannot be imported: {e}") from None
        if not (isinstance(cls, type) and issubclass(cls, _kind_base())):
            raise ValueError(f"distractors.{block}={name!r} is not a subclass of {_KINDS}.Kind")
        return KindSpec.of(cls)
    raise ValueError(
        f"distractors.{block}={name!r} is not a kind; allowed: {kind_names(block)} (or a Kind "
        "subclass's import path, or one a plugin registers: plugins=[my_pkg])"
    )


def kind_class(block: str, name: str) -> type:
    """The class of :func:`kind_spec` (a built-in's module imported now)."""
    return kind_spec(block, name).load()


def register_kind(cls: type, block: str | None = None) -> type:
    """Make ``distractors.<block>=<cls.name>`` choose ``cls`` (``block``: ``controllable`` or
    ``uncontrollable``; default its ``group``). A plugin calls this when imported; usable as a
    class decorator."""
    block = block or cls.group
    if block not in REGISTERED:
        raise ValueError(f"register_kind: block {block!r} must be one of {sorted(REGISTERED)}")
    if not (isinstance(cls, type) and issubclass(cls, _kind_base())):
        raise TypeError(f"register_kind needs a Kind subclass, got {cls!r}")
    REGISTERED[block][cls.name] = cls
    return cls


def structure_of(d: Mapping[str, object]) -> dict[str, object]:
    """The :data:`STRUCTURE` keys of a ``distractors`` config, the paper's where absent."""
    return {k: d.get(k, v) for k, v in STRUCTURE.items()}


def limit_of(uncontrollable: str, projection: bool, reward_coupling: float) -> str | None:
    """The :data:`LIMITS` entry of a family with these structure keys (``None``: not a limit)."""
    if projection:
        return LIMITS["projection"]
    if uncontrollable == "state_correlated":
        return LIMITS["state_correlated"]
    if reward_coupling != 0:
        return LIMITS["reward_coupled"]
    return None


@dataclass(frozen=True)
class DistractorFamily:
    """``controllable`` / ``uncontrollable``: the kinds of the two blocks (see
    :mod:`~absmask_rl.envs.distractors.kinds`); ``options``: every ``distractors.*`` key the kinds
    read; ``projection``: mix all inputs (:class:`~absmask_rl.envs.distractors.transform.Projection`);
    ``reward_coupling``: ``c`` of :class:`~absmask_rl.envs.distractors.transform.RewardCoupling` (0: off)."""

    name: str = "paper"
    controllable: str = "linear"
    uncontrollable: str = "uniform"
    options: Mapping[str, object] = field(default_factory=lambda: dict(PAPER_OPTIONS))
    projection: bool = False
    reward_coupling: float = 0.0

    def __post_init__(self) -> None:
        for block, name in (("controllable", self.controllable), ("uncontrollable", self.uncontrollable)):
            kind = kind_spec(block, name)  # its declaration: no torch yet
            missing = [k for k in kind.options if k not in self.options]
            if missing:
                raise ValueError(
                    f"distractors.{block}={name!r} needs "
                    + ", ".join(f"distractors.{k}" for k in missing)
                    + " (set with +distractors.<key>=<value>, or start from a preset that has it)"
                )
            for key in kind.options:  # types first: the rules that compare values come after
                value = self.options[key]
                if key in kind.text_options or value is None and key in kind.optional_options:
                    continue
                if not is_number(value):
                    rule = "a finite number" + (" or null" if key in kind.optional_options else "")
                    raise ValueError(f"distractors.{key}={value!r} is invalid: must be {rule}")

    def kinds(self, n_controllable: int, n_uncontrollable: int, action_dim: int, relevant_dim: int) -> list:
        return [
            kind_class(block, name)(n, self.options, action_dim, relevant_dim)
            for block, name, n in (
                ("controllable", self.controllable, n_controllable),
                ("uncontrollable", self.uncontrollable, n_uncontrollable),
            )
        ]

    @property
    def limit(self) -> str | None:
        """Why this family is a limit case (``None``: a mask should be able to solve it)."""
        return limit_of(self.uncontrollable, self.projection, self.reward_coupling)

    @classmethod
    def from_config(cls, d: Mapping[str, object]) -> DistractorFamily:
        """From the ``distractors`` config group (keys absent in a run saved before the families
        existed take the paper's values)."""
        reserved = {*STRUCTURE, *COUNTS}
        st = structure_of(d)
        return cls(
            name=str(st["family"]),
            controllable=str(st["controllable"]),
            uncontrollable=str(st["uncontrollable"]),
            options={k: v for k, v in d.items() if k not in reserved},
            projection=bool(st["projection"]),
            reward_coupling=float(st["reward_coupling"]),
        )


PAPER = DistractorFamily()


def available_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` (Linux), else ``None`` (not checked)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def distractor_bytes(n_controllable: int, n_uncontrollable: int) -> int:
    """About what one env's distractor inputs hold in memory."""
    return INPUT_BYTES * (n_controllable + n_uncontrollable)


def _check_memory(n_con: int, n_unc: int) -> None:
    """A count too large for this machine is refused now, not after minutes of building."""
    need, available = distractor_bytes(n_con, n_unc), available_bytes()
    if available is None or need <= available:
        return
    key, value = ("n_controllable", n_con) if n_con >= n_unc else ("n_uncontrollable", n_unc)
    require(
        False,
        f"distractors.{key}",
        value,
        f"{n_con + n_unc} distractor inputs need about {need / 1e9:.1f} GB per env ({INPUT_BYTES} bytes "
        f"each), this machine has {available / 1e9:.1f} GB available",
    )


def check_distractors(d: Mapping[str, object]) -> DistractorFamily:
    """The family a ``distractors`` config describes (``conf/distractors/`` keys, resolved), or
    ``ValueError`` on its first bad value: counts, their memory, the kinds and their options."""
    counts = [d.get(key) for key in COUNTS]
    for key, value in zip(COUNTS, counts, strict=True):
        require(is_integer(value) and value >= 0, f"distractors.{key}", value, "must be an integer >= 0")
    n_con, n_unc = counts
    _check_memory(n_con, n_unc)
    st = structure_of(d)
    projection, c = st["projection"], st["reward_coupling"]
    require(isinstance(projection, bool), "distractors.projection", projection, "must be true or false")
    require(is_number(c), "distractors.reward_coupling", c, "must be a finite number (0: off)")
    family = DistractorFamily.from_config(d)  # the kinds exist; their options are finite numbers
    if c != 0:
        require(
            n_unc > 0,
            "distractors.reward_coupling",
            c,
            "reward coupling needs uncontrollable inputs: distractors.n_uncontrollable > 0",
        )
    _check_kind_options(family.options)
    if family.uncontrollable == "noisy_tv":
        tv = (str(family.options["tv_domain"]), str(family.options["tv_task"]))
        require(
            tv in dmc_tasks(),  # the suite's ALL_TASKS, read without importing MuJoCo
            "distractors.tv_domain/tv_task",
            "-".join(tv),
            "is not a dm_control suite task (dm_control.suite.ALL_TASKS), e.g. humanoid-run, dog-run",
        )
    return family


def _check_kind_options(options: Mapping[str, object]) -> None:
    """The rules that compare the options' values (``options`` may hold keys the kinds do not read,
    a preset's defaults: they are held to the same rules)."""
    for low, high in (*RANGES, ("theta_low", "theta_high")):
        if low in options and options.get(high) is not None:
            lo, hi = options[low], options[high]
            for key, value in ((low, lo), (high, hi)):
                require(is_number(value), f"distractors.{key}", value, "must be a finite number")
            require(lo <= hi, f"distractors.{low}", lo, f"must be <= distractors.{high}={hi}")
    for key, (ok, rule) in OPTION_RULES.items():
        if key in options:
            require(ok(options[key]), f"distractors.{key}", options[key], rule)


def distractor_preset(name: str) -> dict:
    """The ``distractors`` config of ``distractors=<name>`` (``ValueError``: no such preset)."""
    names = preset_names("distractors")
    if name not in names:
        close = difflib.get_close_matches(str(name), names, n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise ValueError(f"distractors={name!r} is not a distractor family{hint}; allowed: {names}")
    return compose_preset("distractors", name)


def family_options(preset: Mapping[str, object]) -> list[str]:
    """The keys of a ``distractors`` preset a caller may change: the counts, the options the two
    blocks' kinds read and, where the family has one, its ``reward_coupling``. The other keys
    (which kinds, the projection) are what the family is."""
    st = structure_of(preset)
    keys = set(COUNTS)
    for block in BLOCK_NAMES:
        keys |= set(kind_spec(block, str(st[block])).options)
    if float(st["reward_coupling"]) != 0:
        keys.add("reward_coupling")
    return sorted(keys)


@functools.cache
def _preset_structure(name: str) -> dict[str, object]:
    """:func:`structure_of` the preset ``name``, read once per process (a report asks per run)."""
    return structure_of(distractor_preset(name))


def family_name(d: Mapping[str, object]) -> str:
    """The name a run's distractors are filed under: the preset's (``distractors.family``) or,
    where the config changed what the family is (a block's kind, the projection, a reward
    coupling turned on or off), the preset's name and each change, ``paper+uncontrollable=lorenz``:
    a report never pools such runs with the preset's own. A name that is no preset stays as it is."""
    st = structure_of(d)
    base = str(st["family"]).split("+")[0]
    try:
        preset = _preset_structure(base)
    except ValueError:
        return str(st["family"])
    changed = [f"{k}={st[k]}" for k in (*BLOCK_NAMES, "projection") if str(st[k]) != str(preset[k])]
    if (float(st["reward_coupling"]) != 0) != (float(preset["reward_coupling"]) != 0):
        changed.append(f"reward_coupling={st['reward_coupling']}")
    return "+".join([base, *changed])


def distractor_family(name: str, overrides: Mapping[str, object]) -> tuple[DistractorFamily, int, int]:
    """The family ``distractors=<name>`` with ``overrides`` (``ValueError`` for a key the family
    does not read, or a value ``run.py`` refuses: :func:`check_distractors`), and its
    ``n_controllable``, ``n_uncontrollable``. ``controllable`` / ``uncontrollable`` choose a
    block's kind (a registered name or a ``Kind`` subclass's import path) as
    ``distractors.<block>=`` does for ``run.py``; its options join the allowed ones, and the
    family's name says so (:func:`family_name`)."""
    kinds = {k: v for k, v in overrides.items() if k in BLOCK_NAMES}  # a kind by name or import path
    preset = {**distractor_preset(name), **kinds}
    allowed = sorted([*family_options(preset), *BLOCK_NAMES])
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise ValueError(f"distractors={name!r} has no option {', '.join(unknown)}; allowed: {allowed}")
    config = {**preset, **overrides}
    config["family"] = family_name(config)
    return check_distractors(config), config["n_controllable"], config["n_uncontrollable"]
