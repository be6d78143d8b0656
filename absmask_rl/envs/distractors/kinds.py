"""The generative processes of the distractor families: one class per kind of distractor input.

A family (``conf/distractors/<name>.yaml``) fills two slots: ``controllable`` (``linear``, the
paper's ``x = W a + b``, or ``integrated``) with ``n_controllable`` inputs and ``uncontrollable``
(``uniform``, the paper's; ``gaussian``, ``random_walk``, ``ou``, ``switching``, ``noisy_tv``,
``marginal``, ``state_correlated``) with ``n_uncontrollable`` inputs. A kind draws one seed's
parameters once per experiment (:meth:`Kind.draw`, from that seed's parameter generator) and then
computes its inputs for ``G`` seed groups of ``M`` sub-envs at once, ``[G, M, n]``, its noise from
each group's own generator (:class:`GroupNoise`), so a seed's inputs never depend on the others of
a batch. Kinds with memory (``x_{t+1}`` depends on ``x_t``) get their previous state from the
transform, which keeps them per sub-env.

A built-in kind's name and ``distractors.*`` options are declared once, in
:data:`~absmask_rl.envs.distractors.family.BUILT_IN` (torch-free, so ``run.py`` checks them before
torch is imported); :func:`declared` gives them to its class here.

Why hand-written: TorchRL has no transform for exogenous observation processes; these are a few
tensor operations each, batched over seeds (no per-sub-env Python).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import ClassVar

import torch
from tensordict import TensorDict
from torch import Tensor

from absmask_rl.envs.distractors.family import BUILT_IN

Parameters = dict[str, Tensor]


class GroupNoise:
    """Noise of shape ``[G, M, n]``, group ``g``'s rows from ``generators[g]`` only. ``active``
    (``[G]`` bools, default all): the groups that draw; the others' rows are zeros and their
    generators untouched, so a seed's stream never depends on when another seed's episode ends
    (a partial reset after a termination)."""

    def __init__(
        self, generators: Sequence[torch.Generator], per_group: int, active: Sequence[bool] | None = None
    ) -> None:
        self.generators, self.m = generators, per_group
        self.active = [True] * len(generators) if active is None else [bool(a) for a in active]

    def _draw(self, draw, n: int, dtype: torch.dtype = torch.float32) -> Tensor:
        if len(self.generators) == 1 and self.active[0]:
            return draw(self.generators[0]).unsqueeze(0)
        return torch.stack(
            [
                draw(g) if on else torch.zeros((self.m, n), dtype=dtype)
                for g, on in zip(self.generators, self.active, strict=True)
            ]
        )

    def uniform(self, n: int) -> Tensor:
        return self._draw(lambda g: torch.rand((self.m, n), generator=g), n)

    def normal(self, n: int) -> Tensor:
        return self._draw(lambda g: torch.randn((self.m, n), generator=g), n)

    def integers(self, high: int, n: int) -> Tensor:
        return self._draw(lambda g: torch.randint(high, (self.m, n), generator=g), n, torch.int64)


def _uniform(generator: torch.Generator, shape: tuple[int, ...], low: float, high: float) -> Tensor:
    return torch.rand(shape, generator=generator) * (high - low) + low


def declared(cls: type[Kind]) -> type[Kind]:
    """A built-in kind's class decorator: its ``name``, ``options``, ``text_options`` and
    ``optional_options`` are those of the :data:`~absmask_rl.envs.distractors.family.BUILT_IN`
    entry that names this class (a plugin's kind sets them itself)."""
    path = f"{cls.__module__}:{cls.__qualname__}"
    name, spec = next(
        (n, s) for kinds in BUILT_IN.values() for n, s in kinds.items() if s.entry_point == path
    )
    cls.name, cls.options = name, spec.options
    cls.text_options, cls.optional_options = spec.text_options, spec.optional_options
    return cls


class Kind:
    """One kind of distractor input. Subclasses set ``name``, ``group`` (the label group),
    ``parameters`` (what :meth:`draw` returns), ``options`` (the ``distractors.*`` keys it reads;
    a built-in kind's ``name`` and options come from its declaration, :func:`declared`) and
    ``scaled`` (the options the probe's ``shift_x<f>`` multiplies by ``f``). ``action_dim`` and
    ``relevant_dim`` are the task's; the kinds that need more (``noisy_tv``'s second env,
    ``marginal``'s recording) get it from ``make_env`` before their parameters are drawn.

    Shapes, for ``G`` seed groups of ``M`` sub-envs and a kind of ``n`` inputs: :meth:`draw`
    returns one seed's parameters, ``[n]`` vectors (or ``[n, k]`` matrices, e.g. a weight
    ``[n, |A|]``); :meth:`prepare` gets them stacked per seed, ``[G, n]`` (``[G, n, k]``), and
    makes the vectors ``[G, 1, n]``; the state that :meth:`reset` returns and :meth:`step`
    receives and returns is ``[G, M, n]`` (a kind with more state than inputs: ``[G, M, s]``,
    which :meth:`observe` maps to ``[G, M, n]``); ``action`` is ``[G, M, |A|]`` and
    ``relevant`` (the task's inputs) ``[G, M, R]``."""

    name: ClassVar[str]
    group: ClassVar[str]
    parameters: ClassVar[tuple[str, ...]]  # the names of what :meth:`draw` returns
    options: ClassVar[tuple[str, ...]] = ()
    scaled: ClassVar[tuple[str, ...]] = ()
    text_options: ClassVar[tuple[str, ...]] = ()  # options that are names, not numbers
    optional_options: ClassVar[tuple[str, ...]] = ()  # numbers that may be null
    label_prefix: ClassVar[str | None] = None  # None: "<group>:<name>"

    def __init__(self, n: int, options: Mapping[str, object], action_dim: int, relevant_dim: int) -> None:
        self.n, self.action_dim, self.relevant_dim = n, action_dim, relevant_dim
        self.opts = {k: options[k] for k in self.options}

    def option(self, key: str, scale: float = 1.0) -> float:
        value = self.opts[key]
        return float(value) * (scale if key in self.scaled else 1.0)

    def labels(self) -> list[str]:
        prefix = self.label_prefix or f"{self.group}:{self.name}"
        return [f"{prefix}[{i}]" for i in range(self.n)]

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        """One seed's parameters, drawn once per experiment (``scale``: the probe's shift)."""
        raise NotImplementedError

    def reset(self, p: Parameters, noise: GroupNoise, relevant: Tensor) -> Tensor:
        """The state at reset, ``[G, M, n]`` (or ``[G, M, s]``; shapes: the class docstring)."""
        raise NotImplementedError

    def step(
        self, p: Parameters, state: Tensor, action: Tensor, relevant: Tensor, noise: GroupNoise
    ) -> Tensor:
        """The state after a step with ``action`` ``[G, M, |A|]`` (``state``: the one before)."""
        raise NotImplementedError

    def observe(self, p: Parameters, state: Tensor) -> Tensor:
        """The inputs ``[G, M, n]`` the networks see in ``state`` (most kinds: the state itself)."""
        return state

    def prepare_reset(self, reset: Tensor | None) -> None:
        """Called before :meth:`reset` with the sub-envs being reset (``None``: all)."""

    def center(self, p: Parameters) -> Tensor:
        """``[G, 1, n]``: the value the probe's ``constant`` condition holds the inputs at."""
        raise NotImplementedError

    def prepare(self, p: Parameters) -> Parameters:
        """The stacked parameters as :meth:`reset` and :meth:`step` read them, computed once per
        parameter set rather than at every step: vectors ``[G, 1, n]`` (ready to broadcast over the
        sub-envs), plus whatever a kind derives from them."""
        return {k: v.unsqueeze(1) if v.dim() == 2 else v for k, v in p.items()}

    def stream_state(self) -> dict:
        return {}

    def load_stream_state(self, state: dict) -> None:
        pass


@declared
class Linear(Kind):
    """The paper's controllable distractors (Eq. 3): ``x = W a_t + b`` after a step, ``x ~ U(b - 1,
    b + 1)`` at reset; ``W ~ U(weight_low, weight_high)`` (``null``: ``1/|A|``), ``b ~ U(bias_low,
    bias_high)`` (the released code's ranges)."""

    group, label_prefix = "controllable", "controllable"
    parameters = ("weight", "bias")
    scaled = ("weight_low", "weight_high", "bias_low", "bias_high")  # weight_high null: 1 / |A|

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        high = self.opts["weight_high"]
        high = (1.0 / self.action_dim if high is None else float(high)) * scale
        w = _uniform(generator, (self.n, self.action_dim), self.option("weight_low", scale), high)
        b = _uniform(generator, (self.n,), self.option("bias_low", scale), self.option("bias_high", scale))
        return {"weight": w, "bias": b}

    def reset(self, p: Parameters, noise: GroupNoise, relevant: Tensor) -> Tensor:
        return p["bias"] - 1 + 2 * noise.uniform(self.n)

    def prepare(self, p: Parameters) -> Parameters:
        return {**super().prepare(p), "weight_t": p["weight"].transpose(1, 2).contiguous()}

    def step(self, p, state, action, relevant, noise):
        return torch.baddbmm(p["bias"], action, p["weight_t"])

    def center(self, p: Parameters) -> Tensor:
        return p["bias"]


@declared
class Integrated(Linear):
    """Controllable with memory, an object the agent pushes that does not matter for reward:
    ``x_{t+1} = rho x_t + W a_t + b``; at reset ``x ~ U(c - 1, c + 1)`` around the action-free fixed
    point ``c = b / (1 - rho)``."""

    label_prefix = None
    parameters = ("weight", "bias", "rho")
    scaled = Linear.scaled

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        p = super().draw(generator, scale)
        return {**p, "rho": torch.full((self.n,), self.option("rho"))}

    def reset(self, p: Parameters, noise: GroupNoise, relevant: Tensor) -> Tensor:
        return self.center(p) - 1 + 2 * noise.uniform(self.n)

    def step(self, p, state, action, relevant, noise):
        return torch.baddbmm(torch.addcmul(p["bias"], p["rho"], state), action, p["weight_t"])

    def center(self, p: Parameters) -> Tensor:
        return p["bias"] / (1 - p["rho"])


class _AroundMean(Kind):
    """Uncontrollable kinds centred on a per-input mean ``mu ~ U(mean_low, mean_high)``."""

    group = "uncontrollable"

    def _mean(self, generator: torch.Generator, scale: float) -> Tensor:
        return _uniform(generator, (self.n,), self.option("mean_low", scale), self.option("mean_high", scale))

    def _full(self, key: str, scale: float = 1.0) -> Tensor:
        return torch.full((self.n,), self.option(key, scale))

    def center(self, p: Parameters) -> Tensor:
        return p["mean"]


@declared
class Uniform(_AroundMean):
    """The paper's uncontrollable distractors (Eq. 4): ``x ~ U(mu - delta, mu + delta)`` at every
    step and reset, ``mu ~ U(mean_low, mean_high)``."""

    label_prefix = "uncontrollable"
    parameters = ("mean", "delta")
    scaled = ("mean_low", "mean_high", "delta")

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        return {"mean": self._mean(generator, scale), "delta": self._full("delta", scale)}

    def prepare(self, p: Parameters) -> Parameters:
        q = super().prepare(p)
        return {**q, "low": q["mean"] - q["delta"], "high": q["mean"] + q["delta"], "width": 2 * q["delta"]}

    def reset(self, p, noise, relevant):
        return torch.addcmul(p["low"], noise.uniform(self.n), p["width"])

    def step(self, p, state, action, relevant, noise):
        return self.reset(p, noise, relevant)


@declared
class Gaussian(_AroundMean):
    """I.i.d. Gaussian noise dimensions, ``x ~ N(mu, sigma^2)`` at every step, ``mu ~ U(mean_low,
    mean_high)`` (the common "noise dimensions" setup of state-based DMC, e.g. the metric-learning
    studies)."""

    parameters = ("mean", "sigma")
    scaled = ("mean_low", "mean_high", "sigma")

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        return {"mean": self._mean(generator, scale), "sigma": self._full("sigma", scale)}

    def reset(self, p, noise, relevant):
        return torch.addcmul(p["mean"], noise.normal(self.n), p["sigma"])

    def step(self, p, state, action, relevant, noise):
        return self.reset(p, noise, relevant)


@declared
class RandomWalk(Uniform):
    """A bounded random walk, temporally correlated and uncontrollable: ``x_{t+1} = clip(x_t +
    sigma * eps, mu - delta, mu + delta)``, ``eps ~ N(0, 1)``; at reset ``x ~ U(mu - delta, mu +
    delta)``, the walk's stationary law (a clipped walk is uniform on its interval in the limit)."""

    label_prefix = None
    parameters = ("mean", "delta", "sigma")
    scaled = ("mean_low", "mean_high", "delta", "sigma")

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        return {**super().draw(generator, scale), "sigma": self._full("sigma", scale)}

    def step(self, p, state, action, relevant, noise):
        return torch.clamp(torch.addcmul(state, noise.normal(self.n), p["sigma"]), p["low"], p["high"])


@declared
class OrnsteinUhlenbeck(_AroundMean):
    """Discretised Ornstein-Uhlenbeck noise: ``x_{t+1} = x_t + theta (mu - x_t) + sigma * eps``, a
    mean-reverting AR(1) with lag-1 autocorrelation ``1 - theta``; ``theta ~ U(theta_low,
    theta_high)`` per dimension, ``mu ~ U(mean_low, mean_high)``; at reset ``x`` is drawn from the
    stationary law ``N(mu, sigma^2 / (1 - (1 - theta)^2))``."""

    parameters = ("mean", "theta", "sigma")
    scaled = ("mean_low", "mean_high", "sigma")

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        mean = self._mean(generator, scale)
        theta = _uniform(generator, (self.n,), self.option("theta_low"), self.option("theta_high"))
        return {"mean": mean, "theta": theta, "sigma": self._full("sigma", scale)}

    def reset(self, p, noise, relevant):
        std = p["sigma"] / torch.sqrt(1 - (1 - p["theta"]) ** 2)
        return torch.addcmul(p["mean"], noise.normal(self.n), std)

    def step(self, p, state, action, relevant, noise):
        return torch.addcmul(torch.lerp(state, p["mean"], p["theta"]), p["sigma"], noise.normal(self.n))


@declared
class Switching(Kind):
    """VaGraM's distractor dimensions (Voelcker et al., ICLR 2022, ``mbrl/env/distractor_dimensions.py``,
    linear=False, switching=True): ``y = A d_t``, ``d_{t+1} = y + 0.1 sin(B y)``, each dimension
    reset to a fixed random vector ``r`` when ``|d| > 20``; ``A ~ N(0, 1)``, ``B ~ N(0, 10)^2``,
    ``r ~ N(0, 1)``, ``d_0 ~ N(0, 0.1^2)``. Chaotic and uncontrollable; the input is ``gain * d``."""

    group = "uncontrollable"
    parameters = ("dynamics", "frequencies", "restart", "gain")
    scaled = ("gain",)
    threshold = 20.0

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        n = self.n
        return {
            "dynamics": torch.randn((n, n), generator=generator),
            "frequencies": (10 * torch.randn((n, n), generator=generator)) ** 2,
            "restart": torch.randn((n,), generator=generator),
            "gain": torch.full((n,), self.option("gain", scale)),
        }

    def prepare(self, p: Parameters) -> Parameters:
        q = super().prepare(p)
        return {
            **q,
            "dynamics_t": p["dynamics"].transpose(1, 2),
            "frequencies_t": p["frequencies"].transpose(1, 2),
        }

    def reset(self, p, noise, relevant):
        return 0.1 * noise.normal(self.n)

    def step(self, p, state, action, relevant, noise):
        y = torch.bmm(state, p["dynamics_t"])
        d = y + 0.1 * torch.sin(torch.bmm(y, p["frequencies_t"]))
        return torch.where(d.abs() > self.threshold, p["restart"], d)

    def observe(self, p: Parameters, state: Tensor) -> Tensor:
        return p["gain"] * state

    def center(self, p: Parameters) -> Tensor:
        return torch.zeros_like(p["gain"])


@declared
class StateCorrelated(Kind):
    """Redundant inputs, noisy linear functions of the task's own (relevant) inputs: ``x = C s +
    sigma * eps``, ``C ~ N(0, weight_scale^2 / R)`` over the ``R`` relevant inputs. Not needed
    (the state is there) but informative, so "irrelevant" is not well defined: a limit case."""

    group = "redundant"
    parameters = ("coupling", "sigma")
    scaled = ("weight_scale", "sigma")

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        std = self.option("weight_scale", scale) / math.sqrt(max(1, self.relevant_dim))
        return {
            "coupling": torch.randn((self.n, self.relevant_dim), generator=generator) * std,
            "sigma": torch.full((self.n,), self.option("sigma", scale)),
        }

    def prepare(self, p: Parameters) -> Parameters:
        return {**super().prepare(p), "coupling_t": p["coupling"].transpose(1, 2)}

    def reset(self, p, noise, relevant):
        x = torch.bmm(relevant.to(p["coupling_t"].dtype), p["coupling_t"])
        return torch.addcmul(x, noise.normal(self.n), p["sigma"])

    def step(self, p, state, action, relevant, noise):
        return self.reset(p, noise, relevant)

    def center(self, p: Parameters) -> Tensor:
        return torch.zeros_like(p["sigma"])


@declared
class Marginal(Kind):
    """Marginal-matched noise: input ``j`` is an i.i.d. draw from the empirical marginal of one of
    the task's own relevant inputs, ``source[j]``, recorded once per experiment from
    ``marginal_frames`` random-action steps of the task (``envs.env.record_relevant``), so no
    scale or range tells it apart from a relevant input (the idea of Grooten et al.'s noise features);
    ``source ~ U{0, ..., R - 1}`` per experiment; the input is ``gain * value``."""

    group = "uncontrollable"
    parameters = ("source", "gain")
    scaled = ("gain",)

    def bind_table(self, tables: Tensor) -> None:
        """``[G, T, R]``: each seed's recorded relevant inputs."""
        self.tables = tables

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        return {
            "source": torch.randint(self.relevant_dim, (self.n,), generator=generator),
            "gain": torch.full((self.n,), self.option("gain", scale)),
        }

    def reset(self, p, noise, relevant):
        g, t, r = self.tables.shape
        rows = noise.integers(t, self.n)  # [G, M, n]
        flat = rows * r + p["source"]
        values = torch.gather(self.tables.reshape(g, 1, t * r).expand(-1, rows.shape[1], -1), 2, flat)
        return p["gain"] * values

    def step(self, p, state, action, relevant, noise):
        return self.reset(p, noise, relevant)

    def center(self, p: Parameters) -> Tensor:
        means = self.tables.mean(1)  # [G, R]
        return p["gain"] * torch.gather(means, 1, p["source"][:, 0]).unsqueeze(1)


@declared
class NoisyTV(Kind):
    """A "noisy TV": the full state of a second dm_control env (``tv_domain``-``tv_task``, default
    humanoid-run) driven by uniform random actions, the control of Voelcker et al. (RLC 2024):
    physically structured, temporally correlated and uncontrollable. Input ``j`` is dimension
    ``dims[j]`` (drawn per experiment) of ``ceil(n / D)`` TV copies per sub-env, times ``gain``;
    a TV episode restarts with its task episode. Costs a second physics step per env step."""

    group = "uncontrollable"
    parameters = ("dims", "gain")
    scaled = ("gain",)

    tv = None  # the second env, bound by ``bind_tv``

    def bind_tv(self, tv, copies: int, tv_dim: int) -> None:
        """``tv``: a :class:`~absmask_rl.envs.lockstep.DMCBatch` of ``G * M * copies`` sub-envs."""
        self.tv, self.copies, self.tv_dim = tv, copies, tv_dim
        space = tv.action_spec.space
        self._low, self._width = space.low[0], space.high[0] - space.low[0]

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> Parameters:
        dims = torch.randperm(self.copies * self.tv_dim, generator=generator)[: self.n]
        return {"dims": dims, "gain": torch.full((self.n,), self.option("gain", scale))}

    def observe(self, p: Parameters, state: Tensor) -> Tensor:
        dims = p["dims"].expand(-1, state.shape[1], -1)
        return p["gain"] * torch.gather(state, 2, dims)

    def prepare_reset(self, reset: Tensor | None) -> None:
        td = None
        if reset is not None:
            td = TensorDict(
                {"_reset": reset.reshape(-1).repeat_interleave(self.copies).unsqueeze(-1)}, self.tv.batch_size
            )
        self._tv_reset = self.tv.reset(td)["observation"]

    def _grouped(self, obs: Tensor, groups: int) -> Tensor:
        return obs.reshape(groups, -1, self.copies * self.tv_dim)

    def reset(self, p, noise, relevant):
        return self._grouped(self._tv_reset, relevant.shape[0])

    def step(self, p, state, action, relevant, noise):
        a = self._low + self._width * noise.uniform(self.copies * self.tv.action_spec.shape[-1])
        td = TensorDict({"action": a.reshape(self.tv.batch_size[0], -1)}, self.tv.batch_size)
        return self._grouped(self.tv.step(td)["next", "observation"], relevant.shape[0])

    def center(self, p: Parameters) -> Tensor:
        return torch.zeros_like(p["gain"])

    def stream_state(self) -> dict:
        """The TV's replay record: its physics mid-episode, not only its next reset."""
        return {"tv_replay": self.tv.replay_state()}

    def load_stream_state(self, state: dict) -> None:
        self.tv.load_replay_state(state["tv_replay"])
