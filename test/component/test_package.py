"""The workspace (this package and interfaces/) builds with colcon into a proper ROS
install, package.xml declares what the code imports, and the installed node runs.

`ros2 run mrf_occupancy_ros mrf_mapper` executes <prefix>/lib/mrf_occupancy_ros/mrf_mapper,
so that is the file started here (the ros2 CLI itself is not available as a wheel).
"""

from __future__ import annotations

import ast
import configparser
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from support.dds import dds_environment, next_domain_id, ros_context
from support.paths import REPO, TEST

pytestmark = pytest.mark.xdist_group("colcon_workspace")
"""One xdist worker runs this module: the workspace fixture (a 20 s colcon build) once."""

PACKAGE = "mrf_occupancy_ros"
ROSDEP_KEYS = {
    "ament_index_python": "ament_index_python",
    "apsw": "python3-rosbags-pip",  # rosbags' sqlite3 engine, installed with rosbags (bags/reader's errors)
    "backports": "python3-rosbags-pip",  # backports.zstd: rosbags' zstd before Python 3.14, likewise
    "builtin_interfaces": "builtin_interfaces",
    "compression": "python3-rosbags-pip",  # compression.zstd: the standard library's from Python 3.14
    "dask": None,  # no rosdep key in ros/rosdistro (nor a -pip one): named in a package.xml comment
    "diagnostic_msgs": "diagnostic_msgs",
    "distributed": None,  # likewise (Dask distributed)
    "geometry_msgs": "geometry_msgs",
    "hypothesis": "python3-hypothesis",
    "launch": "launch",
    "launch_ros": "launch_ros",
    "llvmlite": "python3-numba",  # numba's compiler; no key of its own
    "matplotlib": "python3-matplotlib",  # the tools' figures
    "mcap": None,  # no rosdep key in ros/rosdistro: named in a package.xml comment instead
    "mpl_toolkits": "python3-matplotlib",  # matplotlib's own (the figures' scale bar)
    "nav_msgs": "nav_msgs",
    "numba": "python3-numba",
    "numpy": "python3-numpy",
    "octomap": None,  # octomap-python, the benchmark's peer only: named in a package.xml comment
    "PIL": "python3-pil",  # the tests read the figures' pixels (Pillow, matplotlib's own)
    "pytest": "python3-pytest",
    "rcl_interfaces": "rcl_interfaces",
    "rclpy": "rclpy",
    "rosbags": "python3-rosbags-pip",
    "scipy": "python3-scipy",
    "sensor_msgs": "sensor_msgs",
    "std_msgs": "std_msgs",
    "std_srvs": "std_srvs",
    "tf2_msgs": "tf2_msgs",
    "tqdm": "python3-tqdm",  # the tools' progress bars
    "websockets": "python3-websockets",  # mrf_bench's Foxglove client (item 4) and the tests'
    "yaml": "python3-yaml",
}
"""The rosdep key (ros/rosdistro: a Jazzy package or rosdep/python.yaml) of each
third-party module the code imports."""


def console_scripts() -> list[str]:
    """Executable names declared in setup.py."""
    text = (REPO / "setup.py").read_text()
    return re.findall(r'"(\w+) = mrf_occupancy_ros\.[\w.]+:main"', text)


