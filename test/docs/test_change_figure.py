"""python -m tools.change_figure: the README's door-closing figure, on a short history."""

from __future__ import annotations

import numpy as np
import pytest

from mrf_occupancy_ros.bench.change_scenes import room_recording
from mrf_occupancy_ros.files.figures import save
from mrf_occupancy_ros.files.params import load_params_file
from support.images import pixel_at, read_png
from support.paths import CONFIG, DOCS, REPO
from tools.change_figure import CROP, MOMENTS, door_figure

HISTORY = 60  # 30 scans of evidence are outweighed by 20 of the closed door even when accumulated


def test_the_closed_door_shows_in_detection_after_20_scans_and_not_in_accumulation(tmp_path):
    recording = room_recording(HISTORY)
    figure = door_figure(recording, HISTORY, load_params_file(CONFIG / "real_lidar.yaml"))
    pixels = read_png(save(figure, tmp_path / "door.png"))
    world = recording.world.base
    assert world.origin == (0.0, 0.0)
    panels = np.array(figure.axes).reshape(3, 2 * len(MOMENTS))  # 3 modes x (raw, filtered) x moments
    assert [ax.get_ylabel().split("\n")[0] for ax in panels[:, 0]] == ["accumulate", "clamp", "detect 5"]
    assert panels[0, -1].get_title(loc="left") == f"filtered, +{MOMENTS[-1]} scans"
    for ax in panels.flat:
        assert (*ax.get_xlim(), *ax.get_ylim()) == pytest.approx((CROP[0], CROP[2], CROP[1], CROP[3]))

    door = next(change.mask for change in recording.world.changes if change.label == "door_closed")
    face = door & ~np.roll(door, 1, axis=1)  # its west face, the side the robot sees
    rows, cols = np.nonzero(face)
    assert rows.size == 18  # 0.9 m
    centres = np.column_stack([(cols + 0.5) * world.resolution, (rows + 0.5) * world.resolution])

    def face_grey(mode: int, panel: int) -> np.ndarray:
        """The grey level (0 black .. 255 white) drawn at each face cell's centre."""
        return np.array([pixel_at(panels[mode, panel], x, y, pixels).mean() for x, y in centres])

    accumulate, detect = 0, 2
    before, last_raw = 0, len(MOMENTS) - 1
    assert (face_grey(detect, last_raw) < 60).mean() >= 0.9
    assert (face_grey(detect, before) < 60).mean() <= 0.2  # the doorway was open
    assert (face_grey(accumulate, last_raw) < 60).mean() <= 0.2
    assert (face_grey(accumulate, last_raw) > 240).mean() >= 0.8


def test_the_readme_shows_the_committed_figure():
    assert read_png(DOCS / "figures" / "door_closing.png").shape[1] > 1000
    assert "docs/figures/door_closing.png" in (REPO / "README.md").read_text()
