"""The package builds with colcon into a proper ROS install, and the installed node runs.

`ros2 run mrf_occupancy_ros mrf_mapper` executes <prefix>/lib/mrf_occupancy_ros/mrf_mapper,
so that is the file started here (the ros2 CLI itself is not available as a wheel).
"""

from __future__ import annotations

import configparser
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "mrf_occupancy_ros"
DOMAIN_ID = "91"


def console_scripts() -> list[str]:
    """Executable names declared in setup.py."""
    text = (REPO / "setup.py").read_text()
    return re.findall(r'"(\w+) = mrf_occupancy_ros\.\w+:main"', text)


@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    assert colcon, "colcon is installed by the set-up"
    work = tmp_path_factory.mktemp("colcon")
    result = subprocess.run(
        [
            colcon,
            "--log-base",
            str(work / "log"),
            "build",
            "--base-paths",
            str(REPO),
            "--build-base",
            str(work / "build"),
            "--install-base",
            str(work / "install"),
        ],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return work / "install" / PACKAGE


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
    for dependency in (
        "rclpy",
        "sensor_msgs",
        "nav_msgs",
        "geometry_msgs",
        "std_msgs",
        "std_srvs",
        "diagnostic_msgs",
        "python3-numpy",
        "python3-scipy",
    ):
        assert f"<exec_depend>{dependency}</exec_depend>" in text
    assert "<test_depend>python3-pytest</test_depend>" in text


def test_installed_mapper_comes_up_and_stops_cleanly(install: Path) -> None:
    """Start <install>/lib/mrf_occupancy_ros/mrf_mapper with the installed params file and
    see its node appear on the ROS graph, then SIGTERM it: exit code 0."""
    import rclpy
    from rclpy.context import Context

    site = next((install / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(install), env.get("AMENT_PREFIX_PATH", sys.prefix)])
    params = install / "share" / PACKAGE / "config" / "mrf_mapper.yaml"
    process = subprocess.Popen(
        [str(install / "lib" / PACKAGE / "mrf_mapper"), "--ros-args", "--params-file", str(params)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    old_env = {key: os.environ.get(key) for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update(ROS_DOMAIN_ID=DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    context = Context()
    rclpy.init(context=context)
    try:
        probe = rclpy.create_node("package_probe", context=context)
        deadline = time.monotonic() + 60.0
        services: dict[str, list[str]] = {}
        while time.monotonic() < deadline and "/mrf_mapper/save_map" not in services:
            assert process.poll() is None, process.communicate()[0]
            time.sleep(0.2)
            services = dict(probe.get_service_names_and_types())
        assert "mrf_mapper" in probe.get_node_names()
        assert services.get("/mrf_mapper/save_map") == ["std_srvs/srv/Trigger"]
        probe.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        for key, value in old_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        process.send_signal(signal.SIGTERM)
        output = process.communicate(timeout=20)[0]
    assert process.returncode == 0, output
    assert "Traceback" not in output