def third_party_imports() -> dict[str, set[str]]:
    """Top-level modules imported anywhere in the package, launch files and tests that are
    neither the standard library nor ours, each with the folders that import it."""
    local = {PACKAGE, "tools", "support"} | {path.stem for path in TEST.rglob("*.py")}
    found: dict[str, set[str]] = {}
    for folder in (PACKAGE, "launch", "test"):
        for path in (REPO / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for top in {name.split(".")[0] for name in names}:
                    if top not in sys.stdlib_module_names and top not in local:
                        found.setdefault(top, set()).add(folder)
    return found


def declared(*tags: str) -> set[str]:
    """The keys of package.xml's dependency elements ``tags``."""
    root = ET.parse(REPO / "package.xml").getroot()
    return {element.text.strip() for tag in tags for element in root.iter(tag) if element.text}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory, pytestconfig: pytest.Config) -> Path:
    """The README's workspace build, in a shell with nothing of ROS set up but the venv's
    setup.bash: this package and interfaces/tf2_msgs, built and installed into a temporary
    install base emptied first. colcon must not warn (its AMENT_PREFIX_PATH check included).
    The workspace's build/ and install/ live in pytest's cache folder (a temporary one
    without it), and tf2_msgs' CMake build is kept between runs as a workspace keeps it:
    the first build compiles tf2_msgs (25 s), a later one is incremental (5 s; CMake
    installs into the prefix it was configured with, so the install base keeps its path).
    This package is built anew each time (setuptools' build/lib keeps deleted modules). A
    fresh clone (CI) builds everything from nothing."""
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    assert colcon, "colcon is installed by the set-up"
    work = tmp_path_factory.mktemp("colcon")
    cache = getattr(pytestconfig, "cache", None)  # none with -p no:cacheprovider
    bases = cache.mkdir("colcon_workspace") if cache is not None else work
    for stale in (bases / "install", bases / "build" / PACKAGE):
        shutil.rmtree(stale, ignore_errors=True)
    command = (
        f'source "{sys.prefix}/setup.bash" && "{colcon}" --log-base "{work}/log" build'
        f' --base-paths . interfaces --build-base "{bases}/build" --install-base "{bases}/install"'
    )
    env = {name: value for name, value in os.environ.items() if not name.startswith(("AMENT_", "COLCON_"))}
    for name in ("CMAKE_PREFIX_PATH", "PYTHONPATH", "LD_LIBRARY_PATH", "VIRTUAL_ENV"):
        env.pop(name, None)
    result = subprocess.run(
        ["bash", "-c", command], cwd=REPO, env=env, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    warnings = [line for line in result.stderr.splitlines() if "WARNING" in line]
    assert not warnings, warnings
    return bases / "install"


@pytest.fixture(scope="module")
def install(workspace: Path) -> Path:
    return workspace / PACKAGE


def test_setup_cfg_puts_scripts_where_ros2_run_looks() -> None:
    config = configparser.ConfigParser()
    config.read(REPO / "setup.cfg")
    assert config["develop"]["script_dir"] == "$base/lib/mrf_occupancy_ros"
    assert config["install"]["install_scripts"] == "$base/lib/mrf_occupancy_ros"


def test_every_executable_is_installed(install: Path) -> None:
    scripts = console_scripts()
    assert {"mrf_mapper", "mrf_replay", "mrf_sim"} <= set(scripts)
    for name in scripts:
        executable = install / "lib" / PACKAGE / name
        assert executable.is_file(), name
        assert os.access(executable, os.X_OK), name


KERNEL_CACHE_PROBE = """
import numba
from mrf_occupancy_ros.core import compiled
compiled.warm_up()
kernels = [f for f in vars(compiled).values() if isinstance(f, numba.core.registry.CPUDispatcher)]
print(compiled.__file__)
print(sum(len(f.stats.cache_misses) for f in kernels), sum(sum(f.stats.cache_hits.values()) for f in kernels))
"""


def test_the_install_holds_the_compiled_kernels(install: Path) -> None:
    """`colcon build` compiled the numba kernels into the installed tree (setup.py's
    install): a fresh process of the install loads every kernel from numba's cache there
    and compiles none, so the node maps compiled from its first scan."""
    site = next((install / "lib").glob("python3*/site-packages"))
    assert list((site / PACKAGE / "core" / "__pycache__").glob("compiled.*.nbi")), "no numba cache installed"
    env = {**os.environ, "PYTHONPATH": str(site)}
    result = subprocess.run(
        [sys.executable, "-c", KERNEL_CACHE_PROBE], env=env, cwd=site, capture_output=True, text=True,
        timeout=120, check=True,
    )  # fmt: skip
    source, counts = result.stdout.split("\n")[:2]
    misses, hits = map(int, counts.split())
    assert Path(source).is_relative_to(site)  # the installed module, not the source tree's
    assert (misses, hits > 0) == (0, True), result.stdout


def test_ament_index_marker_package_xml_and_share_files(install: Path) -> None:
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    share = install / "share" / PACKAGE
    assert (share / "package.xml").read_text() == (REPO / "package.xml").read_text()
    for folder in ("config", "launch", "bags"):

        def files(root: Path, folder: str = folder) -> list[str]:
            return sorted(p.relative_to(root).as_posix() for p in (root / folder).rglob("*") if p.is_file())

        assert files(share) == files(REPO), folder
    assert (share / "config" / "mrf_mapper.yaml").is_file()


def test_package_xml_declares_the_runtime_dependencies() -> None:
    text = (REPO / "package.xml").read_text()
    assert '<package format="3">' in text
    assert "<build_type>ament_python</build_type>" in text
    assert declared("exec_depend", "depend") >= {
        "rclpy",
        "sensor_msgs",
        "nav_msgs",
        "geometry_msgs",
        "std_msgs",
        "std_srvs",
        "diagnostic_msgs",
        "rcl_interfaces",
        "builtin_interfaces",
        "tf2_msgs",
        "launch",
        "launch_ros",
        "ament_index_python",
        "python3-numpy",
        "python3-scipy",
        "python3-numba",
        "python3-yaml",
        "python3-rosbags-pip",
    }
    assert declared("test_depend") >= {"python3-pytest", "python3-hypothesis"}


def test_package_xml_declares_every_imported_third_party_module() -> None:
    """A module the package or the launch files import is an exec_depend; one only the
    tests import may be a test_depend. A module with no rosdep key is named in package.xml."""
    text = (REPO / "package.xml").read_text()
    imports = third_party_imports()
    assert {"numpy", "rclpy", "launch_ros", "pytest"} <= set(imports)
    unmapped = sorted(set(imports) - set(ROSDEP_KEYS))
    assert not unmapped, f"add these modules' rosdep keys to ROSDEP_KEYS and package.xml: {unmapped}"
    for module, folders in sorted(imports.items()):
        key = ROSDEP_KEYS[module]
        if key is None:
            assert module in text, module
            continue
        allowed = declared("exec_depend", "depend")
        if folders == {"test"}:
            allowed |= declared("test_depend")
        assert key in allowed, f"{module} (imported in {sorted(folders)}) needs {key} in package.xml"


def test_the_workspace_setup_bash_finds_tf2_msgs_and_the_mapper(workspace: Path) -> None:
    """With nothing but `source install/setup.bash`, a fresh Python imports the workspace's
    tf2_msgs and finds mrf_mapper where `ros2 run` looks (the package's prefix, lib/PACKAGE)."""
    assert (workspace / "setup.bash").is_file()
    assert (workspace / "tf2_msgs" / "share" / "tf2_msgs" / "msg" / "TFMessage.msg").is_file()
    probe = (
        "import json, os\n"
        "import tf2_msgs\n"
        "from ament_index_python.packages import get_package_prefix\n"
        "from tf2_msgs.msg import TFMessage\n"
        "TFMessage.__class__.__import_type_support__()\n"
        "prefix = get_package_prefix('mrf_occupancy_ros')\n"
        "mapper = os.path.join(prefix, 'lib', 'mrf_occupancy_ros', 'mrf_mapper')\n"
        "print(json.dumps([os.path.realpath(tf2_msgs.__file__), mapper]))\n"
    )
    env = {"HOME": os.environ.get("HOME", "/"), "PATH": "/usr/bin:/bin"}
    result = subprocess.run(
        ["bash", "-c", f'source "{workspace}/setup.bash" && exec "{sys.executable}" -c "$0"', probe],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    module, mapper = json.loads(result.stdout)
    assert Path(module).is_relative_to(os.path.realpath(workspace / "tf2_msgs")), module
    assert Path(mapper) == workspace / PACKAGE / "lib" / PACKAGE / "mrf_mapper"
    assert os.access(mapper, os.X_OK)


def test_installed_mapper_comes_up_and_stops_cleanly(install: Path) -> None:
    """Start <install>/lib/mrf_occupancy_ros/mrf_mapper with the installed params file and
    see its node appear on the ROS graph, then SIGTERM it: exit code 0."""
    import rclpy

    domain_id = next_domain_id()
    site = next((install / "lib").glob("python3*/site-packages"))
    env = dds_environment(domain_id)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(install), sys.prefix])
    params = install / "share" / PACKAGE / "config" / "mrf_mapper.yaml"
    process = subprocess.Popen(
        [str(install / "lib" / PACKAGE / "mrf_mapper"), "--ros-args", "--params-file", str(params)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        with ros_context(domain_id) as context:
            probe = rclpy.create_node("package_probe", context=context)
            deadline = time.monotonic() + 60.0
            services: dict[str, list[str]] = {}
            while time.monotonic() < deadline and not (
                "/mrf_mapper/save_map" in services and "mrf_mapper" in probe.get_node_names()
            ):  # a service may be discovered before its node's name
                assert process.poll() is None, process.communicate()[0]
                time.sleep(0.2)
                services = dict(probe.get_service_names_and_types())
            assert "mrf_mapper" in probe.get_node_names()
            assert services.get("/mrf_mapper/save_map") == ["std_srvs/srv/Trigger"]
            probe.destroy_node()
    finally:
        process.send_signal(signal.SIGTERM)
        output = process.communicate(timeout=20)[0]
    assert process.returncode == 0, output
    assert "Traceback" not in output
