"""The package's layers (docs/architecture.md): which subpackage may import which, and what
the node and the core load."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from support.paths import PACKAGE

BASE = {"errors"}
ALLOWED = {
    "errors": set(),
    "core": BASE,
    "ingest": BASE | {"core"},
    "evaluation": BASE | {"core"},
    "files": BASE | {"core", "ingest"},
    "view": BASE | {"core"},
    "ros": BASE | {"core", "ingest", "files", "view"},
    "bags": BASE | {"core", "ingest", "files", "evaluation", "view"},
    "datasets": BASE | {"core", "bags"},
    "sim": BASE | {"core", "evaluation", "bags"},
    "bench": BASE | {"core", "ingest", "files", "evaluation", "ros", "bags", "datasets", "sim"},
}
"""Each layer and the layers it may import at module level."""
CALLED_ONLY = {("bags.live", "ros")}
"""(module, layer) imports allowed inside functions only: mrf_replay --live needs rclpy."""


def our_imports(path: Path) -> list[tuple[str, bool]]:
    """(imported module of ours, at module level?) for every import in ``path``."""
    module = path.relative_to(PACKAGE.parent).with_suffix("").parts
    package = module[:-1]  # the package a relative import starts from (for __init__.py too)
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
                names = [f"{target}.{alias.name}" for alias in node.names] if not node.module else [target]
            else:
                names = [node.module or ""]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        else:
            continue
        found += [(name, id(node) in top) for name in names if name.startswith(PACKAGE.name)]
    return found


def layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_module_belongs_to_a_layer():
    layers = {path.parent.name if path.parent != PACKAGE else path.stem for path in PACKAGE.rglob("*.py")}
    assert layers - {"__init__"} == set(ALLOWED)


@pytest.mark.parametrize("name", sorted(ALLOWED))
def test_a_layer_imports_only_the_layers_below_it(name):
    wrong = []
    for path in sorted((PACKAGE / name).rglob("*.py")) if name != "errors" else [PACKAGE / "errors.py"]:
        module = ".".join(path.relative_to(PACKAGE).with_suffix("").parts)
        for target, at_top in our_imports(path):
            other = layer(target)
            if other in (name, "") or other in ALLOWED[name]:
                continue
            if not at_top and (module, other) in CALLED_ONLY:
                continue
            wrong.append(f"{module} -> {target}" + ("" if at_top else " (in a function)"))
    assert not wrong, wrong


def loaded_modules(*modules: str) -> set[str]:
    """The modules a fresh interpreter has loaded after importing ``modules``."""
    code = f"import sys\nfor m in {list(modules)!r}: __import__(m)\nprint('\\n'.join(sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(result.stdout.split())


def test_the_node_loads_no_simulator_benchmark_study_figure_or_bag_module():
    loaded = loaded_modules("mrf_occupancy_ros.ros.main")
    ours = {module for module in loaded if module.startswith("mrf_occupancy_ros.")}
    assert "mrf_occupancy_ros.ros.node" in ours and "mrf_occupancy_ros.core.mapper" in ours
    assert "tqdm" not in {module.split(".")[0] for module in loaded}  # the tools' progress bars only
    for unwanted in ("sim", "bench", "evaluation", "datasets", "bags"):
        assert not {m for m in ours if layer(m) == unwanted}, unwanted
    assert "mrf_occupancy_ros.files.figures" not in ours
    unwanted = ("tools", "numba", "scipy", "rosbags", "dask", "matplotlib", "mpl_toolkits", "PIL", "foxglove")
    assert not {m for m in loaded if m.split(".")[0] in unwanted}
    assert not {m for m in ours if layer(m) == "view"} and "mrf_occupancy_ros.ros.foxglove_view" not in ours


def test_the_figure_modules_import_matplotlib_only_to_draw():
    loaded = loaded_modules("mrf_occupancy_ros.files.figures", "mrf_occupancy_ros.bags.outputs")
    assert not {m for m in loaded if m.split(".")[0] in ("matplotlib", "mpl_toolkits", "PIL")}


def test_the_replay_loads_neither_rclpy_nor_the_foxglove_sdk_without_its_options():
    loaded = loaded_modules("mrf_occupancy_ros.bags.replay")
    assert not {m for m in loaded if m.split(".")[0] in ("rclpy", "foxglove", "dask")}
    assert not {m for m in loaded if m.startswith("mrf_occupancy_ros.") and layer(m) == "ros"}
    assert not {"mrf_occupancy_ros.view.server", "mrf_occupancy_ros.bags.foxglove_view"} & loaded


def test_the_view_layer_loads_no_ros_and_the_sdk_only_when_a_view_starts():
    loaded = loaded_modules("mrf_occupancy_ros.view.server")
    assert not {m for m in loaded if m.split(".")[0] in ("rclpy", "foxglove")}


def test_the_core_ingest_and_files_layers_load_no_ros():
    modules = [
        ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        for name in ("core", "ingest", "files")
        for path in sorted((PACKAGE / name).glob("*.py"))
        if path.stem not in ("__init__", "compiled")
    ]
    loaded = loaded_modules(*modules)
    assert {m for m in loaded if m.split(".")[0] in ("rclpy", "rosbags", "numba")} == set()
    assert not {
        m for m in loaded if m.startswith("mrf_occupancy_ros.") and layer(m) in ("ros", "bags", "sim")
    }
