"""state.py: the mapper's state file round trips bit for bit, resumes mapping exactly,
is written atomically inside its own directory, and every unusable file is one StateError."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from mrf_occupancy_ros.core.config import FilterConfig, MapperConfig, OutputConfig
from mrf_occupancy_ros.core.filtering import filter_map
from mrf_occupancy_ros.core.grid import CellBox
from mrf_occupancy_ros.core.kernel import mrf_kernel
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.core.sensor_model import SensorModel
from mrf_occupancy_ros.errors import StateError
from mrf_occupancy_ros.files.map_io import write_map
from mrf_occupancy_ros.files.state import FORMAT_VERSION, MAGIC, PREFIX, load_state, save_state
from support.drive import drive, layers_of

CONFIG = MapperConfig(resolution=0.1)
CONFIGS = {
    "paper": CONFIG,
    "clamped": dataclasses.replace(CONFIG, clamp=True, clamp_min=-1.0, clamp_max=1.5),
    "exact_kernel": dataclasses.replace(
        CONFIG, filter=FilterConfig(kernel_mode="exact", sigma2=0.25)
    ),  # by FFT
}
SHIFT = Pose2D(9.0, -4.0, 0.0)
"""The second half of a run is driven this far away, so the map grows after a resume."""


def scans_and_poses(count: int = 24) -> list[tuple[object, Pose2D]]:
    """A drive's scans with laser poses; the second half shifted by SHIFT."""
    run = drive(count=count + 1)
    pairs = list(zip(run.scans, run.scan_base_poses, strict=True))
    half = len(pairs) // 2
    moved = [(scan, Pose2D(pose.x + SHIFT.x, pose.y + SHIFT.y, pose.yaw)) for scan, pose in pairs[half:]]
    return pairs[:half] + moved


def mapped(config: MapperConfig, pairs: list[tuple[object, Pose2D]]) -> OnlineMapper:
    mapper = OnlineMapper(config)
    for scan, pose in pairs:
        mapper.insert_scan(scan, pose)
    return mapper


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, OnlineMapper]:
    """A state file of a mapper that has mapped a drive, and that mapper."""
    mapper = mapped(CONFIG, scans_and_poses(12))
    path = tmp_path_factory.mktemp("state") / "map.mrfstate"
    save_state(path, mapper)
    return path, mapper


@pytest.mark.parametrize("name", CONFIGS)
def test_a_resumed_run_equals_an_uninterrupted_one_bit_for_bit(tmp_path: Path, name: str) -> None:
    config, pairs = CONFIGS[name], scans_and_poses()
    half = len(pairs) // 2
    uninterrupted = mapped(config, pairs)

    first = mapped(config, pairs[:half])
    path = save_state(tmp_path / "state" / "map.mrfstate", first)  # the folder is created
    resumed = load_state(path, config)
    assert layers_of(resumed) == layers_of(first)
    assert (resumed.origin, resumed.resolution, resumed.shape) == (
        first.origin,
        first.resolution,
        first.shape,
    )
    for scan, pose in pairs[half:]:
        resumed.insert_scan(scan, pose)

    assert resumed.grid.box != first.grid.box, "the second half must grow the map"
    assert layers_of(resumed) == layers_of(uninterrupted)
    assert resumed.observed.sum() > first.observed.sum() > 0
    assert sorted(path.parent.iterdir()) == [path], "no temporary file is left"


def test_the_output_values_follow_the_configured_output(saved: tuple[Path, OnlineMapper]) -> None:
    path, _ = saved
    scale = OutputConfig(output_mode="scale")
    loaded = load_state(path, dataclasses.replace(CONFIG, output=scale))
    reference = mapped(CONFIG, scans_and_poses(12))
    reference.set_output(scale)
    np.testing.assert_array_equal(loaded.raw_values, reference.raw_values)
    np.testing.assert_array_equal(loaded.filtered_values, reference.filtered_values)
    assert ((loaded.raw_values > 0) & (loaded.raw_values < 100)).any()


def test_another_kernel_refilters_the_saved_raw_map(saved: tuple[Path, OnlineMapper]) -> None:
    path, mapper = saved
    wider = FilterConfig(size=5, sigma2=0.5)
    loaded = load_state(path, dataclasses.replace(CONFIG, filter=wider))
    assert loaded.config.filter == wider and loaded.kernel.shape == (5, 5)
    np.testing.assert_array_equal(loaded.raw[mapper.grid.slices(mapper.grid.box)], mapper.raw)
    np.testing.assert_array_equal(loaded.filtered, filter_map(loaded.raw, mrf_kernel(5, 0.5)))


def test_an_empty_map_round_trips(tmp_path: Path) -> None:
    path = save_state(tmp_path / "empty.mrfstate", OnlineMapper(CONFIG))
    loaded = load_state(path, CONFIG)
    assert loaded.shape == (0, 0) and loaded.grid.box == CellBox(0, 0, 0, 0)


