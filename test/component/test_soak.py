"""Soak: the installed mrf_mapper under a 40 Hz stream of 1081-beam scans (and poses at the
same stamps) touring the simulated office, for MRF_SOAK_SECONDS (default 600) seconds, with
its state autosaved every 30 s. Selected by ``-m soak`` only (``make soak``).

Every interval the node's resident memory (VmRSS of its process) and its diagnostics
(scans counted, per-scan integration time p50 / p99 over its last 1000 scans, map size)
are printed. Flat means: RSS after the warm-up grows by less than 10 %, and the p99 at the
end is less than twice the p99 at the end of the first minute (or third, if shorter).
"""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import LaserScan

from mrf_occupancy_ros.core.config import MapperConfig
from mrf_occupancy_ros.core.scan import LaserScan as CoreScan
from mrf_occupancy_ros.files.state import load_state
from mrf_occupancy_ros.sim.lidar import Lidar, measure
from mrf_occupancy_ros.sim.worlds import office
from support.dds import Harness, next_domain_id, ros_context
from support.node_process import mapper_process, params_file, wait_exit
from support.ros_messages import header, laser_scan, pose_stamped, quaternion, time_from_ns

pytestmark = [pytest.mark.soak, pytest.mark.dds]

DURATION = float(os.environ.get("MRF_SOAK_SECONDS", "600"))
RATE = 40.0
"""Scans (and poses) per second."""
TOUR_SCANS = 400
"""Distinct scans, 10 s of the office tour, driven forwards and back again and again."""
LIDAR = Lidar(
    angle_min=-0.75 * math.pi,
    angle_increment=math.radians(0.25),
    count=1081,
    range_min=0.06,
    range_max=10.0,
    noise_std=0.01,
    dropout_rate=0.01,
)  # a Hokuyo UST-10LX: 270 degrees in 1081 steps at 40 Hz
WARM_UP = min(60.0, DURATION / 4.0)
FIRST_WINDOW = min(60.0, DURATION / 3.0)
SAMPLE_EVERY = max(5.0, DURATION / 20.0)


@pytest.fixture(autouse=True)
def only_when_selected(request: pytest.FixtureRequest) -> None:
    if "soak" not in (request.config.option.markexpr or ""):
        pytest.skip("a soak test: run it with `make soak` (pytest -m soak)")


