"""The paired bootstrap on a known difference, and lead times on hand-made sequences."""

from __future__ import annotations

import numpy as np
import pytest

from frtools.evaluate.bootstrap import paired_bootstrap
from frtools.evaluate.lead_time import lead_times


def _known_differences() -> tuple[np.ndarray, np.ndarray]:
    """60 scenes, 20 per stratum; per-stratum differences with known means and spreads."""
    base = np.linspace(-1.0, 1.0, 20)
    base /= base.std()  # mean 0, population sd 1, many distinct values
    d = np.concatenate([0.2 + 0.1 * base, 0.3 + 0.2 * base, 0.1 + 0.3 * base])
    strata = np.repeat(["static", "dynamic", "high_dynamic"], 20)
    return d, strata


def test_interval_contains_the_difference_with_the_expected_width() -> None:
    d, strata = _known_differences()
    result = paired_bootstrap(d, strata, draws=50_000, seed_parts=(7,))
    overall = result.overall
    assert overall.estimate[0] == pytest.approx(0.2)  # the pooled mean
    assert overall.lo[0] < 0.2 < overall.hi[0]
    # Stratified resampling: var = sum_s (n_s / N)^2 * sd_s^2 / n_s (plug-in sd).
    sd = np.sqrt(sum((1 / 3) ** 2 * s**2 / 20 for s in (0.1, 0.2, 0.3)))
    assert overall.hi[0] - overall.lo[0] == pytest.approx(2 * 1.959964 * sd, rel=0.03)
    static = result.strata["static"]
    assert static.estimate[0] == pytest.approx(0.2)
    assert static.hi[0] - static.lo[0] == pytest.approx(2 * 1.959964 * 0.1 / np.sqrt(20),
                                                         rel=0.05)


def test_bootstrap_is_seeded_and_nan_aware() -> None:
    d, strata = _known_differences()
    two = np.stack([d, np.where(np.arange(60) % 3 == 0, np.nan, d)], axis=1)
    a = paired_bootstrap(two, strata, draws=3000, seed_parts=(1, "m", "ref"))
    b = paired_bootstrap(two, strata, draws=3000, seed_parts=(1, "m", "ref"))
    c = paired_bootstrap(two, strata, draws=3000, seed_parts=(2, "m", "ref"))
    np.testing.assert_array_equal(a.overall.lo, b.overall.lo)
    assert a.overall.lo[0] != c.overall.lo[0]
    assert np.isfinite(a.overall.lo[1])
    assert a.overall.lo[1] < a.overall.estimate[1]
    assert a.overall.estimate[1] == pytest.approx(np.nanmean(two[:, 1]))


def test_constant_difference_has_a_zero_width_interval() -> None:
    strata = np.repeat(["static", "dynamic"], 5)
    r = paired_bootstrap(np.full(10, -25.0), strata, draws=500)
    assert (r.overall.lo[0], r.overall.estimate[0], r.overall.hi[0]) == (-25.0, -25.0, -25.0)


def test_lead_time_on_a_hand_made_sequence() -> None:
    flag = np.zeros(100, dtype=bool)
    actual = np.zeros(100, dtype=bool)
    flag[10:16] = True
    actual[14:20] = True  # warned 4 ticks (0.20 s) ahead
    flag[40:42] = True  # nothing follows within 1 s: a false alarm
    actual[70:72] = True  # never flagged: missed
    flag[80:85] = True
    actual[99] = True  # flag run began 19 ticks before, ended 15 before: 0.95 s lead
    r = lead_times(flag, actual, max_lead_s=1.0)
    np.testing.assert_allclose(r.lead_s, [0.20, np.nan, 0.95])
    assert (r.events, r.detected, r.false_alarms) == (3, 2, 1)
    assert r.duration_s == pytest.approx(5.0)
    assert r.false_alarms_per_min == pytest.approx(12.0)
    assert r.mean_lead_s == pytest.approx(0.575)


def test_lead_time_is_capped_at_the_window_and_handles_a_true_start() -> None:
    flag = np.ones(60, dtype=bool)
    actual = np.zeros(60, dtype=bool)
    actual[50] = True
    r = lead_times(flag, actual, max_lead_s=1.0)
    np.testing.assert_allclose(r.lead_s, [1.0])
    assert r.false_alarms == 0
    r0 = lead_times(np.ones(5, bool), np.ones(5, bool))
    np.testing.assert_allclose(r0.lead_s, [0.0])
    with pytest.raises(ValueError, match="equal 1-D"):
        lead_times(np.ones(3, bool), np.ones(4, bool))
