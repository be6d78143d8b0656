"""What a distractor kind reads from the ``distractors`` group, and where its code is: the
declarations a family's options are checked against (:class:`KindSpec`), and the registry of the
kinds by name.

Why apart from the kinds' code (:mod:`~absmask_rl.envs.distractor_kinds`, torch): ``run.py``
checks a config before torch is imported, so a bad family option is answered at once. A built-in
kind's declaration is written here and names its class by import path (Gymnasium's entry-point
convention); the class declares the same (its ``options`` class attributes), which a fast test
holds equal. A plugin's kind is registered as a class and declares itself.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

BLOCK_NAMES = ("controllable", "uncontrollable")
_KINDS = "absmask_rl.envs.distractor_kinds"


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
        kind = importlib.import_module(_KINDS).Kind
        if not (isinstance(cls, type) and issubclass(cls, kind)):
            raise ValueError(f"distractors.{block}={name!r} is not a subclass of {_KINDS}.Kind")
        return KindSpec.of(cls)
    raise ValueError(
        f"distractors.{block}={name!r} is not a kind; allowed: {kind_names(block)} (or a Kind "
        "subclass's import path, or one a plugin registers: plugins=[my_pkg])"
    )
