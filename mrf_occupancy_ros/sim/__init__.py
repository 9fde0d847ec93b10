"""A simulator for tests and bundled bags: worlds, lidar (ray casting against a world) and
cli (mrf_sim, which writes a bag).
"""
