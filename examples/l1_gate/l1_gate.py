"""A mask method of your own: the paper's sigmoid gate with an L1 prior, trained by the critic.

``alpha = sigmoid(phi)`` per (seed, input), as the paper's mask; the critic loss trains it and
gets ``lam * sum_j alpha_j`` added (a sparsity prior that pushes unused gates shut); the actor
sees ``alpha.detach() * s``. Run it from this directory, on PYTHONPATH, with no edit of absmask-rl:

    PYTHONPATH=. absmask-run hydra.searchpath=[file://conf] mask=l1_gate

``conf/mask/l1_gate.yaml`` names this class by ``_target_``; ``evaluate.py``, ``report.py`` and
``resume=true`` import it as the run's ``config.yaml`` records it, from the installed packages or
``PYTHONPATH`` (never from the current directory or the run's directory: give them the same
``PYTHONPATH=.``, or ``pip install`` the module).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from absmask_rl.methods import Method, MethodConfig
from absmask_rl.modules.mask import InputMask
from absmask_rl.modules.routing import routed


@dataclass
class L1GateConfig(MethodConfig):
    """The ``mask`` entry's schema and the method's declaration: Hydra checks its types and keys
    (``mask.lam=abc`` is refused), :meth:`check` its rules, before torch is imported."""

    mode: str = "l1_gate"  # its identity: the name its runs are filed under
    lam: float = 1.0e-3  # weight of sum_j alpha_j in the critic loss
    lr: float | None = None  # null: the critic's learning rate

    label: ClassVar[str] = "L1-C"  # what report.py calls its runs

    def check(self, cfg) -> None:
        super().check(cfg)  # the algorithms it supports: SAC, TD3 and PPO (the default)
        if self.lam < 0:
            raise ValueError(f"mask.lam={self.lam} is invalid: must be a number >= 0")


class L1Gate(Method):
    Config = L1GateConfig

    def __init__(self, config: L1GateConfig, context) -> None:
        super().__init__(config, context)
        self.masks["critic"] = InputMask(context.n_inputs, n_seeds=context.n_seeds).to(context.device)
        self.routed = routed(self.masks["critic"], "critic")  # the actor sees it detached

    def loss_terms(self, loss: str, batch=None):
        """``[n_seeds]`` added to the critic loss: the prior on the gates."""
        if loss != "critic":
            return {}
        return {"critic": self.config.lam * self.masks["critic"].alpha().sum(-1)}
