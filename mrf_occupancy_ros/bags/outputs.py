"""What ``mrf_replay`` writes: map files, the side-by-side figure, metrics and summary.json.

Files in the output folder: ``map_raw.pgm/.yaml`` and ``map_filtered.pgm/.yaml``
(map_server format), ``maps.png`` (raw beside filtered in metres of the map's frame, the
laser's path over them, a scale bar, a title naming the bags, scans and parameters) and
``summary.json``; ``maps.mcap`` is written while mapping (bag_mapping.MapTimeline).
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.conversions import probability
from ..errors import ReplayError
from ..evaluation.metrics import ScanView, align, map_metrics, visibility
from ..evaluation.truth import World
from ..files.figures import save, side_by_side
from ..files.map_io import row_chunks, write_map_pair
from ..files.params import Value

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class FinalMaps:
    """Both maps as OccupancyGrid values (row 0 = lowest y) on one lattice, with the
    log-odds behind them when known (offline) or None (maps received from the node)."""

    raw_values: np.ndarray
    filtered_values: np.ndarray
    resolution: float
    origin: tuple[float, float]
    raw_log_odds: np.ndarray | None = None
    filtered_log_odds: np.ndarray | None = None
    paths: tuple[np.ndarray, ...] = ()
    """Where the integrated scans were taken, one (n, 2) array per bag: the laser's x, y
    (m) in the maps' frame."""

    def probabilities(self, layer: str) -> np.ndarray:
        """Occupancy probability of each cell: from the log-odds, else from the values
        (value / 100, unknown 0.5)."""
        log_odds = self.raw_log_odds if layer == "raw" else self.filtered_log_odds
        if log_odds is not None:
            return probability(log_odds)
        values = self.raw_values if layer == "raw" else self.filtered_values
        return np.where(values >= 0, values / 100.0, 0.5)


def compute_metrics(maps: FinalMaps, truth: World, views: list[ScanView]) -> dict[str, Any]:
    """Metrics of the raw and the filtered map; raises ValueError if the grids differ."""
    seen = visibility(truth, views)
    result: dict[str, Any] = {}
    for layer, values in (("raw", maps.raw_values), ("filtered", maps.filtered_values)):
        aligned_values = align(values, maps.origin, maps.resolution, truth, -1)
        aligned_p = align(maps.probabilities(layer), maps.origin, maps.resolution, truth, 0.5)
        result[layer] = map_metrics(aligned_values, aligned_p, truth, seen).as_dict()
    result["probability_from"] = "log-odds" if maps.raw_log_odds is not None else "OccupancyGrid values"
    return result


def parameters_line(values: dict[str, Value]) -> str:
    """The parameters that shape the maps, in one line: cell size, kernel and filter mode,
    sensor model, clamping and change detection (if on)."""
    kernel = (
        f"paper kernel n_v {values['kernel_size']}" if values["kernel_mode"] == "paper" else "exact kernel"
    )
    clamp = f"clamp [{values['clamp_min']:g}, {values['clamp_max']:g}]" if values["clamp"] else "no clamp"
    parts = [
        f"{float(values['resolution']):g} m cells",
        f"{kernel}, sigma2 {float(values['sigma2']):g}, {values['filter_mode']} filter",
        f"p_hit {float(values['p_hit']):g}, p_miss {float(values['p_miss']):g}",
        clamp,
    ]
    if int(values["change_scans"]):
        parts.append(f"change_scans {values['change_scans']}")
    return "; ".join(parts)


def figure_title(bags: list[str], scans: int, values: dict[str, Value]) -> str:
    """Two lines: the bags and the scans integrated, then parameters_line."""
    names = ", ".join(bags[:3]) + (f" and {len(bags) - 3} more" if len(bags) > 3 else "")
    return f"{names}: {scans} scans integrated\n{parameters_line(values)}"


def write_map_files(
    out: Path, maps: FinalMaps, values: dict[str, Value], bags: list[str], scans: int
) -> list[Path]:
    """map_raw / map_filtered PGM + YAML (trinary, whatever output_mode: what map_server
    loads with unknown cells kept unknown) and maps.png (``bags`` and ``scans`` integrated
    named in its title); returns the files written."""
    written = write_map_pair(
        out,
        maps.raw_values,
        maps.filtered_values,
        maps.resolution,
        maps.origin,
        float(values["occupied_thresh"]),
        float(values["free_thresh"]),
        raw_stem="map_raw",
        filtered_stem="map_filtered",
    )
    return [*written, save(maps_figure(maps, values, bags, scans), out / "maps.png")]


