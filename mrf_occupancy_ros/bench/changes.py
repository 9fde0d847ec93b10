"""``mrf_bench`` item 8: a changing world, side by side for today's accumulation, OctoMap's
clamping and change detection (``change_scans``), in one run.

- Adaptation (sim.changes.changing_room: a 12 x 8 m room, 1081-beam scans at 10 Hz from a
  robot pacing a line): after HISTORY scans of the world as it was, the box is removed,
  the doorway closed and the cabinet moved. For each kind of change, the scans after it
  that observe one of its cells, until at least 90 % of its cells (those a noise-free
  beam after the change reached: an object's surface where it now stands, every cell
  where it left) read right in the published OccupancyGrid: free (0) where the object
  left, occupied (100) where it now stands.
- What people leave behind (sim.changes.people_corridor): the share of the cells the
  walkers crossed (free in the static world) that read occupied 20 scans after the last
  of them has gone.
- Cost: seconds of insert_scan per scan over the history, as a ratio to accumulation's.
- Static quality, when the shared recordings are there (recordings.py): held-out beams of
  each mode's raw and filtered maps on every shared log and bag.

The scans of a scenario are simulated once and fed to every mode, so the modes see the
same beams. Parameters: the shipped params files (config/), each mode's own parameters
on top of them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core.mapper import OnlineMapper
from ..core.scan import LaserScan, Pose2D
from ..core.sensor_model import beam_ends, scan_cells
from ..evaluation.truth import World
from ..files.params import Value, load_params_file, mapper_config
from .bars import Advance, Bars, no_advance, no_bars
from .change_scenes import (
    PEOPLE_SETTLE_SCANS,
    SCANS_AFTER,
    Recording,
    people_recording,
    room_recording,
)
from .recordings import held_out_table

RIGHT_SHARE = 0.9
"""Share of a change's cells that must read right."""
COST_ROUNDS = 3
"""Passes of the scans whose cost per scan is measured."""
CHANGE_KINDS = {
    "removed box": ("box_removed",),
    "closed door": ("door_closed",),
    "moved furniture": ("box_moved_from", "box_moved_to"),
}
"""Kinds of change measured, by the sim.changes labels of their cells."""
OCTOMAP_CLAMP = {"clamp": True, "clamp_min": -2.0, "clamp_max": 3.5}
CHANGE_SCANS_SWEEP = (3, 5, 7, 10)
"""The change_scans compared: the trade-off between adapting and static quality."""
STATIC_PARAMS = "real_lidar.yaml"
"""The params file whose modes are scored on the shared real recordings."""
STATIC_TARGETS = {"hit_rate": -0.01, "blocked_rate": 1.1, "log_loss": 1.05}
"""Static quality against accumulation's: hit rate at most 0.01 lower, blocked rate and
log-loss at most these times accumulation's."""


def modes(
    values: dict[str, Value], sweep: tuple[int, ...] = CHANGE_SCANS_SWEEP
) -> dict[str, dict[str, Value]]:
    """The compared modes' parameters on top of a params file's ``values``: accumulation
    (no clamping, no change detection), OctoMap's clamping, and change detection with each
    change_scans of ``sweep``."""
    plain = values | {"clamp": False, "change_scans": 0}
    return {
        "accumulate": plain,
        "clamp": plain | OCTOMAP_CLAMP,
        **{f"detect {n}": plain | {"change_scans": n} for n in sweep},
    }


