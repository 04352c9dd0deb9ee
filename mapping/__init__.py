"""Occupancy grids, sensor models and map exports. Depends only on numpy and numba."""