def maps_figure(maps: FinalMaps, values: dict[str, Value], bags: list[str], scans: int) -> Figure:
    """maps.png: the raw beside the filtered map in metres of the maps' frame, the laser's
    paths over them, titled by figure_title."""
    return side_by_side(
        [maps.raw_values, maps.filtered_values],
        ["raw", "filtered"],
        maps.resolution,
        maps.origin,
        title=figure_title(bags, scans, values),
        paths=maps.paths,
        mode=str(values["output_mode"]),
    )


def map_summary(maps: FinalMaps) -> dict[str, Any]:
    rows, cols = maps.raw_values.shape
    return {
        "rows": rows,
        "cols": cols,
        "cells": rows * cols,
        "resolution": maps.resolution,
        "origin": [round(maps.origin[0], 9), round(maps.origin[1], 9)],
        "known_cells_raw": known_cells(maps.raw_values),
        "known_cells_filtered": known_cells(maps.filtered_values),
    }


def known_cells(values: np.ndarray) -> int:
    """Cells with a value (>= 0), counted a part of the map at a time."""
    return sum(int(np.count_nonzero(values[rows] >= 0)) for rows in row_chunks(values.shape))


def counts(counters: list[Counter[str]]) -> dict[str, int]:
    """Counters summed, as a plain sorted dict."""
    total: Counter[str] = Counter()
    for counter in counters:
        total.update(counter)
    return dict(sorted(total.items()))


def write_summary(out: Path, summary: dict[str, Any]) -> Path:
    path = out / "summary.json"
    path.write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n")
    return path


def nothing_mapped_reason(summary: dict[str, Any]) -> str:
    """Why no scan was integrated, from the summary's counts, in a few words."""
    parts = [f"{summary['scans_read']} scans read"]
    for kind in ("scans", "poses", "transforms"):
        rejected = summary.get(f"{kind}_rejected")
        if rejected:
            reasons = ", ".join(f"{reason} {count}" for reason, count in rejected.items())
            parts.append(f"{kind} rejected: {reasons}")
    return "; ".join(parts)


class Outputs:
    """The output folder of one replay: the map files and figure (``write``), then,
    once the caller has written maps.mcap, summary.json (``close``, which raises
    ReplayError when no scan was integrated). ``written_seconds`` is the time spent
    writing so far, ``written`` the files."""

    def __init__(
        self, out: Path, values: dict[str, Value], params_source: str, bags: list[str], notes: list[str]
    ):
        self.out, self.values, self.bags = out, values, bags
        self.summary: dict[str, Any] = {"parameters_from": params_source}
        self.notes = notes
        self.written: list[Path] = []
        self.written_seconds = 0.0

    def write(
        self, summary: dict[str, Any], maps: FinalMaps, truth: World | None, views: list[ScanView],
        written_seconds: float,
    ) -> None:  # fmt: skip
        """The summary of the mapping, metrics against ``truth`` (if any), the map files
        and maps.png (none of them if no scan was integrated)."""
        self.written_seconds += written_seconds
        self.summary = summary | self.summary
        summary = self.summary
        if self.notes:
            summary.setdefault("notes", []).extend(self.notes)
        if summary["scans_integrated"] == 0:
            return
        summary["map"] = map_summary(maps)
        summary["parameters"] = self.values
        summary["metrics"] = None
        if truth is not None:
            started = time.perf_counter()
            try:
                summary["metrics"] = compute_metrics(maps, truth, views)
                summary["metrics_seconds"] = round(time.perf_counter() - started, 4)
            except ValueError as error:
                summary["metrics_skipped"] = str(error)
                print(f"mrf_replay: note: no metrics against the ground truth: {error}", file=sys.stderr)
        started = time.perf_counter()
        self.written += write_map_files(self.out, maps, self.values, self.bags, summary["scans_integrated"])
        self.written_seconds += time.perf_counter() - started

    def close(self, started: float) -> dict[str, Any]:
        """Write summary.json (the writing time, the bytes written and the wall time since
        ``started``, a perf_counter) and return the summary. Raises ReplayError, after
        writing summary.json, if no scan was integrated."""
        summary = self.summary
        if summary["scans_integrated"] == 0:
            write_summary(self.out, summary)
            reason = nothing_mapped_reason(summary)
            raise ReplayError(f"no scan was integrated ({reason}); see {self.out / 'summary.json'}")
        self.written.append(self.out / "maps.mcap")
        summary["writing_seconds"] = round(self.written_seconds, 4)
        summary["output_bytes"] = sum(path.stat().st_size for path in self.written)
        summary["wall_seconds"] = round(time.perf_counter() - started, 4)
        self.written.append(write_summary(self.out, summary))
        return summary
