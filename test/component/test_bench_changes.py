"""mrf_bench item 8 at a tiny size: a changing room after 30 scans of history, accumulation
against change detection, on the same simulated scans."""

import pytest

from mrf_occupancy_ros.bench import change_scenes, changes
from mrf_occupancy_ros.files.params import defaults


@pytest.fixture(scope="module")
def room() -> change_scenes.Recording:
    return change_scenes.room_recording(30)


def test_history_scans_repeat_and_the_change_comes_after_them(room):
    assert room.times.size == 30 + change_scenes.SCANS_AFTER
    assert room.world.change_times() == (pytest.approx(room.times[29] + 0.05),)
    assert (room.ranges[:30] > 0).any() and room.poses[0] != room.poses[29]


def test_detection_shows_each_change_within_change_scans(room):
    values = defaults() | {"change_scans": 3}
    modes = changes.modes(values, sweep=(3, 5))
    assert list(modes) == ["accumulate", "clamp", "detect 3", "detect 5"]
    assert [modes[name]["change_scans"] for name in modes] == [0, 0, 3, 5]
    mapped = []
    detect = changes.adaptation(room, 30, modes["detect 3"], mapped.append)
    assert sum(mapped) == room.times.size  # what item 8's bar counts
    accumulate = changes.adaptation(room, 30, modes["accumulate"])
    for kind in changes.CHANGE_KINDS:
        assert detect[kind]["cells"] >= 18  # the closed door: its 18-cell face
    # change_scans observing scans, one more where the first saw a change's cells only in part
    assert detect["removed box"]["raw"] <= 4 and detect["closed door"]["raw"] <= 4
    assert detect["changed_cells"] > 100 and accumulate["changed_cells"] == 0
    # 30 scans of evidence take accumulation longer than 3 contradicting ones.
    assert (accumulate["removed box"]["raw"] or change_scenes.SCANS_AFTER + 1) > detect["removed box"]["raw"]
    people = {"crossed_cells": 10, "raw_occupied_share": 0.005, "filtered_occupied_share": 0.0}
    item = {"adaptation": {"30": detect}, "people": people, "cost_ratio": 1.05}
    rows = changes.table_rows({"histories": [30], "x.yaml": {"accumulate": item}})
    assert [row[0] for row in rows] == [
        "8. x.yaml, accumulate, 30 scans of history: scans to show",
        "8. x.yaml, accumulate: people's cells occupied 20 scans on",
        "8. x.yaml, accumulate: cost per scan, ratio to accumulation",
    ]
    assert rows[1][1] == "0.50 % / 0.00 %" and rows[2][1] == "1.05"


def test_cost_ratios_time_every_variant_on_the_same_scans(room):
    scans = [(room.scan(i), room.poses[i]) for i in range(10)]
    variants = {"a": defaults(), "b": defaults() | {"change_scans": 3}, "c": defaults()}
    mapped = []
    ratios = changes.cost_ratios(scans, variants, rounds=1, advance=mapped.append)
    assert sum(mapped) == 10 * 3  # what item 8's bar counts
    assert list(ratios) == ["a", "b", "c"] and ratios["a"] == 1.0
    assert all(0.2 < ratio < 5.0 for ratio in ratios.values())
