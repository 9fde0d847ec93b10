"""mrf_bench's user-path item: mapping as a user runs it, beside the C reference, in one run.

Each workload's scans go into a rosbag2 (mcap: /scan LaserScan, /pose PoseStamped of the
laser in map, 10 Hz) and into the C reference's scan file. ``mrf_replay BAG`` runs in a
fresh process, as a user starts it, and the C mapper on the same scans right after it,
``repeats`` times in turn; the medians give the ratio of mrf_replay's mapping_seconds (its
summary.json: reading, decoding and pairing the messages and integrating every scan) to
the C mapper's insertion loop. Also kept: the whole run to exit (process wall time, against
mapping_seconds), the seconds mapping waited for numba, the peak resident memory of the
process (``os.wait4``) per map cell, and the raw maps' class agreement with the C
reference. Parameters: l = +-2.197 (p_hit 0.9, p_miss 0.1), no-return clearing on, 0.05 m.

Workloads: the Intel lab log (910 scans x 180 beams to 30 m, by the C reference's own
exporter), the same upsampled to 1075 beams, and the simulated campus (bench.campus: long
beams, a map of some 85 M cells).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..bags.writer import BagWriter
from ..files.map_io import read_map
from .campus import campus_scans
from .native import P_HIT, Scans, build_reference, read_scan_file, run_reference, write_scan_file

SCAN_PERIOD_NS = 100_000_000
FIRST_STAMP_NS = 1_000_000_000
OCCUPIED, FREE = 0.65, 0.25


def write_bag(path: Path, scans: Scans) -> None:
    """A bag of the scans at 10 Hz, each after a PoseStamped of its laser pose in map."""
    with BagWriter(path, "mcap") as bag:
        for k, (scan, pose) in enumerate(scans):
            stamp = FIRST_STAMP_NS + k * SCAN_PERIOD_NS
            bag.write_pose("/pose", stamp, "map", pose.x, pose.y, pose.yaw)
            bag.write_scan(
                "/scan", stamp, "laser", scan.ranges, angle_min=scan.angle_min,
                angle_increment=scan.angle_increment, range_min=scan.range_min, range_max=scan.range_max,
            )  # fmt: skip


def write_params(path: Path) -> None:
    """The parameters both mappers share (the rest at the node's defaults)."""
    values = {
        "p_hit": P_HIT, "p_miss": round(1.0 - P_HIT, 12), "clear_on_no_return": True,
        "resolution": 0.05, "max_cells": 400_000_000,
    }  # fmt: skip
    lines = ["mrf_mapper:", "  ros__parameters:", *(f"    {k}: {json.dumps(v)}" for k, v in values.items())]
    path.write_text("\n".join(lines) + "\n")


def replay_once(bag: Path, params: Path, out: Path) -> dict[str, Any]:
    """mrf_replay of ``bag`` in a fresh process: its summary, wall time and peak memory."""
    command = [sys.executable, "-m", "mrf_occupancy_ros.bags.replay", str(bag), "--params", str(params)]
    command += ["--out", str(out), "--no-progress"]
    started = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - started
    stderr = process.stderr.read().decode() if process.stderr else ""
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise RuntimeError(f"mrf_replay failed: {stderr.strip().splitlines()[-1:]}")
    summary = json.loads((out / "summary.json").read_text())
    return {"summary": summary, "process_seconds": wall, "peak_bytes": usage.ru_maxrss * 1024}


def class_agreement(out: Path, prefix: Path) -> float:
    """Share of the cells known to either raw map that both classify alike (the C mapper's
    log-odds at 0.65 / 0.25, ours as map_raw.yaml gives them), on the global lattice."""
    ours = read_map(out / "map_raw.yaml")
    lines = Path(f"{prefix}.meta.txt").read_text().splitlines()
    meta = dict(line.split(" ", 1) for line in lines if " " in line)
    width, height = int(meta["width"]), int(meta["height"])
    raw = np.fromfile(f"{prefix}.raw.f32", dtype=np.float32).reshape(height, width)
    touched = np.fromfile(f"{prefix}.touched.u8", dtype=np.uint8).reshape(height, width).astype(bool)
    theirs = np.zeros(raw.shape, dtype=np.int8)
    theirs[touched & (raw < math.log(FREE / (1 - FREE)))] = 1
    theirs[touched & (raw > math.log(OCCUPIED / (1 - OCCUPIED)))] = 2
    x0 = round(ours.origin[0] / ours.resolution) - int(meta["ix0"])
    y0 = round(ours.origin[1] / ours.resolution) - int(meta["iy0"])
    rows, cols = ours.values.shape
    mine = np.zeros(raw.shape, dtype=np.int8)
    window = (slice(max(y0, 0), min(y0 + rows, height)), slice(max(x0, 0), min(x0 + cols, width)))
    part = ours.values[window[0].start - y0 : window[0].stop - y0, window[1].start - x0 : window[1].stop - x0]
    mine[window] = np.select([part == 100, part == 0], [2, 1], 0)
    known = (mine > 0) | (theirs > 0) | touched
    return float(np.mean(mine[known] == theirs[known]))


def measure(name: str, scans: Scans, binary: Path | None, repeats: int, work: Path) -> dict[str, Any]:
    """One workload: mrf_replay and the C reference in turn, ``repeats`` times."""
    bag, params, scan_file = work / f"{name}_bag", work / "params.yaml", work / f"{name}.bin"
    write_bag(bag, scans)
    write_params(params)
    write_scan_file(scan_file, scans, clearing=True)
    runs, reference = [], []
    for _ in range(repeats):
        runs.append(replay_once(bag, params, work / f"{name}_out"))
        if binary is not None:
            reference.append(run_reference(binary, scan_file, 0.05, 1, work / name))
    mapping = float(np.median([run["summary"]["mapping_seconds"] for run in runs]))
    process = float(np.median([run["process_seconds"] for run in runs]))
    last = runs[-1]["summary"]
    cells = last["map"]["cells"]
    peak = max(run["peak_bytes"] for run in runs)
    item: dict[str, Any] = {
        "scans": len(scans), "beams": int(scans[0][0].ranges.size), "map_cells": cells,
        "mapping_s": round(mapping, 4), "process_s": round(process, 4),
        "whole_run_to_mapping": round(process / mapping, 2),
        "kernel_wait_s": _median(runs, lambda summary: summary["engine"]["kernel_wait_seconds"]),
        "writing_s": _median(runs, lambda summary: summary["writing_seconds"]),
        "peak_bytes_per_cell": round(peak / cells, 2), "compiled_scans": last["engine"]["compiled_scans"],
    }  # fmt: skip
    if reference:
        median = float(np.median(reference))
        item |= {
            "reference_s": round(median, 4),
            "ratio_to_reference": round(mapping / median, 3),
            "raw_class_agreement": round(class_agreement(work / f"{name}_out", work / name), 5),
        }
    return item


def _median(runs: list[dict[str, Any]], value: Callable[[dict[str, Any]], float]) -> float:
    return round(float(np.median([value(run["summary"]) for run in runs])), 4)


def workloads(datasets: Path, exporter: Path, work: Path, campus: int) -> dict[str, Scans]:
    """The Intel lab log at 180 and 1075 beams (with the log and the exporter) and
    ``campus`` scans of the simulated campus (0: none)."""
    found: dict[str, Scans] = {}
    log = datasets / "intel-lab" / "intel-corrected.log.gz"
    if log.is_file() and exporter.is_file():
        for name, extra in (("intel", []), ("intel_x6", ["--upsample", "6"])):
            target = work / f"{name}_export.bin"
            command = [sys.executable, str(exporter), str(log), str(target), "--range-max", "30", *extra]
            subprocess.run(command, check=True, capture_output=True)
            found[name] = read_scan_file(target)
    if campus:
        found["campus"] = campus_scans(campus)
    return found


def run(datasets: Path, cref: Path, repeats: int, campus: int, log: Callable[[str], None]) -> dict[str, Any]:
    """The item on every workload there is; {} when none is."""
    results: dict[str, Any] = {}
    work = Path(tempfile.mkdtemp(prefix="mrf_user_path_"))
    try:
        binary = build_reference(cref / "ref_mapper.c", work)
        for name, scans in workloads(datasets, cref / "export_scans.py", work, campus).items():
            log(f"   {name}: {len(scans)} scans x {scans[0][0].ranges.size} beams ...")
            results[name] = measure(name, scans, binary, repeats, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return results


def table_rows(results: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The README performance table's first rows."""
    targets = {"intel": "<= 1.5", "intel_x6": "<= 1.0", "campus": "<= 1.0"}
    rows = []
    for name, item in results.items():
        cells = item["map_cells"] / 1e6
        label = f"{name}, {item['scans']} scans x {item['beams']} beams, {cells:.1f} M cells"
        if "ratio_to_reference" in item:
            rows.append((
                f"U. mrf_replay mapping_seconds / C reference ({label})",
                f"{item['mapping_s']:.2f} s / {item['reference_s']:.2f} s "
                f"(ratio {item['ratio_to_reference']:.2f}; "
                f"raw classes agree on {100 * item['raw_class_agreement']:.2f} %)",
                f"{targets.get(name, '')}, agree >= 99.5 %",
            ))  # fmt: skip
        rows.append((
            f"U. whole run to exit / mapping_seconds ({name})",
            f"{item['process_s']:.2f} s / {item['mapping_s']:.2f} s = {item['whole_run_to_mapping']:.2f} "
            f"(numba wait {item['kernel_wait_s']:.2f} s, writing {item['writing_s']:.2f} s)",
            "<= 1.2",
        ))  # fmt: skip
        memory = f"{item['peak_bytes_per_cell']:.1f}"
        rows.append((f"U. peak memory, bytes per map cell ({name})", memory, "<= 12"))
    return rows
