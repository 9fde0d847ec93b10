"""launch/mrf_mapper.launch.py, installed by setup.py (data files only) into a temporary
prefix: run against minimal stand-ins of launch / launch_ros that record what it builds (no
ROS launch needed: launch_ros has no wheel), and, where launch and launch_ros are
installed, loaded by launch itself (skipped here otherwise).
"""

from __future__ import annotations

import importlib
import subprocess
import sys
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from support.paths import LAUNCH_FILE, REPO

PACKAGE = "mrf_occupancy_ros"
TOPICS = ("scan", "pose", "map", "map_raw", "map_metadata")
ARGUMENTS = {"namespace", "params_file", "use_sim_time", *(f"{topic}_topic" for topic in TOPICS)}
"""The launch arguments README.md documents: the node's namespace, params file, sim time and
each topic's name (relative to the namespace)."""


class Recorded:
    """A stand-in action: remembers what it was constructed with."""

    def __init__(self, *args: Any, **kwargs: Any):
        self.args, self.kwargs = args, kwargs


@dataclass(frozen=True)
class LaunchConfiguration:
    variable_name: str

    def perform(self, context: Any) -> str:
        return context.launch_configurations[self.variable_name]


@dataclass
class Context:
    launch_configurations: dict[str, str]


@pytest.fixture(scope="module")
def installed_prefix(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """share/ of the package as setup.py installs it (data files only; read only)."""
    prefix = tmp_path_factory.mktemp("launch") / "install"
    subprocess.run(
        [sys.executable, "setup.py", "-q", "install_data", "--install-dir", str(prefix)],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    return prefix


@pytest.fixture
def launch_stand_ins(monkeypatch: pytest.MonkeyPatch) -> dict[str, type]:
    names = ("LaunchDescription", "DeclareLaunchArgument", "OpaqueFunction", "Node")
    classes = {name: type(name, (Recorded,), {}) for name in names}
    modules = {
        "launch": {"LaunchDescription": classes["LaunchDescription"]},
        "launch.actions": {
            "DeclareLaunchArgument": classes["DeclareLaunchArgument"],
            "OpaqueFunction": classes["OpaqueFunction"],
        },
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch_ros": {},
        "launch_ros.actions": {"Node": classes["Node"]},
    }
    for name, attributes in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, name, module)
    return classes


def test_launch_starts_the_installed_node_with_the_installed_params_file(
    installed_prefix: Path, launch_stand_ins: dict[str, type], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(installed_prefix))
    share = installed_prefix / "share" / "mrf_occupancy_ros"
    assert (share / "launch" / LAUNCH_FILE.name).is_file()  # setup.py installs the launch file

    namespace: dict[str, Any] = {"__file__": str(share / "launch" / LAUNCH_FILE.name)}
    exec(compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), "exec"), namespace)
    description = namespace["generate_launch_description"]()
    assert isinstance(description, launch_stand_ins["LaunchDescription"])
    (entities,) = description.args
    arguments = {
        a.args[0]: a.kwargs for a in entities if isinstance(a, launch_stand_ins["DeclareLaunchArgument"])
    }
    (opaque,) = [entity for entity in entities if isinstance(entity, launch_stand_ins["OpaqueFunction"])]

    assert set(arguments) == ARGUMENTS
    assert all(kwargs.get("description") for kwargs in arguments.values())
    params_file = Path(arguments["params_file"]["default_value"])
    assert params_file == share / "config" / "mrf_mapper.yaml" and params_file.is_file()
    assert list(yaml.safe_load(params_file.read_text())) == ["/**"]  # applies in any namespace
    assert [arguments[f"{topic}_topic"]["default_value"] for topic in TOPICS] == list(TOPICS)

    given = {name: kwargs["default_value"] for name, kwargs in arguments.items()}
    (node,) = opaque.kwargs["function"](Context({**given, "namespace": "robot1"}))
    setup_py = (REPO / "setup.py").read_text()
    assert node.kwargs["package"] == "mrf_occupancy_ros" and node.kwargs["name"] == "mrf_mapper"
    assert f'"{node.kwargs["executable"]} = mrf_occupancy_ros.ros.main:main"' in setup_py
    assert node.kwargs["namespace"] == LaunchConfiguration("namespace")
    assert node.kwargs["parameters"] == [
        str(params_file),
        {"use_sim_time": LaunchConfiguration("use_sim_time")},
    ]
    assert dict(node.kwargs["remappings"]) == {
        **{topic: LaunchConfiguration(f"{topic}_topic") for topic in TOPICS},
        "/tf": "tf",
        "/tf_static": "tf_static",
    }
    missing = tmp_path / "nowhere.yaml"
    with pytest.raises(RuntimeError, match=f"params_file '{missing}' does not exist"):
        opaque.kwargs["function"](Context({**given, "params_file": str(missing)}))


def ros_launch_installed() -> bool:
    """launch and launch_ros are importable (launch.actions, not launch: this repository's
    launch/ folder imports as a namespace package)."""
    try:
        importlib.import_module("launch.actions")
        importlib.import_module("launch_ros.actions")
    except ImportError:
        for name in ("launch", "launch_ros"):  # a namespace package (a folder) found instead
            if getattr(sys.modules.get(name), "__file__", "") is None:
                del sys.modules[name]
        return False
    return True


@pytest.mark.skipif(not ros_launch_installed(), reason="launch and launch_ros are not installed (no wheel)")
def test_launch_loads_the_description_and_its_node_is_the_installed_mrf_mapper(
    installed_prefix: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The same file through launch's own loader, substitutions and launch_ros's Node."""
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.launch_description_sources import get_launch_description_from_python_launch_file
    from launch.utilities import perform_substitutions
    from launch_ros.actions import Node

    monkeypatch.setenv("AMENT_PREFIX_PATH", str(installed_prefix))
    share = installed_prefix / "share" / PACKAGE
    description = get_launch_description_from_python_launch_file(str(share / "launch" / LAUNCH_FILE.name))
    context = LaunchContext()
    arguments = {e.name: e for e in description.entities if isinstance(e, DeclareLaunchArgument)}
    assert set(arguments) == ARGUMENTS
    defaults = {name: perform_substitutions(context, a.default_value) for name, a in arguments.items()}
    assert defaults == {
        "namespace": "",
        "params_file": str(share / "config" / "mrf_mapper.yaml"),
        "use_sim_time": "false",
        **{f"{topic}_topic": topic for topic in TOPICS},
    }
    (opaque,) = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    context.launch_configurations.update({**defaults, "namespace": "robot1"})
    (node,) = opaque.execute(context)
    assert isinstance(node, Node)
    assert (node.node_package, node.node_executable) == (PACKAGE, "mrf_mapper")
    missing = tmp_path / "nowhere.yaml"
    context.launch_configurations["params_file"] = str(missing)
    with pytest.raises(RuntimeError, match=f"params_file '{missing}' does not exist"):
        opaque.execute(context)
