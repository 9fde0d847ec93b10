"""ament_python package: installs the ament index marker, package.xml, config, launch and
bags into share/mrf_occupancy_ros, and executables into lib/mrf_occupancy_ros."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "mrf_occupancy_ros"


def share_tree(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries installing every file below ``folder`` into share/PACKAGE/."""
    entries: dict[str, list[str]] = {}
    for path in sorted(Path(folder).rglob("*")):
        if path.is_file():
            entries.setdefault(f"share/{PACKAGE}/{path.parent.as_posix()}", []).append(path.as_posix())
    return sorted(entries.items())


setup(
    name=PACKAGE,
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
