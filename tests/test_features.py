"""a_t and the analytic labels, with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from frtools import constants as C
from frtools.features import (
    closing_rates,
    context_features,
    encounter_label,
    time_to_contact,
    trigger_label,
)


def test_context_of_a_wall_closing_at_one_metre_per_second() -> None:
    history = np.stack([np.full(C.J, 3.0 - 0.05 * i) for i in range(C.HISTORY)])
    a = context_features(history, vx=0.5, vy=-4.0, yaw=np.pi / 2)
    # R_t = 2.8 m closing at 1 m/s: tau_min = 2.8 s; vy clipped to -3.
    np.testing.assert_allclose(a, [0.5, -3.0, 1.0, 0.0, 2.8 / 10.5, 1.0], atol=1e-6)
    assert a.dtype == np.float32


def test_rays_that_open_or_hold_are_not_closing() -> None:
    prev = np.array([2.0, 2.0, 2.0])
    cur = np.array([2.5, 2.0, 1.0])
    rates = closing_rates(prev, cur)
    np.testing.assert_allclose(rates, [0.0, 0.0, 6.0])  # 20 m/s clipped to 6
    np.testing.assert_allclose(time_to_contact(cur, rates), [10.5, 10.5, 1.0 / 6.0])


def test_context_is_vectorised_over_a_batch() -> None:
    rng = np.random.default_rng(0)
    hist = rng.uniform(0.5, 6.0, size=(4, 3, C.HISTORY, C.J))
    batched = context_features(hist, vx=np.zeros((4, 3)), vy=0.0, yaw=0.0)
    single = context_features(hist[2, 1], vx=0.0, vy=0.0, yaw=0.0)
    assert batched.shape == (4, 3, C.CONTEXT_DIM)
    np.testing.assert_array_equal(batched[2, 1], single)


@pytest.mark.parametrize(("value", "encounter"), [(1.65, False), (1.6499, True)])
def test_encounter_threshold(value: float, encounter: bool) -> None:
    future = np.full((C.K, C.J), 6.0)
    future[7, 3] = value
    assert bool(encounter_label(future)) is encounter


@pytest.mark.parametrize(
    ("bearing", "value", "trigger"),
    [(45, 0.8, False), (45, 0.7999, True), (3, 0.7, False), (3, 0.538, True), (3, 0.5381, False)],
)
def test_trigger_center_and_overall_thresholds(bearing: int, value: float, trigger: bool) -> None:
    future = np.full((C.K, C.J), 6.0)
    future[4, bearing] = value
    assert bool(trigger_label(future)) is trigger
