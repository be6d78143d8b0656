"""The run records' statistics of the gates."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.run.records import alpha_group_means, gate_auroc

LABELS = [
    "relevant:position[0]",
    "relevant:velocity[0]",
    "controllable[0]",
    "uncontrollable[0]",
    "uncontrollable[1]",
]


@pytest.mark.parametrize(
    ("gates", "expected"),
    [
        ([0.9, 0.8, 0.1, 0.2, 0.3], 1.0),  # every relevant gate above every distractor's
        ([0.1, 0.2, 0.9, 0.8, 0.7], 0.0),
        ([0.5] * 5, 0.5),  # the initial mask: chance
        ([0.9, 0.1, 0.5, 0.05, 0.1], 4.5 / 6),  # 0.9 beats all 3; 0.1 beats 0.05, ties 0.1 (half)
    ],
)
def test_gate_auroc_is_the_share_of_relevant_distractor_pairs_ordered_right(gates, expected):
    assert gate_auroc(torch.tensor(gates), LABELS) == pytest.approx(expected)


def test_gate_auroc_needs_both_kinds_of_input():
    assert gate_auroc(torch.tensor([0.3, 0.4]), LABELS[:2]) is None
    assert gate_auroc(torch.tensor([0.3, 0.4]), LABELS[2:4]) is None


def test_group_means():
    means = alpha_group_means(torch.tensor([0.9, 0.7, 0.1, 0.2, 0.4]), LABELS)
    assert means == pytest.approx(
        {"relevant": 0.8, "controllable": 0.1, "uncontrollable": 0.3, "distractor": 0.7 / 3}
    )
