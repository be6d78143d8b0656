"""The tuning table of the baselines' one hyperparameter each (``report.py --tuning``, the sweep of
``+experiment=tune_baselines``): per method, the values tried, each tuning task's mean final
return +- its standard error over seeds and the gate AUROC, and the value the rule chooses.

The rule (docs/baselines.md, "Tuning protocol"): a value's score is its mean final return over the
tuning tasks (each task's mean over seeds; DMC returns share the 0-1000 scale, so a mean over tasks
weighs them alike), with the standard error ``sqrt(sum_t se_t^2) / T`` of that mean. The best
score wins; values within one standard error of it (the best's) are tied, and the tie goes to the
highest gate AUROC (mean over tasks), then to the higher score. Why the tie-break: at a tuning
budget two values' returns are often indistinguishable, and the baselines are compared on how
well they separate the inputs as much as on return. A value not run on every task the method was
tuned on cannot be compared fairly and is listed, never chosen.

Runs are read by :func:`absmask_rl.report.results.load`, as the report reads them.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from absmask_rl.envs.distractors.family import family_name
from absmask_rl.report.results import Excluded, Group, differences, load
from absmask_rl.report.statistics import run_metrics, write_csv

# report label -> the one hyperparameter the protocol tunes (STG in any routing: "STG-<routing>")
TUNED = {"STG": "mask.lam", "GL": "mask.lam", "DBC": "aux.bisim_coef"}
UNTUNED = {  # why these have no such key (the docs list it too)
    "DeepMDP": "its losses are summed unweighted; the rest are the sources' architecture and optimiser",
    "M": "MaDi's masker is trained by the critic loss alone: no penalty or loss weight",
}


class TuningError(ValueError):
    """No tuned method's runs, or trials that differ in more than the tuned value."""


def tuned_key(variant: str) -> str | None:
    """The config key tuned for a report label (``STG-C``, ``GL``, ``DBC``, with ``+LN`` or not);
    ``None`` for a method the protocol does not tune."""
    base = variant.removesuffix("+LN")
    return TUNED["STG"] if base.startswith("STG-") else TUNED.get(base)


def shown_value(value: float) -> str:
    """A grid value as the tables write it: ``1e-4`` below 0.001 (as the presets are named), else
    plainly (``0.001``, ``0.5``, ``5``), so a grid's decades read alike."""
    if value != 0 and abs(value) < 1e-3:
        mantissa, exponent = f"{value:.4e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return f"{value:g}"


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error (``std(ddof=1) / sqrt(n)``) of ``values``; one value: s.e. 0, so a
    single seed ties only with an equal score."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("no values to average")
    se = float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else 0.0
    return float(x.mean()), se


@dataclass(frozen=True)
class Trial:
    """One method at one value on one task: its seeds' final returns and AUROCs."""

    method: str
    key: str
    value: float
    task: str
    seeds: tuple[int, ...]
    returns: tuple[float, ...]
    aurocs: tuple[float, ...] = ()  # the seeds with a relevance score

    @property
    def auroc(self) -> float | None:
        return float(np.mean(self.aurocs)) if self.aurocs else None


@dataclass(frozen=True)
class Score:
    """One method's value: its trials (task -> trial) and the score over tasks."""

    value: float
    trials: dict[str, Trial]
    mean: float
    se: float
    auroc: float | None
    missing: tuple[str, ...] = ()  # tuning tasks without a trial: not a candidate

    @property
    def complete(self) -> bool:
        return not self.missing


@dataclass(frozen=True)
class Choice:
    """A method's chosen value, every value's score (by value) and the rule's reasoning."""

    method: str
    key: str
    value: float
    tasks: tuple[str, ...]
    scores: tuple[Score, ...]
    tied: tuple[float, ...]
    reason: str


def score(trials: Sequence[Trial], tasks: Sequence[str]) -> Score:
    """The score of one method's value from its per-task ``trials`` over the tuning ``tasks``."""
    by_task = {t.task: t for t in trials}
    present = [by_task[t] for t in tasks if t in by_task]
    stats = [mean_se(t.returns) for t in present]
    mean = float(np.mean([m for m, _ in stats]))
    se = math.sqrt(sum(s * s for _, s in stats)) / len(stats)
    aurocs = [t.auroc for t in present if t.auroc is not None]
    return Score(
        trials[0].value,
        by_task,
        mean,
        se,
        float(np.mean(aurocs)) if aurocs else None,
        tuple(t for t in tasks if t not in by_task),
    )