def rss_kib(pid: int) -> int:
    """Resident set size of a process (kiB), from /proc/<pid>/status."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for process {pid}")


def tour() -> tuple[list[tuple[float, float, float]], list[np.ndarray]]:
    """Laser poses and ranges of TOUR_SCANS scans along the office tour, 1 / RATE s apart."""
    world, trajectory = office()
    rng = np.random.default_rng(40)
    xs, ys, yaws = trajectory.pose_at(np.arange(TOUR_SCANS) / RATE)
    poses = [(float(x), float(y), float(yaw)) for x, y, yaw in zip(xs, ys, yaws, strict=True)]
    return poses, [measure(LIDAR, world, *pose, rng) for pose in poses]


def messages(stamp_ns: int, pose: tuple[float, float, float], ranges: np.ndarray) -> tuple[Any, LaserScan]:
    stamp = time_from_ns(stamp_ns)
    x, y, yaw = pose
    angle_max = LIDAR.angle_min + LIDAR.angle_increment * (LIDAR.count - 1)
    scan = CoreScan(
        ranges, LIDAR.angle_min, angle_max, LIDAR.angle_increment, LIDAR.range_min, LIDAR.range_max
    )
    pose_msg = pose_stamped(header(stamp, "map"), x, y, orientation=quaternion(yaw))
    return pose_msg, laser_scan(header(stamp, "laser"), scan)


def test_memory_and_per_scan_time_stay_flat_under_a_40_hz_stream(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    poses, scans = tour()
    cycle = [*range(TOUR_SCANS), *range(TOUR_SCANS - 2, 0, -1)]  # forwards and back
    state_path = tmp_path / "soak.mrfstate"
    path = params_file(
        tmp_path,
        resolution=0.05,
        publish_period=1.0,
        diagnostics_period=1.0,
        state_path=str(state_path),
        autosave_period=30.0,
    )
    domain_id = next_domain_id()
    samples: list[dict[str, float]] = []

    def report(line: str) -> None:
        with capsys.disabled():
            print(line, flush=True)

    node = mapper_process(domain_id, tmp_path / "node.log", "--params-file", str(path))
    with ros_context(domain_id) as context, node as process:
        harness = Harness(context)
        try:
            diagnostics = harness.node_diagnostics()
            pose_publisher = harness.publisher(PoseStamped, "pose")
            scan_publisher = harness.publisher(LaserScan, "scan")
            harness.spin_for(1.0)  # the node's best-effort scan reader matches the writer

            def values() -> dict[str, str]:
                return {pair.key: pair.value for pair in diagnostics.latest.status[0].values}

            def sample(elapsed: float, sent: int) -> None:
                now = values()
                row = {
                    "t_s": elapsed,
                    "sent": sent,
                    "rss_mib": rss_kib(process.pid) / 1024.0,
                    **{
                        key: float(now[key])
                        for key in ("scans_received", "scans_integrated", "scans_rejected")
                    },
                    "p50_ms": float(now["integration_time_p50_ms"]),
                    "p99_ms": float(now["integration_time_p99_ms"]),
                    "map_cells": float(now["map_cells"]),
                    "map_mib": float(now["map_bytes"]) / 2**20,
                }
                samples.append(row)
                report(
                    f"soak t={elapsed:6.1f} s  sent {sent:6d}  integrated {row['scans_integrated']:7.0f}  "
                    f"rejected {row['scans_rejected']:4.0f}  RSS {row['rss_mib']:7.1f} MiB  "
                    f"p50 {row['p50_ms']:6.3f} ms  p99 {row['p99_ms']:6.3f} ms  "
                    f"map {row['map_cells']:8.0f} cells {row['map_mib']:5.2f} MiB"
                )

            start = time.monotonic()
            next_scan, next_sample, sent = start, start + SAMPLE_EVERY, 0
            while (now := time.monotonic()) < start + DURATION:
                if now >= next_scan:
                    index = cycle[sent % len(cycle)]
                    pose_msg, scan = messages(time.time_ns(), poses[index], scans[index])
                    pose_publisher.publish(pose_msg)
                    scan_publisher.publish(scan)
                    sent += 1
                    next_scan += 1.0 / RATE
                if now >= next_sample:
                    sample(now - start, sent)
                    next_sample += SAMPLE_EVERY
                harness.executor.spin_once(timeout_sec=max(0.0, min(next_scan - time.monotonic(), 0.005)))
            done = len(diagnostics.messages)
            harness.spin_until(lambda: len(diagnostics.messages) > done + 1, "the last diagnostics")
            sample(time.monotonic() - start, sent)
        finally:
            harness.close()
        process.send_signal(signal.SIGTERM)
        assert wait_exit(process) == 0

    last = samples[-1]
    baseline = next(row for row in samples if row["t_s"] >= WARM_UP)
    first = next(row for row in samples if row["t_s"] >= FIRST_WINDOW)
    growth = last["rss_mib"] / baseline["rss_mib"] - 1.0
    report(
        f"soak summary: {last['sent']:.0f} scans sent in {last['t_s']:.0f} s, {last['scans_integrated']:.0f} "
        f"integrated; RSS {baseline['rss_mib']:.1f} MiB after {baseline['t_s']:.0f} s warm-up -> "
        f"{last['rss_mib']:.1f} MiB ({100 * growth:+.1f} %); p99 {first['p99_ms']:.3f} ms at "
        f"{first['t_s']:.0f} s -> {last['p99_ms']:.3f} ms"
    )
    assert last["scans_integrated"] >= 0.99 * last["sent"], "the node fell behind or lost scans"
    assert last["scans_rejected"] <= 0.01 * last["sent"]
    assert growth < 0.10, f"memory grew {100 * growth:.1f} % after the warm-up"
    assert last["p99_ms"] < 2.0 * first["p99_ms"], "per-scan time grew"
    log = (tmp_path / "node.log").read_text()
    assert "Traceback" not in log and "internal error" not in log, log
    saved = load_state(state_path, MapperConfig(resolution=0.05))
    assert saved.grid.box.cells == last["map_cells"], "the state saved at shutdown holds the whole map"
