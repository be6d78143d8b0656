"""The networks' two CPU fast paths give the library's numbers: the critic head's backward
(:class:`~absmask_rl.modules.networks.ScalarHeadLinear`) and the tanh-Gaussian built without
TorchRL's per-call reads of its bounds (:class:`~absmask_rl.modules.networks.SeedTanhNormal`)."""

from __future__ import annotations

import functools

import pytest
import torch

from absmask_rl.modules.networks import SeedTanhNormal, linear


@pytest.mark.parametrize(("networks", "rows", "features"), [(2, 32, 32), (2, 256, 256), (16, 64, 63)])
def test_the_scalar_head_gives_autograds_outputs_and_gradients(networks, rows, features):
    torch.manual_seed(networks * rows)
    x = torch.randn(networks, rows, features, requires_grad=True)
    w = torch.randn(networks, features, 1, requires_grad=True)
    b = torch.randn(networks, 1, 1, requires_grad=True)
    upstream = torch.randn(networks, rows, 1)
    ours = linear(x, w, b)
    assert type(ours.grad_fn).__name__ == "ScalarHeadLinearBackward"  # the fast path is taken
    ours.backward(upstream)
    got = [t.grad.clone() for t in (x, w, b)]
    for t in (x, w, b):
        t.grad = None
    theirs = torch.baddbmm(b, x, w)
    theirs.backward(upstream)
    assert torch.equal(ours, theirs)
    assert torch.equal(got[0], x.grad) and torch.equal(got[2], b.grad)  # elementwise: the same bits
    torch.testing.assert_close(got[1], w.grad, rtol=1e-6, atol=1e-6)  # one product per network


def test_the_head_of_a_single_network_and_a_wider_layer_keep_baddbmm():
    x = torch.randn(1, 8, 4, requires_grad=True)
    assert type(linear(x, torch.randn(1, 4, 1), torch.randn(1, 1, 1)).grad_fn).__name__ == "BaddbmmBackward0"
    x = torch.randn(2, 8, 4, requires_grad=True)
    assert type(linear(x, torch.randn(2, 4, 3), torch.randn(2, 1, 3)).grad_fn).__name__ == "BaddbmmBackward0"


def counted_reads(fn):
    """``fn()`` and the number of ``bool()`` reads of a tensor it made."""
    calls = []
    original = torch.Tensor.__bool__

    @functools.wraps(original)
    def counting(self):
        calls.append(1)
        return original(self)

    torch.Tensor.__bool__ = counting
    try:
        return fn(), len(calls)
    finally:
        torch.Tensor.__bool__ = original


def test_a_unit_bounds_tanh_normal_is_torchrls_without_reading_its_bounds():
    torch.manual_seed(0)
    loc = torch.randn(3, 5, 6, requires_grad=True)
    scale = torch.rand(3, 5, 6) + 0.1
    noise = torch.randn(3, 5, 6)
    low, high = -torch.ones(6), torch.ones(6)
    ours, reads = counted_reads(lambda: SeedTanhNormal(loc, scale, noise, low, high, unit_bounds=True))
    theirs, their_reads = counted_reads(lambda: SeedTanhNormal(loc, scale, noise, low, high))
    assert reads == 0 and their_reads > 0  # TorchRL's constructor reads the bounds back each time
    action = ours.rsample()
    assert torch.equal(action, theirs.rsample())
    assert torch.equal(ours.log_prob(action), theirs.log_prob(action))
    assert torch.equal(ours.deterministic_sample, theirs.deterministic_sample)
    (g_ours,) = torch.autograd.grad(ours.log_prob(ours.rsample()).sum(), loc)
    (g_theirs,) = torch.autograd.grad(theirs.log_prob(theirs.rsample()).sum(), loc)
    assert torch.equal(g_ours, g_theirs)


def test_other_bounds_go_through_torchrls_constructor():
    loc, scale, noise = torch.zeros(2, 3), torch.ones(2, 3), torch.randn(2, 3)
    dist = SeedTanhNormal(loc, scale, noise, -2 * torch.ones(3), 3 * torch.ones(3))
    sample = dist.rsample()
    assert bool((sample > -2).all() and (sample < 3).all())
    assert torch.allclose(dist.deterministic_sample, torch.full((2, 3), 0.5))  # tanh(0) mapped to the middle
