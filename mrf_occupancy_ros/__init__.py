"""mrf_occupancy_ros: online occupancy grid maps from laser scans and known poses, denoised
by the linear filter of a Markov random field prior (Li, Barao, Rato, "Online learning
occupancy grid maps for mobile robots"), as a ROS 2 node and an offline bag replay.

Layers, each importing only those before it (docs/architecture.md):

- ``errors``: every named exception and the reason codes of refused input;
- ``core``: the mapper (kernel, grid, ray casting, sensor model, filter, filter modes, cell
  update and its compiled engine, value conversions, configuration);
- ``ingest``: messages in, time sync with poses or TF, the scan pipeline, the publish rule;
- ``files``: parameters, state files, map files (map_server's format), figures;
- ``bags`` (rosbag2 / ROS 1 reading, bag plans, replay) and ``ros`` (the node, its
  session, QoS and messages, ``mrf_replay --live``);
- ``datasets`` (CARMEN logs), ``sim`` (worlds, simulated lidar, mrf_sim), ``evaluation``
  (ground truth, metrics, held-out beams), ``bench`` (mrf_bench): tools beside the data path.

The names below are the library's public API; importing this package loads none of them
until one is used (so ``import mrf_occupancy_ros.errors`` stays cheap).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "Engine",
    "FilterConfig",
    "FilterMode",
    "KernelMode",
    "LaserScan",
    "MapperConfig",
    "OnlineMapper",
    "OutputConfig",
    "OutputMode",
    "Pose2D",
    "SensorModel",
    "exact_kernel",
    "make_kernel",
    "map_io",
    "mrf_kernel",
    "replay",
]

_HOMES = {
    "Engine": "core.modes",
    "FilterMode": "core.modes",
    "KernelMode": "core.modes",
    "OutputMode": "core.modes",
    "FilterConfig": "core.config",
    "MapperConfig": "core.config",
    "OutputConfig": "core.config",
    "OnlineMapper": "core.mapper",
    "LaserScan": "core.scan",
    "Pose2D": "core.scan",
    "SensorModel": "core.sensor_model",
    "exact_kernel": "core.kernel",
    "make_kernel": "core.kernel",
    "mrf_kernel": "core.kernel",
}
_MODULES = {"map_io": "files.map_io", "replay": "bags.replay"}


def __getattr__(name: str) -> Any:
    """The public names, imported on first use (PEP 562)."""
    if name in _HOMES:
        return getattr(importlib.import_module(f"{__name__}.{_HOMES[name]}"), name)
    if name in _MODULES:
        return importlib.import_module(f"{__name__}.{_MODULES[name]}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
