"""A distractor kind of your own: sinusoids with a random frequency and phase per input.

``x_j(t) = mean_j + amplitude * sin(theta_j(t))``, ``theta_j(t + 1) = theta_j(t) + 2 pi f_j``: the
frequency ``f_j ~ U(freq_low, freq_high)`` and the mean ``mean_j ~ U(mean_low, mean_high)`` are
drawn once per experiment from the seed's distractor stream (:meth:`draw`), the phase
``theta_j(0) ~ U(0, 2 pi)`` at every episode start from the seed's noise stream (:meth:`reset`).
Uncontrollable and predictable: a mask should close these gates. Run it from this directory,
on PYTHONPATH (the tools never import from the current directory):

    PYTHONPATH=. absmask-run hydra.searchpath=[file://conf] distractors=sinusoids

``conf/distractors/sinusoids.yaml`` names this class by its import path; the run's
``config.yaml`` records it, so ``evaluate.py --probe`` (which scales ``scaled``) finds it too,
given the same ``PYTHONPATH=.`` (or the module installed).
"""

from __future__ import annotations

import math

import torch

from absmask_rl.envs.distractors.kinds import Kind


class Sinusoid(Kind):
    name, group = "sinusoid", "uncontrollable"  # labels: uncontrollable:sinusoid[j]
    parameters = ("frequency", "mean", "amplitude")  # what draw returns, checkpointed per seed
    options = ("freq_low", "freq_high", "mean_low", "mean_high", "amplitude")  # distractors.* keys
    scaled = ("mean_low", "mean_high", "amplitude")  # what the probe's shift_x<f> multiplies

    def draw(self, generator: torch.Generator, scale: float = 1.0) -> dict[str, torch.Tensor]:
        def uniform(low: float, high: float) -> torch.Tensor:
            return low + (high - low) * torch.rand(self.n, generator=generator)

        return {
            "frequency": uniform(self.option("freq_low"), self.option("freq_high")),
            "mean": uniform(self.option("mean_low", scale), self.option("mean_high", scale)),
            "amplitude": torch.full((self.n,), self.option("amplitude", scale)),
        }

    def reset(self, p, noise, relevant):  # the state is the phase, [G, M, n]
        return 2 * math.pi * noise.uniform(self.n)

    def step(self, p, state, action, relevant, noise):
        return torch.remainder(state + 2 * math.pi * p["frequency"], 2 * math.pi)

    def observe(self, p, state):
        return p["mean"] + p["amplitude"] * torch.sin(state)

    def center(self, p):  # what the probe's "constant" condition holds the inputs at
        return p["mean"]
