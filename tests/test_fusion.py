"""Virtual sensors: the frontal sonar network applied to the 16 rotated windows of a ring."""

from __future__ import annotations

import numpy as np
import pytest

from b14d.fusion import VIRTUAL_BEARINGS_RAD, WINDOWS, FusionParams, OnlineFusion, sonar_windows
from drivers.geometry import dataset_to_ring_index, ring_bearings_rad


def test_window_zero_is_s1_to_s8_and_windows_rotate_counter_clockwise() -> None:
    assert list(WINDOWS[0]) == [dataset_to_ring_index(n) for n in range(1, 9)]
    bearings = np.degrees(ring_bearings_rad())
    for m in range(16):
        window_bearings = bearings[WINDOWS[m]]
        centre = np.degrees(np.angle(np.exp(1j * np.radians(window_bearings)).mean()))
        assert centre == pytest.approx(np.degrees(VIRTUAL_BEARINGS_RAD[m]), abs=1e-6)


def test_sonar_windows_scale_and_replace_missing() -> None:
    ring = np.full(16, 3.0)
    ring[0] = np.nan
    x = sonar_windows(ring)
    assert x.shape == (16, 8)
    assert x.max() <= 1.0 and x.min() >= 0.0
    assert x[0, 3] == pytest.approx(1.0)  # S4 = ring 0 missing -> the 6 m maximum
    with pytest.raises(ValueError, match="16"):
        sonar_windows(np.zeros(8))


def test_online_fusion_learns_a_range_and_predicts_it_in_every_direction() -> None:
    rng = np.random.default_rng(0)
    fusion = OnlineFusion(FusionParams(min_samples=200, n_voters=3))
    assert not fusion.ready
    d = rng.uniform(0.2, 3.0, 400)
    frontal = d[:, None] + rng.normal(0, 0.03, (400, 8))
    fusion.learn(frontal, d)
    assert fusion.ready
    ring = np.full(16, 1.5)
    pred = fusion.predict(ring)
    assert pred.shape == (16,)
    assert np.allclose(pred, 1.5, atol=0.3)
    with pytest.raises(ValueError, match="8 frontal"):
        fusion.learn(np.zeros((3, 16)), [1.0, 1.0, 1.0])


def test_predict_with_sigma_matches_predict_and_is_small_where_the_training_was_consistent() -> None:
    rng = np.random.default_rng(1)
    fusion = OnlineFusion(FusionParams(min_samples=1, n_voters=3))
    d = rng.uniform(0.3, 2.5, 500)
    fusion.learn(d[:, None] + rng.normal(0, 0.02, (500, 8)), d)
    sensors = fusion.sensors
    ring = np.full(16, 1.2)
    ring[4:9] = np.array([0.4, 2.9, 0.3, 3.0, 0.5])  # windows 1..12 see a mixture unlike any training row
    for combine in ("median", "mean", "scores"):
        sensors.model.set_params(combine=combine)
        ranges, sigma = sensors.predict_with_sigma(ring)
        assert ranges.shape == sigma.shape == (16,)
        assert np.allclose(ranges, sensors.predict(ring))
        assert np.all(sigma >= 0)
    # window 0 (the frontal S1..S8) sees only the 1.2 m wall; window 6, centred on the mixture, is less sure
    assert sigma[0] < 0.15
    assert sigma[6] > sigma[0]


def test_refine_with_sonar_takes_the_centre_sonars_inside_the_gate_and_leaves_the_rest() -> None:
    from b14d.fusion import SONAR_SIGMA_M, refine_with_sonar

    ring = np.full(16, 6.0)
    ring[WINDOWS[0, 3]] = 1.02  # virtual sensor 0: its centre sonars read 1.02 and 1.00 m
    ring[WINDOWS[0, 4]] = 1.00
    ring[WINDOWS[4, 3]] = 0.50  # virtual sensor 4: 0.5 m, far from the network's 1.5 m
    ranges = np.full(16, 1.5)
    ranges[0] = 1.10
    sigma = np.full(16, 0.2)
    r, s, accepted = refine_with_sonar(ring, ranges, sigma, 1.0)
    assert accepted[0] and not accepted[4]
    # inverse-variance combination: mostly the sonar's 1.00 m (the nearer centre sonar), spread below both
    w_net, w_sonar = 1 / 0.2**2, 1 / SONAR_SIGMA_M**2
    assert r[0] == pytest.approx((w_net * 1.10 + w_sonar * 1.00) / (w_net + w_sonar))
    assert 1.00 < r[0] < 1.01 and s[0] < SONAR_SIGMA_M
    # outside the gate (or centre sonars that heard nothing, 6 m vs 1.5 m) the network's readings stand
    assert np.array_equal(r[~accepted], ranges[~accepted]) and np.array_equal(s[~accepted], sigma[~accepted])
    assert accepted.sum() == 1
    # a wider gate takes virtual sensor 4's sonar too; gate 0 takes nothing
    assert refine_with_sonar(ring, ranges, sigma, 6.0)[2][4]
    r0, s0, a0 = refine_with_sonar(ring, ranges, sigma, 0.0)
    assert not a0.any() and np.array_equal(r0, ranges) and np.array_equal(s0, sigma)


def test_refine_with_sonar_ignores_unread_sonars_and_rejects_bad_input() -> None:
    from b14d.fusion import refine_with_sonar

    ring = np.full(16, np.nan)
    ring[WINDOWS[0, 3]] = 1.0  # the other centre sonar never read: the one that did still counts
    r, _, accepted = refine_with_sonar(ring, np.full(16, 1.0), np.full(16, 0.1), 1.0)
    # that sonar is a centre sonar of two windows (0 and its neighbour); every other window has none
    sharing = [m for m in range(16) if WINDOWS[0, 3] in WINDOWS[m, 3:5]]
    assert len(sharing) == 2 and np.array_equal(np.flatnonzero(accepted), sorted(sharing))
    assert np.isfinite(r).all()
    with pytest.raises(ValueError, match="gate_k"):
        refine_with_sonar(ring, np.ones(16), np.ones(16), -1.0)
    with pytest.raises(ValueError, match="16"):
        refine_with_sonar(ring[:8], np.ones(16), np.ones(16), 1.0)
