"""``mrf_import_carmen``: convert a CARMEN laser log into a rosbag2.

    mrf_import_carmen LOG[.gz] OUT_BAG [--storage mcap|sqlite3] [--no-return-above M] [--no-progress]

Each laser line becomes ``/scan`` (sensor_msgs/LaserScan, frame ``laser``, the log's field
of view, stamps from the log) and ``/pose`` (geometry_msgs/PoseStamped of the laser, frame
``map``, the same stamp, logged 1 ns before its scan so a reader meets it first). The
pose is the laser's own, so replay with laser_x = laser_y = laser_yaw = 0. No-return
readings become +inf (REP 117). Malformed lines are counted and reported, never fatal;
stamps that ROS time cannot hold are replaced as carmen.choose_stamps says, in one line.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from ..bags.typestore import pose_stamped
from ..bags.writer import STORAGES, BagWriter
from ..errors import BagError, CarmenError
from .carmen import CarmenLog, parse_log, read_lines

NS = 1_000_000_000


@dataclass(frozen=True)
class ImportResult:
    scans: int
    malformed: int
    no_return_readings: int
    no_return_above: float


def import_log(
    log: CarmenLog, out: str | Path, storage: str = "mcap", source: str = "", progress: bool = False
) -> ImportResult:
    """Write the scans and laser poses of ``log`` to the new bag ``out``; raises BagError.
    With ``progress``, a bar of the scans written (count, rate, time left) goes to stderr.

    The bag is written beside ``out`` and renamed into place when complete, so a failed
    import leaves nothing behind.
    """
    out = Path(out)
    staging = out.with_name(f".{out.name}.partial")
    shutil.rmtree(staging, ignore_errors=True)
    custom = {"mrf_import_carmen": source} if source else None
    try:
        with BagWriter(staging, storage, custom_data=custom) as bag:
            for scan in tqdm(log.scans, unit="scan", file=sys.stderr, disable=not progress):
                stamp = round(scan.stamp * NS)
                pose = scan.laser_pose
                bag.write(
                    "/pose", pose_stamped(stamp, "map", pose.x, pose.y, pose.yaw), log_time_ns=stamp - 1
                )
                bag.write_scan(
                    "/scan",
                    stamp,
                    "laser",
                    scan.ranges,
                    angle_min=scan.angle_min,
                    angle_increment=scan.angle_increment,
                    range_min=0.0,
                    range_max=scan.range_max,
                )
        os.replace(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return ImportResult(len(log.scans), log.malformed, log.no_return_readings, log.no_return_above)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mrf_import_carmen", description=__doc__.split("\n\n")[0])
    parser.add_argument("log", type=Path, help="CARMEN log, plain or gzip-compressed")
    parser.add_argument("out", type=Path, help="rosbag2 directory to create")
    parser.add_argument("--storage", choices=sorted(STORAGES), default="mcap")
    parser.add_argument(
        "--no-return-above",
        type=float,
        metavar="M",
        help="readings above M metres are no-return (default: the log's largest reading)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    args = parser.parse_args(argv)
    try:
        if args.out.exists():
            raise BagError(f"{args.out} already exists")
        log = parse_log(read_lines(args.log), args.no_return_above)
        if not log.scans:
            raise CarmenError(f"{args.log} has no usable laser lines")
        progress = sys.stderr.isatty() and not args.no_progress
        result = import_log(log, args.out, args.storage, source=args.log.name, progress=progress)
    except (CarmenError, BagError, OSError) as error:
        print(f"mrf_import_carmen: {args.log}: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mrf_import_carmen: interrupted", file=sys.stderr)
        return 130
    if log.stamp_note:
        print(f"mrf_import_carmen: note: {args.log.name}: {log.stamp_note}", file=sys.stderr)
    print(
        f"{result.scans} scans written to {args.out}; {result.malformed} malformed lines skipped; "
        f"{result.no_return_readings} readings above {result.no_return_above:.2f} m are no-return"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
