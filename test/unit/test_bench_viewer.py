"""mrf_bench's Foxglove viewer (item 4's second run): the client takes every channel the
view advertises, even one added later, and counts what it gets; the ratios and the row
of the table are with over without."""

from __future__ import annotations

import time
from collections.abc import Callable

from mrf_occupancy_ros.bench import live as bench_live
from mrf_occupancy_ros.bench.main import table
from mrf_occupancy_ros.bench.viewer import ViewerClient
from mrf_occupancy_ros.view.server import LASER_SCAN, OCCUPANCY_GRID, TF_TOPIC, LiveView
from support.foxglove_client import WAIT


def wait_until(condition: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + WAIT
    while not condition():
        assert time.monotonic() < deadline, f"no {what} within {WAIT} s"
        time.sleep(0.01)


def test_the_client_takes_every_channel_and_counts_messages_and_bytes():
    view = LiveView(0, "bench", host="127.0.0.1")
    try:
        view.add_channel("/map", OCCUPANCY_GRID, latched=True)
        client = ViewerClient(view.port, WAIT)
        view.add_channel("/scan", LASER_SCAN)  # advertised after the client connected
        wait_until(lambda: view.wanted("/scan") and view.wanted(TF_TOPIC), "the subscriptions")
        for k in range(3):
            view.log("/scan", bytes(10 + k), k)
        view.log("/map", bytes(100), 3)
        wait_until(lambda: sum(client.messages.values()) == 4, "the messages")
        received = client.close()
    finally:
        view.close()
    assert received["messages"] == {"/map": 1, "/scan": 3}
    header = 1 + 4 + 8  # opcode, subscription id, log time
    assert received["bytes"] == {"/map": header + 100, "/scan": 3 * header + 10 + 11 + 12}


def test_live_and_viewed_reports_with_over_without(monkeypatch):
    plain = {key: 2.0 for key in bench_live.RATIO_KEYS} | {"scans_dropped": 0}
    viewed = {key: 3.0 for key in bench_live.RATIO_KEYS} | {"scans_dropped": 0}
    runs = iter([plain, viewed])
    monkeypatch.setattr(bench_live, "live", lambda scans, seconds, viewer=False, bars=None: next(runs))
    result = bench_live.live_and_viewed([], 1.0)
    assert result["viewer"]["ratios"] == {key: 1.5 for key in bench_live.RATIO_KEYS}
    assert result["latency_ms_p50"] == 2.0  # the run without the viewer, as before
    row = next(line for line in table(minimal_results(result)).splitlines() if "Foxglove" in line)
    assert "| 1.50, 1.50, 1.50, 1.50, 1.50, 1.50 |" in row


class Ones(dict):
    """Any measurement the table reads: 1.0."""

    def __missing__(self, key: str) -> float:
        return 1.0


def minimal_results(live: dict) -> dict:
    """What bench.main.table reads besides the live item."""
    live = Ones(live | {"scans_published": 1})
    throughput = {name: Ones() for name in ("no_clearing", "clear_on_no_return")}
    return {"throughput": throughput, "map_size": Ones(), "publishing": Ones(), "real_data": {}, "live": live}
