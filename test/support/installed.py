"""Where this environment installed the package's console scripts."""

from __future__ import annotations

import sys
from pathlib import Path

INSTALL_DIRS = (Path(sys.prefix) / "lib" / "mrf_occupancy_ros", Path(sys.prefix) / "bin")
"""<prefix>/lib/<package> (setup.cfg's script_dir, as colcon installs them) and <prefix>/bin (pip)."""


def installed_script(name: str) -> Path:
    """The first installed ``name`` in INSTALL_DIRS, or the bare name if there is none."""
    return next((folder / name for folder in INSTALL_DIRS if (folder / name).is_file()), Path(name))
