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
