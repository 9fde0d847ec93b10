"""The mapper, knowing nothing of ROS: numpy arrays in, numpy arrays out.

kernel (v_n), grid (a growing window of layers), raycast, scan and sensor_model (eq. 5:
the cells a scan observes and their log-odds update), filtering (F = v_n (*) L), filter_modes
and filter_edge (what the published map shows), cell_update (the one writer of the layers)
with compiled (its numba engine) and engine (loading it), conversions (log-odds to
OccupancyGrid values), modes and config (what shapes the maps), mapper (OnlineMapper).
"""
