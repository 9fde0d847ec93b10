"""A simulator for tests and bundled bags: worlds, changes (worlds that change, people),
lidar (ray casting against a world) and cli (mrf_sim, which writes a bag).
"""
