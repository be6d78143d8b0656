"""Statistics over seeds: the 95 % band, the paired t-test table and threshold crossings."""

from __future__ import annotations

import numpy as np
from scipy import stats

from absmask_rl.studies.common import first_step_at_or_below, mean_ci, paired_test


def test_mean_ci_is_the_student_t_interval() -> None:
    x = np.array([[1.0, 10.0], [2.0, 12.0], [4.0, 11.0], [5.0, 15.0]])
    band = mean_ci(x, axis=0)
    half = stats.t.ppf(0.975, 3) * x.std(axis=0, ddof=1) / 2
    np.testing.assert_allclose(band.mean, [3.0, 12.0])
    np.testing.assert_allclose(band.high - band.mean, half)
    np.testing.assert_allclose(band.mean - band.low, half)
    assert np.isnan(mean_ci(x[:1]).low).all()


def test_paired_test_table_shape_and_sign_convention() -> None:
    rng = np.random.default_rng(0)
    n_seeds, n_states = 20, 20
    full = rng.uniform(1, 2, size=(n_seeds, n_states, 2))
    mask = full + rng.normal(0, 0.01, size=full.shape)
    mask[:, :5, 0] -= 0.5  # mask clearly better in 5 states of action 0
    mask[:, 5:8, 1] += 0.5  # and clearly worse in 3 states of action 1
    test = paired_test(mask, full, alpha=0.05)
    for table in (
        test.statistic,
        test.p_value,
        test.significant,
        test.a_lower,
        test.a_higher,
        test.mean_difference,
    ):
        assert table.shape == (n_states, 2)
    assert test.a_lower[:5, 0].all() and (test.statistic[:5, 0] < 0).all()
    assert test.a_higher[5:8, 1].all() and (test.statistic[5:8, 1] > 0).all()
    assert not (test.a_lower & test.a_higher).any()
    np.testing.assert_allclose(test.p_value[3, 0], stats.ttest_rel(mask[:, 3, 0], full[:, 3, 0]).pvalue)


def test_paired_test_of_identical_samples_is_never_significant() -> None:
    x = np.ones((5, 3, 2))
    test = paired_test(x, x.copy())
    assert not test.significant.any()


def test_first_step_at_or_below() -> None:
    curve = np.array([5.0, 1.0, 0.01, 0.02, 0.001])
    assert first_step_at_or_below(curve, 0.01) == 2
    assert first_step_at_or_below(curve, 0.001) == 4
    assert first_step_at_or_below(curve, 1e-6) is None
