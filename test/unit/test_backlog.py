"""The node's InputBacklog: behind while the messages it takes had sat queued longer than
its threshold, caught up at a poll tick with none taken since the last one."""

from __future__ import annotations

import pytest

from mrf_occupancy_ros.ros.backlog import InputBacklog

NOW = 1_800_000_000_000_000_000


def test_behind_while_messages_taken_had_sat_queued_and_caught_up_when_none_come():
    backlog = InputBacklog(behind_after=0.05)
    backlog.taken({"received_timestamp": NOW - 2_000_000_000}, NOW)  # 2 s in the queue
    assert backlog.behind and backlog.lag == pytest.approx(2.0)
    assert backlog.tick()  # one was taken since the last tick: still behind
    backlog.taken({"received_timestamp": NOW - 400_000_000}, NOW)
    assert backlog.tick() and backlog.lag == pytest.approx(0.4)
    assert not backlog.tick()  # a tick with nothing taken: the queues are drained
    assert backlog.lag == pytest.approx(0.4)  # the last one's, for diagnostics
    backlog.taken({"received_timestamp": NOW - 10_000_000}, NOW)  # 10 ms: on time
    assert not backlog.behind and not backlog.tick()


@pytest.mark.parametrize(
    "info",
    [{}, {"received_timestamp": 0}, {"received_timestamp": None}, {"received_timestamp": NOW + 10**9}],
    ids=["no receipt time", "zero", "None", "after now (a clock step)"],
)
def test_a_message_without_a_usable_receipt_time_is_on_time(info):
    backlog = InputBacklog(behind_after=0.05)
    backlog.taken(info, NOW)
    assert backlog.lag == 0.0 and not backlog.behind
