from __future__ import annotations

import numpy as np
import pytest

from b14d.cli import build_parser
from drivers import geometry


def test_cli_builds() -> None:
    parser = build_parser()
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--version"])
    assert exc.value.code == 0


def test_ring_and_dataset_order() -> None:
    bearings = np.degrees(geometry.ring_bearings_rad())
    assert bearings[0] == pytest.approx(11.25)
    assert bearings[15] == pytest.approx(-11.25)
    # S4 is 11.25 deg left, S5 11.25 deg right, S1 78.75 left, S8 78.75 right
    assert geometry.dataset_to_ring_index(4) == 0
    assert geometry.dataset_to_ring_index(5) == 15
    assert bearings[geometry.dataset_to_ring_index(1)] == pytest.approx(78.75)
    assert bearings[geometry.dataset_to_ring_index(8)] == pytest.approx(-78.75)
    ring = np.arange(16.0)
    assert np.array_equal(geometry.dataset_to_ring_order(geometry.ring_to_dataset_order(ring)), ring)
    assert geometry.ir_ring_index_to_frontal(0) == 4
    assert geometry.ir_ring_index_to_frontal(15) == 5
    assert geometry.ir_ring_index_to_frontal(8) is None
