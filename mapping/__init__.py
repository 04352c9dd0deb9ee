"""Occupancy grids, sensor models and map exports. Depends only on numpy and numba.

* :class:`OccupancyGrid` — the grid and its ``integrate(pose, ranges_m, bearings_rad, ring_radius_m)``
  (:mod:`mapping.grid`);
* :class:`GaussianSensorModel` (paper 000 section 4.1, the default) and :class:`LogOddsSensorModel`
  (OctoMap-style) (:mod:`mapping.sensor_models`; the numba kernels are in :mod:`mapping.kernels`, the
  approximations they evaluate in :mod:`mapping.approx`);
* map files: :func:`save_map` / :func:`read_map_yaml` (ROS map_server PGM + YAML) and :func:`write_png`
  (the paper's gray scale) (:mod:`mapping.export`);
* :func:`correct_drift` / :class:`DriftCorrector` — the paper's constant-curvature odometry correction
  (:mod:`mapping.drift`);
* :func:`map_quality` — cell accuracy and wall coverage against ground truth (:mod:`mapping.quality`).
"""

from mapping.drift import DriftCorrector, correct_drift
from mapping.export import MapFile, MapFileError, encode_png, read_map_yaml, render_map, save_map, write_png
from mapping.grid import OccupancyGrid
from mapping.quality import MapQuality, map_quality, rasterize_truth, reachable_free_space, score_cells
from mapping.sensor_models import GaussianSensorModel, LogOddsSensorModel, SensorModel

__all__ = [
    "DriftCorrector",
    "GaussianSensorModel",
    "LogOddsSensorModel",
    "MapFile",
    "MapFileError",
    "MapQuality",
    "OccupancyGrid",
    "SensorModel",
    "correct_drift",
    "encode_png",
    "map_quality",
    "rasterize_truth",
    "reachable_free_space",
    "read_map_yaml",
    "render_map",
    "save_map",
    "score_cells",
    "write_png",
]