def choose(trials: Sequence[Trial]) -> Choice:
    """The rule applied to one method's ``trials`` (every value on every task it was tried on)."""
    methods = sorted({t.method for t in trials})
    if len(methods) != 1:
        raise TuningError(f"choose() takes one method's trials, got {methods or 'none'}")
    tasks = tuple(sorted({t.task for t in trials}))
    by_value: dict[float, list[Trial]] = {}
    for t in trials:
        by_value.setdefault(t.value, []).append(t)
    for value, ts in by_value.items():
        twice = sorted(task for task, n in Counter(t.task for t in ts).items() if n > 1)
        if twice:
            where = f"{methods[0]} at {trials[0].key}={shown_value(value)}"
            raise TuningError(f"{where}: more than one trial on {twice}")
    scores = tuple(score(ts, tasks) for _, ts in sorted(by_value.items()))
    candidates = [s for s in scores if s.complete]
    if not candidates:
        raise TuningError(f"{methods[0]}: no value was run on every tuning task {list(tasks)}")
    best = max(candidates, key=lambda s: s.mean)
    tied = [s for s in candidates if s.mean >= best.mean - best.se]
    chosen = max(tied, key=lambda s: (-math.inf if s.auroc is None else s.auroc, s.mean))
    others = [s for s in tied if s is not chosen]
    if not others:
        reason = f"best return {best.mean:.1f} +- {best.se:.1f}, no other value within one s.e."
    elif chosen is best:
        reason = (
            f"best return {best.mean:.1f} +- {best.se:.1f}; tied within one s.e. with "
            f"{_values(others)}, whose AUROC is not higher ({_aurocs(others)} against {_auroc(chosen)})"
        )
    else:
        reason = (
            f"return {chosen.mean:.1f} is within one s.e. of the best ({shown_value(best.value)}: "
            f"{best.mean:.1f} +- {best.se:.1f}); highest AUROC of the tied values ({_auroc(chosen)} "
            f"against {_aurocs(others)})"
        )
    return Choice(
        methods[0], trials[0].key, chosen.value, tasks, scores, tuple(s.value for s in tied), reason
    )


def _auroc(s: Score) -> str:
    return "-" if s.auroc is None else f"{s.auroc:.3f}"


def _aurocs(scores: Sequence[Score]) -> str:
    return ", ".join(_auroc(s) for s in scores)


def _values(scores: Sequence[Score]) -> str:
    return ", ".join(shown_value(s.value) for s in scores)


@dataclass
class Tuning:
    """What ``report.py --tuning`` read and chose."""

    choices: list[Choice]
    ignored: dict[str, int]  # untuned variant -> runs (-C, -D, DeepMDP... in the same directories)
    excluded: list[Excluded]
    budget: str


def trials_of(groups: Sequence[Group]) -> tuple[list[Trial], dict[str, int]]:
    """The tuned methods' trials of ``groups`` (one per group) and the runs of the other variants."""
    trials, ignored = [], {}
    for g in groups:
        key = tuned_key(g.variant)
        if key is None:
            ignored[g.variant] = ignored.get(g.variant, 0) + len(g.runs)
            continue
        value = OmegaConf.select(g.runs[0].config, key)
        metrics = [run_metrics(r) for r in g.runs]
        trials.append(
            Trial(
                g.variant,
                key,
                float(value),
                g.task,
                tuple(g.seeds),
                tuple(float(m["final_return"]) for m in metrics),
                tuple(float(m["gate_auroc"]) for m in metrics if m["gate_auroc"] is not None),
            )
        )
    return trials, ignored


def _check_one_setting(groups: Sequence[Group]) -> None:
    """Within a method every trial's setting but the tuned value is the same, and across methods
    the base setting (budget, algorithm, evaluation...): otherwise values would be compared at
    different budgets, say. ``groups``: the tuned methods' groups only."""
    by_method: dict[str, set[str]] = {}
    bases: set[str] = set()
    for g in groups:
        run = g.runs[0]
        lines = [line for line in run.setting.splitlines() if not line.startswith(f"{tuned_key(g.variant)}=")]
        by_method.setdefault(g.variant, set()).add("\n".join(lines))
        bases.add(run.base_setting)
    for method, settings in sorted(by_method.items()):
        if len(settings) > 1:
            raise TuningError(
                f"{method}: its trials differ in more than {tuned_key(method)}: {_differing(settings)}; "
                "read one sweep's directories at a time"
            )
    if len(bases) > 1:
        raise TuningError(f"the methods' trials differ in {_differing(bases)}; read one sweep at a time")


def _differing(settings: set[str]) -> list[str]:
    return list(differences(list(settings))[0])


def _budget(groups: Sequence[Group]) -> str:
    cfg = groups[0].runs[0].config
    seeds = sorted({s for g in groups for s in g.seeds})
    d = cfg.distractors
    return (
        f"{cfg.algo.name.upper()}, {int(cfg.total_frames)} frames per seed "
        f"({int(cfg.algo.learning_starts)} random), seeds {_seed_list(seeds)}, distractors "
        f"{family_name(d)} ({d.n_controllable} controllable + {d.n_uncontrollable} uncontrollable), "
        f"evaluation every {cfg.eval.interval} frames, {cfg.eval.episodes} episodes"
    )


def _seed_list(seeds: Sequence[int]) -> str:
    contiguous = seeds == list(range(seeds[0], seeds[-1] + 1))
    return f"{seeds[0]}-{seeds[-1]}" if contiguous and len(seeds) > 1 else ", ".join(map(str, seeds))


