"""mrf_bench beside native mappers on identical scans: the C reference mapper of
``../shared/cref`` (single-threaded C99, the same per-scan work with OctoMap's rules;
built here with gcc) and OctoMap 1.10 itself (the ``octomap-python`` wheel), timed in one
run, so their ratio to ours holds whatever the machine's load. The raw maps are also
compared with the C reference's class for class (occupied / free / unknown at 0.65 / 0.25).

Scans go through the C reference's flat file (uint32 n_scans, n_beams; float64 angle_min,
angle_increment, range_max; per scan float64 x, y, theta and float32 ranges), which
``write_scan_file`` writes for any scans of one geometry. With clearing off, no-return
beams are NaN in the file (the C mapper skips them; it traces +inf to range_max, as
OctoMap's maxrange rule does and our ``clear_on_no_return``).

Each mapper inserts every scan ``repeats`` times into an empty map of the scans' extent,
and the median is taken: ours into a grid made that large first (the C mapper allocates
its grid before its clock starts), OctoMap into a fresh tree (points at z = 0, beams
without a return at range_max + 1 cm with maxrange = range_max, so they only clear).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import MapperConfig
from ..core.grid import CellBox
from ..core.mapper import OnlineMapper
from ..core.scan import LaserScan, Pose2D
from ..core.sensor_model import SensorModel

Scans = Sequence[tuple[LaserScan, Pose2D]]
P_HIT = 0.9
"""Both mappers' hit probability (l = +-2.197, the paper's)."""
OCCUPIED, FREE = 0.65, 0.25


def write_scan_file(path: Path, scans: Scans, clearing: bool) -> None:
    """The C reference's scan file of ``scans`` (one beam geometry); no-returns as +inf,
    or NaN (skipped) when not ``clearing``."""
    first = scans[0][0]
    header = np.array([len(scans), first.ranges.size], dtype=np.uint32).tobytes()
    header += np.array([first.angle_min, first.angle_increment, first.range_max], dtype=np.float64).tobytes()
    records = []
    for scan, pose in scans:
        ranges = scan.ranges.astype(np.float32)
        if not clearing:
            ranges = np.where(np.isinf(ranges) | (ranges > scan.range_max), np.float32(np.nan), ranges)
        records.append(np.array([pose.x, pose.y, pose.yaw], dtype=np.float64).tobytes() + ranges.tobytes())
    path.write_bytes(header + b"".join(records))


def read_scan_file(path: Path) -> list[tuple[LaserScan, Pose2D]]:
    """The scans of a C reference scan file (as export_scans.py writes them)."""
    data = path.read_bytes()
    count, beams = (int(v) for v in np.frombuffer(data, np.uint32, 2))
    angle_min, increment, range_max = (float(v) for v in np.frombuffer(data, np.float64, 3, 8))
    record = 24 + 4 * beams
    scans = []
    for k in range(count):
        offset = 32 + k * record
        x, y, theta = (float(v) for v in np.frombuffer(data, np.float64, 3, offset))
        ranges = np.frombuffer(data, np.float32, beams, offset + 24).copy()
        angle_max = angle_min + increment * (beams - 1)
        scans.append(
            (LaserScan(ranges, angle_min, angle_max, increment, 0.0, range_max), Pose2D(x, y, theta))
        )
    return scans


def build_reference(source: Path, workdir: Path) -> Path | None:
    """The C reference mapper compiled as its README says; None without gcc or source."""
    gcc = shutil.which("gcc")
    if gcc is None or not source.is_file():
        return None
    binary = workdir / "ref_mapper"
    command = [
        gcc,
        "-std=c99",
        "-O3",
        "-march=native",
        "-Wall",
        "-Wextra",
        "-o",
        str(binary),
        str(source),
        "-lm",
    ]
    subprocess.run(command, check=True, capture_output=True)
    return binary


def run_reference(binary: Path, scan_file: Path, resolution: float, repeats: int, prefix: Path) -> float:
    """Median seconds of the C mapper's insertion loop; its maps go to ``prefix``.*."""
    l_occ = math.log(P_HIT / (1.0 - P_HIT))
    command = [
        str(binary), str(scan_file), "-o", str(prefix), "--res", str(resolution),
        "--l-occ", repr(l_occ), "--l-free", repr(-l_occ), "--repeat", str(repeats),
    ]  # fmt: skip
    output = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    result = next(line for line in output.splitlines() if line.startswith("RESULT "))
    fields = dict(item.split("=", 1) for item in result.split()[1:] if "=" in item)
    return float(fields["time_s"])


def reference_raw(prefix: Path) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The C mapper's raw log-odds, touched cells and the global index of cell [0, 0]."""
    meta = dict(
        line.split(" ", 1) for line in Path(f"{prefix}.meta.txt").read_text().splitlines() if " " in line
    )
    width, height = int(meta["width"]), int(meta["height"])
    raw = np.fromfile(f"{prefix}.raw.f32", dtype=np.float32).reshape(height, width)
    touched = np.fromfile(f"{prefix}.touched.u8", dtype=np.uint8).reshape(height, width).astype(bool)
    return raw, touched, int(meta["ix0"]), int(meta["iy0"])


def extent(scans: Scans, resolution: float) -> CellBox:
    """Cells within range_max of any laser position (the C mapper's grid, without its border)."""
    reach = max(scan.range_max for scan, _ in scans)
    xs, ys = [p.x for _, p in scans], [p.y for _, p in scans]
    return CellBox(
        math.floor((min(xs) - reach) / resolution), math.floor((min(ys) - reach) / resolution),
        math.floor((max(xs) + reach) / resolution) + 1, math.floor((max(ys) + reach) / resolution) + 1,
    )  # fmt: skip


