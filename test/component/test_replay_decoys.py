"""mrf_replay with no options on bags with decoys, as recordings nobody on the team made
hold them (mrf_sim's decoy options): a navigation goal in ``map`` beside a TF tree in
``odom``, a laser in no transform, a localiser started late, a second laser; and the
one-line diagnosis when fewer than 90 % of the scans are integrated."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import PlanOptions, plan_bag
from mrf_occupancy_ros.bags.recordings import separate_recordings
from mrf_occupancy_ros.bags.replay import main
from mrf_occupancy_ros.files.params import load_params_file
from mrf_occupancy_ros.sim.cli import main as mrf_sim
from support.paths import CORRIDOR_PARAMS

VALUES = load_params_file(CORRIDOR_PARAMS)
TF_CHAIN = "tf: odom -> base_link -> laser"


def sim(path: Path, *options: str) -> Path:
    assert mrf_sim(["corridor", str(path), "--seed", "3", "--pose-type", "tf", *options]) == 0
    return path


def replayed(
    bag: Path, out: Path, capsys: pytest.CaptureFixture[str], *options: str
) -> tuple[int, list[str], dict]:
    code = main([str(bag), "--params", str(CORRIDOR_PARAMS), "--out", str(out), "--no-progress", *options])
    err = capsys.readouterr().err.splitlines()
    return code, err, json.loads((out / "summary.json").read_text())


def test_a_goal_topic_in_map_loses_to_the_tf_tree_in_odom(tmp_path, capsys):
    bag = sim(tmp_path / "goal.bag", "--ros1", "--no-localiser", "--decoy-goal")
    code, err, summary = replayed(bag, tmp_path / "out", capsys)
    assert code == 0 and summary["scans_integrated"] == 96 and summary["diagnosis"] == []
    assert err[0] == f"mrf_replay: goal.bag: 96 scans on /scan; poses {TF_CHAIN}; fixed frame odom"
    assert err[1] == (
        f"mrf_replay: note: goal.bag: not mapping in map: /pose_goal places 2 of 96 scans, {TF_CHAIN} 96 "
        "(--pose-topic /pose_goal maps with it)"
    )
    assert summary["bags"][0]["pose_candidates"] == {
        TF_CHAIN: 96,
        "topic: /odom (nav_msgs/msg/Odometry) + tf: base_link -> laser": 96,
        "topic: /pose_goal (geometry_msgs/msg/PoseStamped) + tf: base_link -> laser": 2,
    }
    code, err, summary = replayed(bag, tmp_path / "forced", capsys, "--pose-topic", "/pose_goal")
    (diagnosis,) = summary["diagnosis"]
    assert (
        code == 0
        and summary["scans_integrated"] == 2
        and diagnosis
        == (
            "goal.bag: 2/96 scans integrated: no_pose_within_tolerance 92 (/pose_goal: 2 over 7.6 s "
            "(0.131 Hz) against scans: 96 over 19.0 s (5 Hz): no poses within pose_tolerance 0.1 s; a denser "
            "pose source, or a larger pose_tolerance), scan_older_than_pose_buffer 2 (/pose_goal starts "
            "5.7 s after the first scan)"
        )
    )
    assert f"mrf_replay: {diagnosis}" in err and summary["bags"][0]["scans_placed_by_stamps"] == 2


def test_a_laser_in_no_transform_is_mounted_at_laser_xyz_and_said_so(tmp_path, capsys):
    bag = sim(tmp_path / "nomount.bag", "--ros1", "--no-localiser", "--no-laser-mount")
    plan = plan_bag(bag, PlanOptions(laser_mount=(0.15, 0.0, 0.5)))
    assert plan.summary() == (
        "nomount.bag: 96 scans on /scan; poses tf: odom -> base_link + laser_x/y/yaw; fixed frame odom; "
        "laser in no transform: mounted on base_link at laser_x/y/yaw 0.15 m, 0 m, 0.5 rad"
    )
    code, err, summary = replayed(bag, tmp_path / "out", capsys)
    assert code == 0 and summary["scans_integrated"] == 96
    assert err[0].endswith("laser in no transform: mounted on base_link at laser_x/y/yaw 0 m, 0 m, 0 rad")
    odometry = plan_bag(bag, PlanOptions(pose_topic="/odom"))
    assert odometry.pose_source == "topic: /odom (nav_msgs/msg/Odometry) + laser_x/y/yaw"
    assert odometry.remarks == (
        "laser in no transform: mounted on base_link at laser_x/y/yaw 0 m, 0 m, 0 rad",
    )


def test_a_late_localiser_still_maps_in_map_and_says_what_odom_would_add(tmp_path, capsys):
    bag = sim(tmp_path / "late", "--late-localiser", "3")
    code, err, summary = replayed(bag, tmp_path / "out", capsys)
    assert code == 0 and summary["fixed_frame"] == "map"
    assert err[0] == (
        "mrf_replay: late: 96 scans on /scan; poses tf: map -> odom -> base_link -> laser; fixed frame map; "
        "odom would place 13 more scans (--fixed-frame odom)"
    )
    (diagnosis,) = summary["diagnosis"]
    assert diagnosis == (
        "late: 83/96 scans integrated: tf_not_connected 11 (map -> odom starts 2.7 s after the first scan), "
        "scan_older_than_tf_buffer 2 (map -> odom starts 2.7 s after the first scan); "
        "--fixed-frame odom places 96"
    )
    assert f"mrf_replay: {diagnosis}" in err
    assert summary["bags"][0]["scans_placed_by_stamps"] == 83
    in_odom = map_bags([plan_bag(bag, PlanOptions(fixed_frame="odom"))], VALUES)
    assert in_odom.runs[0].stats.scans_integrated == 96


def test_a_second_laser_is_passed_over_for_scan(tmp_path):
    plan = plan_bag(sim(tmp_path / "rear", "--second-laser"))
    assert plan.scan_topics == ("/scan",) and plan.fixed_frame == "map" and plan.remarks == ()
    both = plan_bag(tmp_path / "rear", PlanOptions(scan_topics=("/scan", "/scan_rear")))
    assert both.scan_frames == ("laser", "laser_rear") and both.placed == 192
    assert map_bags([both], VALUES).runs[0].stats.scans_integrated == 192


def test_separate_recordings_in_odom_are_said_in_one_line(tmp_path):
    plan = plan_bag(sim(tmp_path / "run", "--no-localiser"))
    later = replace(
        plan, path=Path("later"), start_ns=plan.end_ns + 7200 * 10**9, end_ns=plan.end_ns + 7300 * 10**9
    )
    assert separate_recordings([plan, later]) == (
        "run, later are separate recordings mapped in odom (no shared map; start times up to 2.0 h apart): "
        "their maps overlap in a frame that means something different in each"
    )
    split = replace(plan, path=Path("next"), start_ns=plan.end_ns, end_ns=plan.end_ns + 10**10)
    assert separate_recordings([plan, split]) is None  # one recording split into files
    assert separate_recordings([replace(plan, fixed_frame="map"), replace(later, fixed_frame="map")]) is None