def tune(dirs: Sequence[Path], min_evaluations: int = 2, skip: Path | None = None) -> Tuning:
    """Read the runs below ``dirs`` and apply the rule to every tuned method found."""
    groups, _, excluded = load(list(dirs), min_evaluations, skip=skip)
    tuned = [g for g in groups if tuned_key(g.variant) is not None]
    if not tuned:
        found = sorted({g.variant for g in groups}) or "none"
        raise TuningError(
            f"no run of a tuned method below {list(map(str, dirs))} (variants found: {found}; "
            f"tuned: STG-<routing>, GL, DBC)"
        )
    _check_one_setting(tuned)
    trials, ignored = trials_of(groups)
    by_method = itertools.groupby(sorted(trials, key=attrgetter("method")), key=attrgetter("method"))
    choices = [choose(list(ts)) for _, ts in by_method]
    return Tuning(choices, ignored, excluded, _budget(tuned))


def rows(tuning: Tuning) -> list[dict[str, object]]:
    """The CSV's rows: one per (method, value, task), and per (method, value) one with task
    ``mean`` (the score), each saying whether the value is tied with the best and chosen."""
    out: list[dict[str, object]] = []
    for c in tuning.choices:
        for s in c.scores:
            common = {"method": c.method, "key": c.key, "value": s.value}
            flags = {"tied": s.value in c.tied, "chosen": s.value == c.value}
            for t in (s.trials[task] for task in c.tasks if task in s.trials):
                mean, se = mean_se(t.returns)
                metrics = {"final_return": mean, "final_return_se": se, "gate_auroc": t.auroc}
                out.append({**common, "task": t.task, "seeds": len(t.returns), **metrics, **flags})
            seeds = min(len(t.returns) for t in s.trials.values())
            metrics = {"final_return": s.mean, "final_return_se": s.se, "gate_auroc": s.auroc}
            out.append({**common, "task": "mean", "seeds": seeds, **metrics, **flags})
    return out


def _cell(t: Trial | None) -> str:
    if t is None:
        return "not run"
    mean, se = mean_se(t.returns)
    auroc = "" if t.auroc is None else f" ({t.auroc:.3f})"
    return f"{mean:.1f} +- {se:.1f}{auroc}"


def markdown(tuning: Tuning) -> str:
    """``tuning.md``: the rule, the budget, one table per method and the chosen values."""
    lines = [
        "# Tuning",
        "",
        f"Budget: {tuning.budget}.",
        "",
        "Rule: a value's score is its mean final return over the tuning tasks (each task's mean over "
        "seeds), +- the standard error of that mean; values within one standard error of the best "
        "score are tied, and the tie goes to the highest gate AUROC (mean over tasks), then the higher "
        "score. Cells: mean final return +- s.e. over seeds (gate AUROC, mean over seeds).",
        "",
    ]
    for c in tuning.choices:
        lines += [f"## {c.method}: `{c.key}`", ""]
        lines.append("| value | " + " | ".join(c.tasks) + " | score | AUROC | seeds | |")
        lines.append("| --- " * (len(c.tasks) + 5) + "|")
        for s in c.scores:
            mark = "**chosen**" if s.value == c.value else "tied" if s.value in c.tied else ""
            if s.missing:
                mark = f"not on {', '.join(s.missing)}"
            seeds = sorted({len(t.returns) for t in s.trials.values()})
            cells = [shown_value(s.value), *(_cell(s.trials.get(task)) for task in c.tasks)]
            cells += [f"{s.mean:.1f} +- {s.se:.1f}", _auroc(s), "/".join(map(str, seeds)), mark]
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", f"Chosen: `{c.key}={shown_value(c.value)}` ({c.reason}).", ""]
    lines += ["## Chosen values", "", "| method | key | value | why |", "| --- | --- | --- | --- |"]
    lines += [f"| {c.method} | `{c.key}` | {shown_value(c.value)} | {c.reason} |" for c in tuning.choices]
    lines.append("")
    if tuning.ignored:
        lines += ["Not tuned, left out:", ""]
        for variant, n in sorted(tuning.ignored.items()):
            why = UNTUNED.get(variant.removesuffix("+LN"), "not one of the tuned baselines")
            lines.append(f"- {variant} ({n} runs): {why}")
        lines.append("")
    if tuning.excluded:
        lines += ["Excluded runs:", ""]
        lines += [f"- `{e.path}`: {e.reason}" for e in tuning.excluded]
        lines.append("")
    return "\n".join(lines)


def write(dirs: Sequence[Path], out: Path, min_evaluations: int = 2) -> Tuning:
    """Write ``tuning.md`` and ``tuning.csv`` into ``out`` from the runs below ``dirs``."""
    out = Path(out)
    tuning = tune(dirs, min_evaluations, skip=out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows(tuning), out / "tuning.csv")
    (out / "tuning.md").write_text(markdown(tuning))
    return tuning