class WorldWindow:
    """Reads a mapper's int8 layers at the cells of a World's grid (same lattice)."""

    def __init__(self, world: World):
        self.world = world
        self.offset = tuple(round(v / world.resolution) for v in world.origin)  # global cell of [0, 0]

    def values(self, mapper: OnlineMapper, layer: str) -> np.ndarray:
        """The layer's values over the world's grid (-1 beyond the map)."""
        rows, cols = self.world.occupied.shape
        out = np.full((rows, cols), -1, dtype=np.int8)
        box = mapper.grid.box
        x0, y0 = max(box.x0, self.offset[0]), max(box.y0, self.offset[1])
        x1, y1 = min(box.x1, self.offset[0] + cols), min(box.y1, self.offset[1] + rows)
        if x0 < x1 and y0 < y1:
            out[y0 - self.offset[1] : y1 - self.offset[1], x0 - self.offset[0] : x1 - self.offset[0]] = (
                mapper.grid[layer][y0 - box.y0 : y1 - box.y0, x0 - box.x0 : x1 - box.x0]
            )
        return out

    def observed(self, mapper: OnlineMapper, scan: LaserScan, pose: Pose2D) -> np.ndarray:
        """The world cells one scan observes."""
        config = mapper.config
        cells = scan_cells(beam_ends(scan, pose, config.sensor, config.resolution), config.sensor)
        rows, cols = np.divmod(cells.index, cells.box.x1 - cells.box.x0)
        x, y = cols + cells.box.x0 - self.offset[0], rows + cells.box.y0 - self.offset[1]
        inside = (x >= 0) & (y >= 0) & (x < self.world.occupied.shape[1]) & (y < self.world.occupied.shape[0])
        seen = np.zeros(self.world.occupied.shape, dtype=bool)
        seen[y[inside], x[inside]] = True
        return seen


LAYERS = {"raw": "raw_values", "filtered": "filtered_values"}


def adaptation(
    recording: Recording, history: int, values: dict[str, Value], advance: Advance = no_advance
) -> dict[str, Any]:
    """Map the recording (its change after ``history`` scans) in one mode: per kind of
    change, its cells, the observing scans counted after each scan since the change
    (``observing``), and per map the observing scans until RIGHT_SHARE of its cells read
    right (None: not within the window) and the share right after each scan
    (``<map>_shares``). ``advance`` counts the scans mapped."""
    mapper = OnlineMapper(mapper_config(values))
    for i in range(history):
        mapper.insert_scan(recording.scan(i), recording.poses[i])
        advance(1)
    world = recording.world
    window = WorldWindow(world.base)
    masks = {
        kind: {change.label: change for change in world.changes if change.label in labels}
        for kind, labels in CHANGE_KINDS.items()
    }
    seen = np.zeros(world.base.occupied.shape, dtype=bool)  # cells a noise-free beam reached
    observing = dict.fromkeys(CHANGE_KINDS, 0)
    counts: dict[str, list[int]] = {kind: [] for kind in CHANGE_KINDS}
    snapshots = []
    for i in range(history, recording.times.size):
        scan, pose = recording.scan(i), recording.poses[i]
        now = window.observed(mapper, recording.true_scan(i), pose)
        mapper.insert_scan(scan, pose)
        advance(1)
        seen |= now
        snapshots.append({m: window.values(mapper, layer) for m, layer in LAYERS.items()})
        for kind, changes in masks.items():
            cells = np.zeros_like(seen)
            for change in changes.values():
                cells |= change.mask
            observing[kind] += bool((now & cells).any())
            counts[kind].append(observing[kind])
    result: dict[str, Any] = {}
    for kind, changes in masks.items():
        want = np.full(seen.shape, -2, dtype=np.int8)  # -2: not a cell of this change
        for change in changes.values():
            want[change.mask & seen] = 100 if change.occupied else 0
        cells = want >= 0
        result[kind] = {"cells": int(cells.sum()), "observing": counts[kind]}
        for name in LAYERS:
            shares = [
                float((snap[name][cells] == want[cells]).mean()) if cells.any() else 1.0 for snap in snapshots
            ]
            first = next((k for k, share in enumerate(shares) if share >= RIGHT_SHARE), None)
            result[kind][name] = None if first is None else counts[kind][first]
            result[kind][f"{name}_shares"] = [round(share, 4) for share in shares]
    result["changed_cells"] = mapper.changed_cells
    return result


