"""Range helpers: square-law bins, sonar scaling, the IR tangent correction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from b14d.artmap import DEFAULT_TANGENT_C_M, DistanceBins, scale_sonar, tangent_correction


def test_bin_edges_and_centres() -> None:
    bins = DistanceBins()
    assert bins.n_bins == 20 and bins.d_max_m == 3.25
    np.testing.assert_allclose(bins.edges_m, 3.25 * (np.arange(21) / 20) ** 2)
    assert bins.edges_m[1] == pytest.approx(0.008125)
    widths = np.diff(bins.edges_m)
    assert np.all(np.diff(widths) > 0)  # widths grow (like √d)
    np.testing.assert_allclose(bins.centres_m, (bins.edges_m[:-1] + bins.edges_m[1:]) / 2)
    small = DistanceBins(d_max_m=2.0, n_bins=4)
    np.testing.assert_allclose(small.edges_m, [0, 0.125, 0.5, 1.125, 2.0])


def test_bin_index() -> None:
    bins = DistanceBins(d_max_m=2.0, n_bins=4)
    np.testing.assert_array_equal(bins.bin_index([0.0, 0.1, 0.125, 0.49, 0.5, 1.9, 2.0, 7.0]), [0, 0, 1, 1, 2, 3, 3, 3])
    assert bins.bin_index(0.3).shape == ()
    with pytest.raises(ValueError, match="NaN"):
        bins.bin_index([np.nan])
    with pytest.raises(ValueError, match=">= 0"):
        bins.bin_index([-0.1])
    with pytest.raises(ValueError, match="n_bins"):
        DistanceBins(n_bins=0)
    with pytest.raises(ValueError, match="d_max_m"):
        DistanceBins(d_max_m=-1.0)


def test_scale_sonar() -> None:
    np.testing.assert_allclose(scale_sonar([0.0, 3.0, 6.0, 9.0, np.inf]), [0.0, 0.5, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(scale_sonar([2.0], max_m=4.0), [0.5])
    with pytest.raises(ValueError, match="NaN"):
        scale_sonar([np.nan])
    with pytest.raises(ValueError, match=">= 0"):
        scale_sonar([-1.0])


def test_tangent_correction() -> None:
    c = 0.2
    out = tangent_correction([1.0] * 8, np.arange(1, 9), c)
    expected = [1.0 + c * math.tan(math.radians(78.75 - 22.5 * k)) * (1 if k < 4 else -1) for k in range(8)]
    np.testing.assert_allclose(out, expected)
    assert out[0] == pytest.approx(out[7]) and out[3] == pytest.approx(out[4])  # symmetric
    assert out[3] == pytest.approx(1.0 + 0.2 * math.tan(math.radians(11.25)))
    np.testing.assert_allclose(tangent_correction(1.0, 1), 1.0 + DEFAULT_TANGENT_C_M * math.tan(math.radians(78.75)))
    np.testing.assert_allclose(tangent_correction([0.5], [4.0], 0.0), [0.5])
    with pytest.raises(ValueError, match=r"1\.\.8"):
        tangent_correction([1.0], [9])
    with pytest.raises(ValueError, match="whole"):
        tangent_correction([1.0], [2.5])