def ours(scans: Scans, resolution: float, clearing: bool, repeats: int) -> tuple[float, OnlineMapper]:
    """Median seconds of our per-scan update (raw and filtered) of every scan, and the map."""
    sensor = SensorModel(p_hit=P_HIT, p_miss=1.0 - P_HIT, clear_on_no_return=clearing)
    config = MapperConfig(resolution=resolution, sensor=sensor, max_cells=400_000_000)
    times, mapper = [], None
    for _ in range(repeats):
        mapper = OnlineMapper(config)
        mapper.grid.ensure(extent(scans, resolution).dilated(mapper.margin))
        started = time.perf_counter()
        for scan, pose in scans:
            mapper.insert_scan(scan, pose)
        times.append(time.perf_counter() - started)
    assert mapper is not None
    return float(np.median(times)), mapper


def octomap_seconds(scans: Scans, resolution: float, clearing: bool, repeats: int) -> float | None:
    """Median seconds of OctoMap's insertPointCloud of every scan; None without the wheel."""
    try:
        import octomap
    except ImportError:
        return None
    clouds = []
    for scan, pose in scans:
        ranges = scan.ranges.astype(np.float64)
        angles = pose.yaw + scan.angle_min + scan.angle_increment * np.arange(ranges.size)
        no_return = np.isinf(ranges) | (ranges > scan.range_max)
        keep = np.isfinite(ranges) & (ranges >= scan.range_min) & ~no_return
        keep |= no_return & clearing
        reach = np.where(no_return, scan.range_max + 0.01, ranges)[keep]
        points = np.stack(
            [pose.x + reach * np.cos(angles[keep]), pose.y + reach * np.sin(angles[keep])], axis=1
        )
        clouds.append((np.column_stack([points, np.zeros(len(points))]), np.array([pose.x, pose.y, 0.0])))
    times = []
    for _ in range(repeats):
        tree = octomap.OcTree(resolution)
        started = time.perf_counter()
        for points, origin in clouds:
            tree.insertPointCloud(points, origin, maxrange=scans[0][0].range_max)
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def class_agreement(mapper: OnlineMapper, raw: np.ndarray, touched: np.ndarray, ix0: int, iy0: int) -> float:
    """Share of the cells known to either map that both classify alike (p > 0.65 occupied,
    p < 0.25 free, else unknown), on the global lattice."""
    x0 = round(mapper.origin[0] / mapper.resolution) - ix0
    y0 = round(mapper.origin[1] / mapper.resolution) - iy0
    rows, cols = mapper.shape
    theirs = np.zeros(raw.shape, dtype=np.int8)  # 0 unknown, 1 free, 2 occupied
    theirs[touched & (raw < np.log(FREE / (1 - FREE)))] = 1
    theirs[touched & (raw > np.log(OCCUPIED / (1 - OCCUPIED)))] = 2
    mine = np.zeros(raw.shape, dtype=np.int8)
    values = mapper.raw_values
    window = (
        slice(max(y0, 0), min(y0 + rows, raw.shape[0])),
        slice(max(x0, 0), min(x0 + cols, raw.shape[1])),
    )
    part = values[window[0].start - y0 : window[0].stop - y0, window[1].start - x0 : window[1].stop - x0]
    mine[window] = np.select([part == 100, part == 0], [2, 1], 0)
    known = (mine > 0) | (theirs > 0) | touched
    return float(np.mean(mine[known] == theirs[known]))


def compare(scans: Scans, name: str, cref: Path, resolution: float, repeats: int) -> dict[str, Any]:
    """Item 7 on one workload, clearing off and on: seconds and scans/s of ours, the C
    reference and OctoMap, the ratios, and the raw maps' agreement with the C reference."""
    results: dict[str, Any] = {"scans": len(scans), "beams": int(scans[0][0].ranges.size)}
    with tempfile.TemporaryDirectory() as work:
        workdir = Path(work)
        binary = build_reference(cref, workdir)
        for clearing in (False, True):
            key = "clear_on_no_return" if clearing else "no_clearing"
            mine, mapper = ours(scans, resolution, clearing, repeats)
            item: dict[str, Any] = {"ours_s": round(mine, 4), "ours_scans_per_s": round(len(scans) / mine, 1)}
            if binary is not None:
                scan_file = workdir / f"{name}_{key}.bin"
                write_scan_file(scan_file, scans, clearing)
                reference = run_reference(binary, scan_file, resolution, repeats, workdir / key)
                item |= {
                    "reference_s": round(reference, 4),
                    "reference_scans_per_s": round(len(scans) / reference, 1),
                    "ratio_to_reference": round(reference / mine, 3),
                    "raw_class_agreement": round(class_agreement(mapper, *reference_raw(workdir / key)), 5),
                }
            octo = octomap_seconds(scans, resolution, clearing, max(1, repeats // 3))
            if octo is not None:
                item |= {"octomap_s": round(octo, 4), "ratio_to_octomap": round(octo / mine, 2)}
            results[key] = item
    return results


def intel_x6(log: Path, exporter: Path, workdir: Path) -> list[tuple[LaserScan, Pose2D]] | None:
    """The Intel lab log upsampled to 1075 beams by the C reference's own exporter (the
    scans the issue compares), or None without the log or the exporter."""
    if not (log.is_file() and exporter.is_file()):
        return None
    target = workdir / "intel_x6.bin"
    command = [sys.executable, str(exporter), str(log), str(target), "--range-max", "30", "--upsample", "6"]
    subprocess.run(command, check=True, capture_output=True)
    return read_scan_file(target)