def people_traces(
    recording: Recording, values: dict[str, Value], advance: Advance = no_advance
) -> dict[str, Any]:
    """The share of cells walkers crossed (free in the world) that read occupied
    PEOPLE_SETTLE_SCANS scans after the last one has gone, in the raw and filtered maps."""
    mapper = OnlineMapper(mapper_config(values))
    for i in range(recording.times.size):
        mapper.insert_scan(recording.scan(i), recording.poses[i])
        advance(1)
    world = recording.world
    window = WorldWindow(world.base)
    crossed = world.people_cells(0.0, world.walkers_gone_at()) & ~world.base.occupied
    result: dict[str, Any] = {"crossed_cells": int(crossed.sum())}
    for name, layer in LAYERS.items():
        values_now = window.values(mapper, layer)
        result[f"{name}_occupied_share"] = round(float((values_now[crossed] == 100).mean()), 5)
    return result


def params_files(share: Callable[..., Path | None]) -> dict[str, dict[str, Value]]:
    """The shipped params files (config/mrf_mapper.yaml, config/real_lidar.yaml) found by
    ``share`` (bags.replay.package_share), by file name."""
    found = {}
    for name in ("mrf_mapper.yaml", "real_lidar.yaml"):
        path = share("config", name)
        if path is not None:
            found[name] = load_params_file(path)
    return found


def cost_ratios(
    scans: list[tuple[LaserScan, Pose2D]],
    variants: dict[str, dict[str, Value]],
    rounds: int = COST_ROUNDS,
    advance: Advance = no_advance,
) -> dict[str, float]:
    """Seconds of insert_scan of each variant over ``rounds`` passes of ``scans``, as a ratio
    to the first variant's: every scan goes to every variant's mapper in turn, the order
    rotating from scan to scan, so a load that comes and goes weighs on all alike."""
    mappers = [OnlineMapper(mapper_config(values)) for values in variants.values()]
    seconds = np.zeros(len(mappers))
    for step, (scan, pose) in enumerate(scans * rounds):
        for k in np.roll(np.arange(len(mappers)), step):
            started = time.perf_counter()
            mappers[k].insert_scan(scan, pose)
            seconds[k] += time.perf_counter() - started
        advance(len(mappers))
    return {name: round(float(seconds[k] / seconds[0]), 3) for k, name in enumerate(variants)}


def run(
    files: dict[str, dict[str, Value]],
    histories: tuple[int, ...],
    log: Callable[[str], None],
    cost_scans: list[tuple[LaserScan, Pose2D]],
    recordings_dirs: tuple[Path, Path] | None = None,
    bars: Bars = no_bars,
) -> dict[str, Any]:
    """Item 8 for each params file: adaptation after each history, people, and the cost per
    scan on ``cost_scans`` (cost_ratios); and with
    ``recordings_dirs`` (the shared CARMEN logs' and robot bags' folders, when there) the
    static quality of STATIC_PARAMS's modes on every recording (static_quality); ``bars``
    shows the scans the modes map."""
    results: dict[str, Any] = {"histories": list(histories), "scans_after": SCANS_AFTER}
    rooms = {}
    for history in histories:
        log(f"   simulating the changing room ({history} scans of history) ...")
        rooms[history] = room_recording(history)
    log("   simulating people walking through a corridor ...")
    people = people_recording()
    per_mode = sum(r.times.size for r in rooms.values()) + people.times.size + COST_ROUNDS * len(cost_scans)
    with bars(per_mode * sum(len(modes(values)) for values in files.values()), "8. modes") as advance:
        for file_name, values in files.items():
            per_file: dict[str, Any] = {}
            for mode, mode_values in modes(values).items():
                log(f"   {file_name}: {mode} ...")
                per_file[mode] = {
                    "adaptation": {str(h): adaptation(rooms[h], h, mode_values, advance) for h in histories},
                    "people": people_traces(people, mode_values, advance),
                }
            log(f"   {file_name}: cost per scan of each mode ...")
            for mode, ratio in cost_ratios(cost_scans, modes(values), advance=advance).items():
                per_file[mode]["cost_ratio"] = ratio
            results[file_name] = per_file
    if recordings_dirs is not None and STATIC_PARAMS in files:
        table = held_out_table(modes(files[STATIC_PARAMS]), *recordings_dirs, log)
        results["static"] = {"params": STATIC_PARAMS, "recordings": static_quality(table)}
    return results


