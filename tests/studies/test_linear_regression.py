"""Study A: the closed-form expected updates (Appendix B) and the dynamics they produce."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.studies.linear_regression import (
    LinearModels,
    Problem,
    expected_objective,
    full_expected_gradient,
    gated_expected_gradient,
    initial_weights,
    oracle_expected_gradient,
    second_moments,
    simulate,
    squared_error,
)

P = Problem(slope=5.0, intercept=-5.0)


def _random_point(seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    w = torch.randn(7, 3, generator=g, dtype=torch.float64) * 3
    phi = torch.randn(7, 2, generator=g, dtype=torch.float64)
    return w, phi


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_oracle_update_is_gradient_of_expected_loss(seed: int) -> None:
    w, _ = _random_point(seed)
    w2 = w[:, :2].clone().requires_grad_(True)
    zero = torch.zeros(7, 1, dtype=torch.float64)
    expected_objective(torch.cat([w2, zero], -1), torch.ones(7, 2, dtype=torch.float64), P).sum().backward()
    torch.testing.assert_close(oracle_expected_gradient(w[:, :2], P), w2.grad)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_full_update_is_gradient_of_expected_loss(seed: int) -> None:
    w, _ = _random_point(seed)
    w = w.requires_grad_(True)
    expected_objective(w, torch.ones(7, 2, dtype=torch.float64), P).sum().backward()
    torch.testing.assert_close(full_expected_gradient(w.detach(), P), w.grad)


@pytest.mark.parametrize("temperature", [1.0, 3.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_gated_update_is_gradient_of_expected_loss(seed: int, temperature: float) -> None:
    w, phi = _random_point(seed)
    w, phi = w.requires_grad_(True), phi.requires_grad_(True)
    alpha = torch.sigmoid(temperature * phi)
    expected_objective(w, alpha, P).sum().backward()
    grad_w, grad_phi = gated_expected_gradient(w.detach(), alpha.detach(), temperature, P)
    torch.testing.assert_close(grad_w, w.grad)
    torch.testing.assert_close(grad_phi, phi.grad)


def test_expected_loss_uses_the_moments_of_x_and_d() -> None:
    """A Monte-Carlo estimate of 1/2 E[(f - Y)^2] agrees with the closed form."""
    w, phi = _random_point(5)
    alpha = torch.sigmoid(phi)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(400_000, generator=g, dtype=torch.float64)
    d = torch.rand(400_000, generator=g, dtype=torch.float64)
    f = w[:, :1] + w[:, 1:2] * alpha[:, :1] * x + w[:, 2:3] * alpha[:, 1:2] * d
    monte_carlo = 0.5 * (f - (P.slope * x + P.intercept)).pow(2).mean(-1)
    torch.testing.assert_close(expected_objective(w, alpha, P), monte_carlo, rtol=1e-2, atol=1e-2)


def test_squared_error_on_points_equals_direct_evaluation() -> None:
    w, phi = _random_point(3)
    alpha = torch.sigmoid(phi)
    g = torch.Generator().manual_seed(1)
    x = torch.randn(7, 500, generator=g, dtype=torch.float64)
    d = torch.rand(7, 500, generator=g, dtype=torch.float64)
    f = w[:, :1] + w[:, 1:2] * alpha[:, :1] * x + w[:, 2:3] * alpha[:, 1:2] * d
    direct = (f - (P.slope * x + P.intercept)).pow(2).mean(-1)
    torch.testing.assert_close(squared_error(w, alpha, second_moments(x, d), P), direct)


def test_full_and_gated_start_from_the_same_weights() -> None:
    w0 = initial_weights([0, 1, 2])
    models = LinearModels(w0, temperature=1.0)
    torch.testing.assert_close(models.w["full"], models.w["gated"])
    torch.testing.assert_close(models.w["oracle"][:, :2], w0[:, :2])
    assert (models.w["oracle"][:, 2] == 0).all()
    assert w0.abs().max() <= 2**-0.5
    torch.testing.assert_close(models.alpha("gated"), torch.full((3, 2), 0.5, dtype=torch.float64))


def test_oracle_converges_to_intercept_and_slope() -> None:
    dyn = simulate(
        [0, 1, 2, 3], "expected", steps=3000, step_size=0.01, temperature=1.0, eval_points=500, batch_size=10
    )
    torch.testing.assert_close(
        dyn.final_w["oracle"][:, 0], torch.full((4,), P.intercept, dtype=torch.float64)
    )
    torch.testing.assert_close(dyn.final_w["oracle"][:, 1], torch.full((4,), P.slope, dtype=torch.float64))
    assert dyn.loss["oracle"][-1].max() < 1e-10


@pytest.mark.slow
def test_expected_mode_gate_suppresses_the_distractor() -> None:
    """After the paper's 20,000 expected steps every seed's distractor gate is below 0.5.

    (It first rises while ``w2 < 0`` helps explain the intercept, then falls: Observation 2.)
    """
    dyn = simulate(
        list(range(8)),
        "expected",
        steps=20_000,
        step_size=0.01,
        temperature=1.0,
        eval_points=100,
        batch_size=10,
    )
    assert (dyn.gates[0] == 0.5).all()
    assert (dyn.gates[-1, :, 1] < 0.5).all()
    assert (dyn.gates[-1, :, 0] > 0.5).all()  # the relevant input's gate opens


def test_sampled_step_with_a_large_batch_approaches_the_expected_step() -> None:
    w0 = initial_weights([0, 1])
    expected, sampled = LinearModels(w0, 1.0), LinearModels(w0, 1.0)
    expected.expected_step(0.5, P)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 400_000, generator=g, dtype=torch.float64)
    d = torch.rand(2, 400_000, generator=g, dtype=torch.float64)
    sampled.sampled_step(0.5, x, d, P)
    for m in ("oracle", "full", "gated"):
        torch.testing.assert_close(sampled.w[m], expected.w[m], rtol=0, atol=0.05)
    torch.testing.assert_close(sampled.mask.phi, expected.mask.phi, rtol=0, atol=0.05)
    assert not torch.equal(sampled.mask.phi, torch.zeros_like(sampled.mask.phi))


@pytest.mark.parametrize("update", ["expected", "sampled"])
def test_a_seed_is_the_same_experiment_alone_or_in_a_batch(update: str) -> None:
    kwargs = dict(update=update, steps=30, step_size=0.01, temperature=1.0, eval_points=100, batch_size=50)
    alone = simulate([7], **kwargs)
    batch = simulate([5, 7], **kwargs)
    for m in ("oracle", "full", "gated"):
        torch.testing.assert_close(alone.loss[m][:, 0], batch.loss[m][:, 1])
    torch.testing.assert_close(alone.gates[:, 0], batch.gates[:, 1])


def test_unknown_update_mode_is_rejected() -> None:
    with pytest.raises(ValueError, match="expected"):
        simulate([0], "exact", steps=1, step_size=0.01, temperature=1.0, eval_points=10, batch_size=10)
