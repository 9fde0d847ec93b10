"""python -m tools.change_figure: the README's door-closing figure, on a short history."""

from __future__ import annotations

import numpy as np

from mrf_occupancy_ros.bench.changes import room_recording
from mrf_occupancy_ros.files.params import load_params_file
from support.paths import CONFIG, DOCS, REPO
from tools.change_figure import CROP, MOMENTS, ZOOM, door_figure

HISTORY = 60  # 30 scans of evidence are outweighed by 20 of the closed door even when accumulated
FRAME, OCCUPIED, FREE = 150, 0, 254


def frame_corners(image: np.ndarray) -> np.ndarray:
    """(row, col) of every panel frame's top-left pixel, in reading order."""
    frame = np.pad(image == FRAME, 1)
    corner = frame[1:-1, 1:-1] & frame[1:-1, 2:] & frame[2:, 1:-1] & ~frame[1:-1, :-2] & ~frame[:-2, 1:-1]
    return np.argwhere(corner)


def test_the_closed_door_shows_in_detection_after_20_scans_and_not_in_accumulation():
    recording = room_recording(HISTORY)
    image = door_figure(recording, HISTORY, load_params_file(CONFIG / "real_lidar.yaml"))
    world = recording.world.base
    x0, y0, x1, y1 = (round(v / world.resolution) for v in CROP)  # the world's origin is (0, 0)
    corners = frame_corners(image)
    assert len(corners) == 3 * 2 * len(MOMENTS)  # 3 modes x (raw, filtered) x moments
    top, left = corners[0]
    width = np.argmin(image[top, left:] == FRAME)
    height = np.argmin(image[top:, left] == FRAME)
    assert (height, width) == ((y1 - y0) * ZOOM + 2, (x1 - x0) * ZOOM + 2)
    panels = corners.reshape(3, 2 * len(MOMENTS), 2)
    assert (panels[:, :, 0] == panels[:, :1, 0]).all() and (panels[:, :, 1] == panels[:1, :, 1]).all()

    door = next(change.mask for change in recording.world.changes if change.label == "door_closed")
    face = door & ~np.roll(door, 1, axis=1)  # its west face, the side the robot sees
    rows, cols = np.nonzero(face[y0:y1, x0:x1])
    assert rows.size == 18  # 0.9 m
    image_rows = (y1 - y0 - 1 - rows) * ZOOM + 1  # first image row = highest y, inside the frame

    def face_pixels(mode: int, panel: int) -> np.ndarray:
        top, left = panels[mode, panel]
        pixel_rows = top + image_rows[:, None] + np.arange(ZOOM)
        pixel_cols = left + 1 + cols[:, None] * ZOOM + np.arange(ZOOM)
        return image[pixel_rows[:, :, None], pixel_cols[:, None, :]]  # each cell's ZOOM x ZOOM block

    accumulate, detect = 0, 2
    before, last_raw = 0, len(MOMENTS) - 1
    assert (face_pixels(detect, last_raw) == OCCUPIED).mean() >= 0.9
    assert (face_pixels(detect, before) == OCCUPIED).mean() <= 0.2  # the doorway was open
    assert (face_pixels(accumulate, last_raw) == OCCUPIED).mean() <= 0.2
    assert (face_pixels(accumulate, last_raw) == FREE).mean() >= 0.8


def test_the_readme_shows_the_committed_figure():
    assert (DOCS / "figures" / "door_closing.png").read_bytes().startswith(b"\x89PNG")
    assert "docs/figures/door_closing.png" in (REPO / "README.md").read_text()