def test_saving_replaces_a_symlink_and_removes_partials_of_killed_saves(
    tmp_path: Path, saved: tuple[Path, OnlineMapper]
) -> None:
    _, mapper = saved
    directory, outside = tmp_path / "states", tmp_path / "precious.txt"
    directory.mkdir()
    outside.write_text("keep me")
    path = directory / "map.mrfstate"
    path.symlink_to(outside)
    stale = directory / ".map.mrfstate.abc123.partial"  # what a SIGKILL during a save leaves
    stale.write_bytes(b"half a state")
    unrelated = directory / ".other.mrfstate.abc123.partial"
    unrelated.write_bytes(b"someone else's")

    save_state(path, mapper)
    assert outside.read_text() == "keep me" and not path.is_symlink()
    assert sorted(p.name for p in directory.iterdir()) == [unrelated.name, path.name]
    assert layers_of(load_state(path, CONFIG)) == layers_of(mapper)


def test_a_failed_save_is_one_state_error_and_keeps_the_old_file(
    tmp_path: Path, saved: tuple[Path, OnlineMapper], monkeypatch: pytest.MonkeyPatch
) -> None:
    path, mapper = saved
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(StateError, match="cannot write state") as error:
        save_state(blocker / "map.mrfstate", mapper)  # its folder cannot be created
    assert "\n" not in str(error.value)

    old = tmp_path / "states" / "map.mrfstate"
    old.parent.mkdir()
    old.write_bytes(path.read_bytes())

    def disk_full(*args: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", disk_full)
    with pytest.raises(StateError, match="No space left on device"):
        save_state(old, mapped(CONFIG, scans_and_poses(4)))
    monkeypatch.undo()
    assert old.read_bytes() == path.read_bytes()
    assert [p.name for p in old.parent.iterdir()] == [old.name], "the partial file is removed"


def one_line_error(path: Path, config: MapperConfig = CONFIG) -> str:
    with pytest.raises(StateError) as error:
        load_state(path, config)
    message = str(error.value)
    assert "\n" not in message and str(path) in message, message
    return message


def test_truncated_files_are_refused(tmp_path: Path, saved: tuple[Path, OnlineMapper]) -> None:
    data = saved[0].read_bytes()
    header_end = len(MAGIC) + PREFIX.size + PREFIX.unpack_from(data, len(MAGIC))[1]
    cuts = [0, 4, len(MAGIC), len(MAGIC) + 3, header_end - 10, header_end, header_end + 1000, len(data) - 1]
    for cut in cuts:
        path = tmp_path / f"cut{cut}.mrfstate"
        path.write_bytes(data[:cut])
        message = one_line_error(path)
        expected = "not a mapper state file" if cut < len(MAGIC) else ("truncated", "damaged")
        assert any(word in message for word in np.atleast_1d(expected)), (cut, message)


def test_a_changed_byte_anywhere_is_detected(tmp_path: Path, saved: tuple[Path, OnlineMapper]) -> None:
    data = bytearray(saved[0].read_bytes())
    rng = np.random.default_rng(3)
    offsets = [0, len(MAGIC), len(MAGIC) + 4, len(MAGIC) + PREFIX.size + 2, len(data) - 1]
    offsets += rng.integers(0, len(data), 40).tolist()
    for offset in offsets:
        damaged = bytearray(data)
        damaged[offset] ^= 1 << int(rng.integers(8))
        path = tmp_path / "damaged.mrfstate"
        path.write_bytes(bytes(damaged))
        message = one_line_error(path)
        assert any(
            word in message for word in ("damaged", "not a mapper state", "format version", "truncated")
        ), (offset, message)


def test_foreign_files_are_not_state_files(tmp_path: Path) -> None:
    values = np.array([[0, 100], [-1, 0]], dtype=np.int8)
    pgm = write_map(tmp_path / "map.yaml", values, 0.1, (0.0, 0.0)).with_suffix(".pgm")
    npy = tmp_path / "layers.npy"
    np.save(npy, values)
    empty = tmp_path / "empty"
    empty.write_bytes(b"")
    noise = tmp_path / "noise"
    noise.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    for path in (pgm, pgm.with_suffix(".yaml"), npy, empty, noise):
        assert "is not a mapper state file" in one_line_error(path), path
    assert "Is a directory" in one_line_error(tmp_path)
    assert "No such file" in one_line_error(tmp_path / "missing")


def test_another_format_version_is_refused(tmp_path: Path, saved: tuple[Path, OnlineMapper]) -> None:
    data = bytearray(saved[0].read_bytes())
    struct.pack_into("<I", data, len(MAGIC), FORMAT_VERSION + 1)
    path = tmp_path / "future.mrfstate"
    path.write_bytes(bytes(data))
    assert f"format version {FORMAT_VERSION + 1}" in one_line_error(path)


SHAPING = {
    "resolution": dataclasses.replace(CONFIG, resolution=0.05),
    "p_hit": dataclasses.replace(CONFIG, sensor=SensorModel(p_hit=0.8)),
    "p_miss": dataclasses.replace(CONFIG, sensor=SensorModel(p_miss=0.3)),
    "clear_on_no_return": dataclasses.replace(CONFIG, sensor=SensorModel(clear_on_no_return=True)),
    "no_return_range": dataclasses.replace(CONFIG, sensor=SensorModel(no_return_range=4.0)),
    "max_range": dataclasses.replace(CONFIG, sensor=SensorModel(max_range=6.0)),
    "clamp": dataclasses.replace(CONFIG, clamp=True),
    "clamp_min": dataclasses.replace(CONFIG, clamp_min=-1.0),
    "clamp_max": dataclasses.replace(CONFIG, clamp_max=2.0),
    "filter_enabled": dataclasses.replace(CONFIG, filter_enabled=False),
}


@pytest.mark.parametrize("name", SHAPING)
def test_a_state_shaped_by_other_parameters_is_incompatible(
    saved: tuple[Path, OnlineMapper], name: str
) -> None:
    message = one_line_error(saved[0], SHAPING[name])
    assert "was made with other parameters" in message and f"{name} is " in message, message
    assert message.count(" there but ") == 1, "only the parameter that differs is named"


def test_a_saved_map_larger_than_max_cells_is_refused(saved: tuple[Path, OnlineMapper]) -> None:
    path, mapper = saved
    cells = mapper.grid.box.cells
    message = one_line_error(path, dataclasses.replace(CONFIG, max_cells=cells - 1))
    assert f"{cells} cells" in message and "max_cells" in message
    assert load_state(path, dataclasses.replace(CONFIG, max_cells=cells)).grid.box.cells == cells


def test_a_header_that_lies_is_refused(tmp_path: Path, saved: tuple[Path, OnlineMapper]) -> None:
    """Files of the right size and checksum whose header does not describe this format."""
    data = saved[0].read_bytes()
    length = PREFIX.unpack_from(data, len(MAGIC))[1]
    start = len(MAGIC) + PREFIX.size
    header = json.loads(data[start : start + length])
    payload = data[start + length : -32]
    for change, words in (
        ({"layers": {**header["layers"], "raw": "<f8"}}, "other layers"),
        ({"box": header["box"][2:] + header["box"][:2]}, "inside out"),
        ({"filter": {"mode": "gauss"}}, "kernel mode"),
        ({"filter": {"colour": "blue"}}, "unreadable header"),
    ):
        body = json.dumps({**header, **change}).encode()
        content = MAGIC + PREFIX.pack(FORMAT_VERSION, len(body)) + body + payload
        path = tmp_path / "lying.mrfstate"
        path.write_bytes(content + hashlib.sha256(content).digest())
        assert words in one_line_error(path), change


KILLED_SAVER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from mrf_occupancy_ros.core.grid import CellBox
    from mrf_occupancy_ros.core.mapper import OnlineMapper
    from mrf_occupancy_ros.core.config import MapperConfig
    from mrf_occupancy_ros.files.state import save_state

    mapper = OnlineMapper(MapperConfig(resolution=0.1, max_cells=10**7, engine="numpy"))  # maps nothing
    shape = (1200, 1500)
    zeros = {name: np.zeros(shape, dtype) for name, dtype in
             (("raw", np.float32), ("filtered", np.float32), ("observed", bool), ("filtered_known", bool))}
    mapper.restore(CellBox(0, 0, shape[1], shape[0]), zeros)
    version = 0
    while True:
        mapper.raw.fill(version)
        mapper.filtered.fill(-version)
        save_state(sys.argv[1], mapper)
        print(version, flush=True)
        version += 1
    """
)


def test_sigkill_during_a_save_leaves_the_previous_file_whole(tmp_path: Path) -> None:
    """A process saving a 1.8 M-cell state in a loop is killed at random moments: the file
    always loads, holding one complete version (the last reported, or the one after it)."""
    path = tmp_path / "states" / "map.mrfstate"
    rng = np.random.default_rng(11)
    partial_left = 0
    config = MapperConfig(resolution=0.1, max_cells=10**7)
    for _ in range(4):
        saver = subprocess.Popen(
            [sys.executable, "-c", KILLED_SAVER, str(path)], stdout=subprocess.PIPE, text=True
        )
        try:
            assert saver.stdout is not None
            reported = int(saver.stdout.readline())  # one save done: the file exists
            time.sleep(float(rng.uniform(0.0, 0.3)))
        finally:
            saver.send_signal(signal.SIGKILL)
            rest, _ = saver.communicate(timeout=10)
        reported = max([reported, *map(int, rest.split())])
        partial_left += any(p.name.endswith(".partial") for p in path.parent.iterdir())
        loaded = load_state(path, config)
        version = int(loaded.raw[0, 0])
        assert version in (reported, reported + 1)
        assert (loaded.raw == version).all() and (loaded.filtered == -version).all()
        assert (loaded.observed == (version != 0)).all()  # known: the bits of L (core/known.py)
    assert partial_left, "no kill landed during a save: the test did not test anything"
    save_state(path, loaded)
    assert [p.name for p in path.parent.iterdir()] == [path.name]
