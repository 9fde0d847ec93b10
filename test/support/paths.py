"""Where the tests find the repository and the shared third-party data.

The shared data (real logs, robot bags, the C reference) is ``../shared`` beside the
repository, or the folder ``MRF_SHARED_DIR`` names: ``MRF_SHARED_DIR=/nonexistent make test``
runs the suite as a fresh clone without it would (its tests skip).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

TEST = Path(__file__).resolve().parents[1]
"""test/: unit, component, docs and support."""
REPO = TEST.parent
PACKAGE = REPO / "mrf_occupancy_ros"
BAGS = REPO / "bags"
CORRIDOR = BAGS / "corridor"
"""The bundled corridor bag (rosbag2, mcap)."""
CORRIDOR_PARAMS = BAGS / "corridor_params.yaml"
CONFIG = REPO / "config"
DOCS = REPO / "docs"
LAUNCH_FILE = REPO / "launch" / "mrf_mapper.launch.py"

SHARED = Path(os.environ.get("MRF_SHARED_DIR") or REPO.parent / "shared")
DATASETS = SHARED / "datasets"
"""The CARMEN logs: <name>/<name>.log.gz."""
ROSBAGS = SHARED / "rosbags"
CREF = SHARED / "cref"


def needs(path: Path) -> pytest.MarkDecorator:
    """Skip unless ``path`` (third-party data under SHARED) exists."""
    return pytest.mark.skipif(not path.exists(), reason=f"{path} is not here (third-party data)")
