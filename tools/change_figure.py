"""The README's figure of a changing world: docs/figures/door_closing.png.

    python -m tools.change_figure [DOCS_DIR]

Maps mrf_bench item 8's changing room (bench.change_scenes.room_recording: HISTORY scans of the
room as it was, then the doorway in the partition closes, the box is taken away and the
cabinet moves) with config/real_lidar.yaml in three modes (bench.changes.modes:
accumulation, OctoMap's clamping, change detection with change_scans CHANGE_SCANS), once
per mode, and draws one row per mode: the raw maps, then the filtered maps, just before
the change and MOMENTS scans after it, in metres of the world's frame, cropped to the box,
the partition and its door (matplotlib: files.figures.map_figure).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mrf_occupancy_ros.bags.replay import package_share
from mrf_occupancy_ros.bench.change_scenes import Recording, room_recording
from mrf_occupancy_ros.bench.changes import LAYERS, WorldWindow, modes
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.files.figures import map_figure, save
from mrf_occupancy_ros.files.params import Value, load_params_file, mapper_config

if TYPE_CHECKING:
    from matplotlib.figure import Figure

HISTORY = 600
"""Scans of history before the change."""
MOMENTS = (0, 5, 20)
"""Scans after the change at which the maps are drawn (0: just before it)."""
CHANGE_SCANS = 5  # docs/changes.md: the recommended point
CROP = (2.5, 2.5, 9.5, 5.5)
"""x0, y0, x1, y1 (m, the world's frame) drawn: the box, the partition and its door."""


def snapshots(
    recording: Recording, history: int, values: dict[str, Value], moments: tuple[int, ...] = MOMENTS
) -> dict[str, list[dict[str, np.ndarray]]]:
    """Per mode, the raw and filtered maps over the world's grid (int8 OccupancyGrid values)
    after ``history`` + each of the sorted ``moments`` scans, from one mapping."""
    window = WorldWindow(recording.world.base)
    out = {}
    for mode, mode_values in modes(values, sweep=(CHANGE_SCANS,)).items():
        mapper = OnlineMapper(mapper_config(mode_values))
        inserted, taken = 0, []
        for moment in moments:
            for i in range(inserted, history + moment):
                mapper.insert_scan(recording.scan(i), recording.poses[i])
            inserted = history + moment
            taken.append({name: window.values(mapper, layer) for name, layer in LAYERS.items()})
        out[mode] = taken
    return out


def panel_label(layer: str, moment: int) -> str:
    return f"{layer}, before" if moment == 0 else f"{layer}, +{moment} scans"


def door_figure(
    recording: Recording, history: int, values: dict[str, Value], moments: tuple[int, ...] = MOMENTS
) -> Figure:
    """One row per mode: the raw maps at ``moments``, then the filtered ones, over CROP."""
    world = recording.world.base
    maps = snapshots(recording, history, values, moments)
    grid = [[snap[name] for name in LAYERS for snap in taken] for taken in maps.values()]
    labels = [[panel_label(name, moment) for name in LAYERS for moment in moments]] * len(maps)
    title = (
        f"After {history} scans of a room, its door closes, the box goes and the cabinet moves. "
        f"Rows: accumulation, OctoMap's clamping, change detection (change_scans {CHANGE_SCANS})\n"
        f"{values['resolution']:g} m cells, {values['filter_mode']} filter, "
        f"p_hit {values['p_hit']:g}, p_miss {values['p_miss']:g} (config/real_lidar.yaml)"
    )
    return map_figure(
        grid, labels, world.resolution, world.origin, limits=CROP, title=title, row_titles=list(maps)
    )


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    docs = Path(argv[0] if argv else "docs")
    params = package_share("config", "real_lidar.yaml")
    if params is None:
        raise SystemExit(
            "change_figure: config/real_lidar.yaml is not in the source tree or AMENT_PREFIX_PATH"
        )
    (docs / "figures").mkdir(parents=True, exist_ok=True)
    figure = door_figure(room_recording(HISTORY), HISTORY, load_params_file(params))
    path = save(figure, docs / "figures" / "door_closing.png")
    print(f"change_figure: wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