def static_quality(table: dict[str, dict[str, dict[str, Any]]]) -> dict[str, dict[str, dict[str, Any]]]:
    """recordings.held_out_table with each mode's verdict against accumulation's
    (STATIC_TARGETS) on the raw and the filtered map: ``meets`` per map."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for recording, by_mode in table.items():
        base = by_mode["accumulate"]
        out[recording] = {}
        for mode, maps in by_mode.items():
            meets = {}
            for label, score in maps.items():
                if label == "changed_cells":
                    continue
                reference = base[label]
                meets[label] = (
                    score["hit_rate"] >= reference["hit_rate"] + STATIC_TARGETS["hit_rate"]
                    and score["blocked_rate"] <= STATIC_TARGETS["blocked_rate"] * reference["blocked_rate"]
                    and score["log_loss"] <= STATIC_TARGETS["log_loss"] * reference["log_loss"]
                )
            out[recording][mode] = maps | {"meets": meets}
    return out


def table_rows(results: dict[str, Any]) -> list[tuple[str, str, str]]:
    """mrf_bench's table rows of item 8: per params file, mode and history, the scans each
    kind of change takes to show (raw / filtered), people's traces and the cost ratio."""
    rows = []
    for file_name, per_file in results.items():
        if file_name == "static":
            rows += static_rows(per_file)
            continue
        if not isinstance(per_file, dict) or "accumulate" not in per_file:
            continue
        for mode, item in per_file.items():
            for history, adaptation in item["adaptation"].items():
                shown = "; ".join(
                    f"{kind} {_scans(adaptation[kind]['raw'])} / {_scans(adaptation[kind]['filtered'])}"
                    for kind in CHANGE_KINDS
                )
                rows.append(
                    (f"8. {file_name}, {mode}, {history} scans of history: scans to show", shown, "<= 10")
                )
            raw, filtered = (100 * item["people"][f"{name}_occupied_share"] for name in LAYERS)
            label = f"8. {file_name}, {mode}: people's cells occupied {PEOPLE_SETTLE_SCANS} scans on"
            rows.append((label, f"{raw:.2f} % / {filtered:.2f} %", "< 1 %"))
            rows.append(
                (
                    f"8. {file_name}, {mode}: cost per scan, ratio to accumulation",
                    f"{item['cost_ratio']:.2f}",
                    "<= 1.15",
                )
            )
    return rows


def static_rows(static: dict[str, Any]) -> list[tuple[str, str, str]]:
    """Rows of the static quality: per recording and mode, hit / blocked / log-loss of
    the raw and the filtered map, and whether they meet the targets."""
    rows = []
    for recording, by_mode in static["recordings"].items():
        for mode, maps in by_mode.items():
            cells = []
            for label, meets in maps["meets"].items():
                score = maps[label]
                numbers = f"{score['hit_rate']:.3f} / {score['blocked_rate']:.4f} / {score['log_loss']:.4f}"
                cells.append(f"{label} {numbers}{'' if meets else ' (misses)'}")
            label = f"8. held-out hit / blocked / log-loss, {recording}, {mode} ({static['params']})"
            rows.append((label, "; ".join(cells), "hit -0.01, blocked 1.1x, log-loss 1.05x"))
    return rows


def _scans(count: int | None) -> str:
    return f"> {SCANS_AFTER}" if count is None else str(count)
