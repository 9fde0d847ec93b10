"""mrf_replay on recordings nobody on this team made (../shared, skipped when absent): two
real ROS 1 robot bags with their poses in TF, and a CARMEN log imported with stamps that
need repair, each mapped with one command and default options.

The replays of the guardian bag (one laser and both) and of the imported Intel log (with and
without a 1 s timeline) run in ``make real-data`` only (marker real_data); ``make test``
checks what mrf_replay plans for them (detection, frames, scan counts), and maps two lasers
of a small bag (test_replay_shapes), an imported log (test_carmen_import) and the
corridor's timeline (test_replay)."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from mrf_occupancy_ros.bags.plan import PlanOptions, plan_bag
from mrf_occupancy_ros.bags.replay import main as replay
from mrf_occupancy_ros.datasets.carmen_import import main as import_carmen
from support.paths import CONFIG, DATASETS, ROSBAGS, needs

OKAZAKI = ROSBAGS / "okazaki-urg-2018-may9-before1" / "before1.bag"
GUARDIAN = ROSBAGS / "inesc-guardian-3" / "guardian_3.bag"
INTEL = DATASETS / "intel-lab" / "intel-corrected.log.gz"
REAL_LIDAR = CONFIG / "real_lidar.yaml"
GUARDIAN_POSES = (
    "tf: odom -> base_footprint -> base_link -> laser_tilt_mount_link -> laser_tilt_link -> "
    "hokuyo_frontal_laser_link"
)


def replayed(tmp_path: Path, *args: str) -> dict:
    out = tmp_path / "out"
    assert replay([*args, "--out", str(out), "--no-progress"]) == 0
    return json.loads((out / "summary.json").read_text())


@needs(OKAZAKI)
def test_a_robot_whose_clock_is_22_s_off_maps_in_odom_and_says_why(tmp_path, capsys):
    summary = replayed(tmp_path, str(OKAZAKI))
    err = capsys.readouterr().err.splitlines()
    assert (
        err[0] == "mrf_replay: before1.bag: 770 scans on /scan; poses tf: odom -> base_link; fixed frame odom"
    )
    assert err[1] == (
        "mrf_replay: note: before1.bag: map -> odom is stamped 22.30 s behind the scans (another clock): "
        "not mapping in map (--fixed-frame map shifts it onto the scans' clock)"
    )
    assert (summary["fixed_frame"], summary["scan_topic"]) == ("odom", "/scan")
    assert summary["pose_source"] == "tf: odom -> base_link"
    assert summary["scans_integrated"] == 770 and summary["scans_rejected"] == {}
    assert summary["bags"][0]["clock_offset_s"] == pytest.approx(22.35, abs=0.05)
    shifted = plan_bag(OKAZAKI, PlanOptions(fixed_frame="map"))
    assert shifted.clock_shifts_ns["odom"] == pytest.approx(22.3e9, abs=0.05e9)


@needs(GUARDIAN)
def test_a_tracked_robot_with_two_lasers_and_a_deep_tree_is_planned_with_no_options():
    """What mrf_replay finds in the bag (the replay itself: make real-data, below)."""
    plan = plan_bag(GUARDIAN)
    assert plan.fixed_frame == "odom" and plan.scan_topics == ("/scan",) and plan.scan_count == 1036
    assert plan.pose_source == GUARDIAN_POSES and plan.scan_frames == ("hokuyo_frontal_laser_link",)
    # the fixed joints robot_state_publisher repeats on /tf never change: used as static;
    # the laser's tilt joint moves (by 1e-4 rad) and is interpolated
    timeless = {s.child for s in plan.timeless}
    assert timeless >= {
        "base_link",
        "hokuyo_back_laser_link",
        "laser_tilt_mount_link",
        "hokuyo_frontal_laser_link",
    }
    assert "laser_tilt_link" not in timeless and "base_footprint" not in timeless


@pytest.mark.real_data
@needs(GUARDIAN)
def test_a_tracked_robot_with_two_lasers_and_a_deep_tree(tmp_path):
    summary = replayed(tmp_path, str(GUARDIAN))
    assert summary["fixed_frame"] == "odom" and summary["scan_topic"] == "/scan"
    assert summary["pose_source"] == GUARDIAN_POSES
    assert summary["scans_integrated"] == 1036 and summary["scans_rejected"] == {}
    plan = plan_bag(GUARDIAN, PlanOptions(scan_topics=("/scan", "/hokuyo_back_scan")))
    assert plan.scan_frames == ("hokuyo_frontal_laser_link", "hokuyo_back_laser_link")
    both = replayed(
        tmp_path / "both", str(GUARDIAN), "--scan-topic", "/scan", "--scan-topic", "/hokuyo_back_scan"
    )
    assert both["scans_integrated"] == 1036 + 1038


@pytest.fixture(scope="module")
def intel_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    """The Intel log imported by mrf_import_carmen: (the bag, its exit code, its stderr)."""
    bag = tmp_path_factory.mktemp("intel") / "intel.bag"
    with contextlib.redirect_stderr(io.StringIO()) as stderr:
        code = import_carmen([str(INTEL), str(bag)])
    return bag, code, stderr.getvalue()


@needs(INTEL)
def test_the_intel_log_imports_with_its_stamps_repaired(intel_bag):
    bag, code, stderr = intel_bag
    assert code == 0
    assert stderr == (
        "mrf_import_carmen: note: intel-corrected.log.gz: ipc_timestamp: 4 stamps before the one before them "
        "(by 0.86 s at most) moved up\n"
    )
    plan = plan_bag(bag)  # what mrf_replay finds in it (the replays: make real-data, below)
    assert plan.scan_count == 910 and plan.pose_topic == "/pose" and plan.fixed_frame == "map"


@pytest.mark.real_data
@needs(INTEL)
def test_the_intel_log_replays_small_also_with_a_1_s_timeline(tmp_path, intel_bag):
    default = replayed(tmp_path, str(intel_bag[0]), "--params", str(REAL_LIDAR))
    assert default["scans_integrated"] == 910 and default["timeline_messages"] == 2
    assert default["output_bytes"] < 50e6
    timeline = replayed(
        tmp_path / "timeline", str(intel_bag[0]), "--params", str(REAL_LIDAR), "--timeline", "1"
    )
    assert timeline["timeline_messages"] > 1000 and timeline["output_bytes"] < 300e6
