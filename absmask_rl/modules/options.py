"""The values the networks' options take: ``algo.activation`` (and ``mask.activation``),
``precision`` and ``compile_mode``.

Why a module of its own: ``run.py`` checks a config against these before torch is imported (the
modules that use them import torch, which alone takes seconds), so it names no torch class.
"""

ACTIVATIONS = ("relu", "tanh")  # modules.networks maps each to its torch class
PRECISIONS = ("fp32", "bf16", "auto")  # algos.precision: "auto" is bf16 where it is fast
COMPILE_MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
