"""ament_python package: installs the ament index marker, package.xml, config, launch and
bags into share/mrf_occupancy_ros, and executables into lib/mrf_occupancy_ros; ``install``
(what `colcon build` runs) then compiles the numba kernels into the installed tree."""

import os
import subprocess
import sys
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.install import install

PACKAGE = "mrf_occupancy_ros"
WARM_UP = "from mrf_occupancy_ros.core import compiled; compiled.warm_up()"


class InstallWithKernels(install):
    """install, then load every numba kernel once from the installed package, which writes
    numba's cache beside it (compiled.py's cache=True): the node's first start after
    `colcon build` loads them in under a second, instead of compiling them for 20 s while
    it maps with numpy. Without numba, or where compiling fails, the package is installed
    all the same and the node compiles at its first start, as before."""

    def run(self) -> None:
        super().run()
        library = os.path.abspath(self.install_lib)
        path = os.pathsep.join(filter(None, [library, os.environ.get("PYTHONPATH")]))
        result = subprocess.run(
            [sys.executable, "-c", WARM_UP], cwd=library, env={**os.environ, "PYTHONPATH": path},
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        if result.returncode != 0:
            last = (result.stderr.strip().splitlines() or ["no output"])[-1]
            print(f"{PACKAGE}: numba kernels not compiled at install ({last}): the node compiles them")


def share_tree(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries installing every file below ``folder`` into share/PACKAGE/."""
    entries: dict[str, list[str]] = {}
    for path in sorted(Path(folder).rglob("*")):
        if path.is_file():
            entries.setdefault(f"share/{PACKAGE}/{path.parent.as_posix()}", []).append(path.as_posix())
    return sorted(entries.items())


setup(
    name=PACKAGE,
    cmdclass={"install": InstallWithKernels},
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *share_tree("config"),
        *share_tree("launch"),
        *share_tree("bags"),
    ],
    install_requires=[
        *("setuptools", "numpy", "scipy", "numba", "pyyaml", "rosbags", "mcap"),
        *("dask", "distributed"),  # mrf_replay --jobs / --scheduler (cluster.py)
        *("matplotlib", "tqdm"),  # the tools' figures and progress bars (never the node's)
    ],
    # the live view (foxglove_port, mrf_replay --foxglove) and mrf_bench's client of it
    extras_require={"foxglove": ["foxglove-sdk", "websockets"]},
    zip_safe=True,
    maintainer="mrf_occupancy_ros maintainers",
    maintainer_email="maintainers@mrf-occupancy-ros.invalid",
    description="Online occupancy grid mapping with an MRF linear filter",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "mrf_mapper = mrf_occupancy_ros.ros.main:main",
            "mrf_replay = mrf_occupancy_ros.bags.replay:main",
            "mrf_sim = mrf_occupancy_ros.sim.cli:main",
            "mrf_import_carmen = mrf_occupancy_ros.datasets.carmen_import:main",
            "mrf_bench = mrf_occupancy_ros.bench.main:main",
        ],
    },
)
