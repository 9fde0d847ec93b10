"""A Foxglove WebSocket client for the live view's tests: websockets' sync client on the
``foxglove.sdk.v1`` subprotocol, reading in a thread of its own. It keeps serverInfo,
the advertised channels by topic, and every messageData frame (opcode 0x01, uint32 LE
subscription id, uint64 LE log time, payload) by topic, in order."""

from __future__ import annotations

import json
import struct
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from mrf_occupancy_ros.bags.typestore import TYPESTORE
from mrf_occupancy_ros.bench.viewer import MESSAGE_DATA, SUBPROTOCOL, free_port

__all__ = ["FoxgloveClient", "decode", "free_port"]

HEADER = struct.Struct("<BIQ")
WAIT = 15.0


def decode(channel: dict[str, Any], payload: bytes) -> Any:
    """A CDR payload of ``channel`` as a rosbags message of its schema's type."""
    return TYPESTORE.deserialize_cdr(payload, channel["schemaName"])


class FoxgloveClient:
    """Connected to ``ws://127.0.0.1:port`` (retried until the server listens, within
    ``timeout`` s, failing early if ``alive()`` turns False)."""

    def __init__(self, port: int, timeout: float = WAIT, alive: Callable[[], bool] = lambda: True):
        deadline = time.monotonic() + timeout
        while True:
            try:
                self._ws: ClientConnection = connect(
                    f"ws://127.0.0.1:{port}",
                    subprotocols=[SUBPROTOCOL],
                    open_timeout=2.0,
                    max_size=None,
                    legacy=True,
                )
                break
            except (OSError, TimeoutError):
                assert alive(), "the server's process ended before it listened"
                assert time.monotonic() < deadline, f"no server on port {port} within {timeout} s"
                time.sleep(0.05)
        self._lock = threading.Lock()
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self._subscribed: dict[int, str] = {}
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for frame in self._ws:
                if isinstance(frame, str):
                    self._on_json(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    _, subscription, log_time = HEADER.unpack_from(frame)
                    with self._lock:
                        topic = self._subscribed[subscription]
                        self.messages.setdefault(topic, []).append((log_time, bytes(frame[HEADER.size :])))
        except ConnectionClosed:
            pass
        finally:
            self.closed.set()

    def _on_json(self, message: dict[str, Any]) -> None:
        with self._lock:
            if message["op"] == "serverInfo":
                self.server_info = message
            elif message["op"] == "advertise":
                self.channels.update({channel["topic"]: channel for channel in message["channels"]})

    def wait(self, condition: Callable[[], bool], what: str, timeout: float = WAIT) -> None:
        """Until ``condition()``; fails the test after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f"timed out after {timeout} s waiting for {what}"
            time.sleep(0.01)

    def subscribe(self, topics: Iterable[str]) -> None:
        """Subscribe to ``topics`` (advertised already)."""
        topics = list(topics)
        self.wait(lambda: all(topic in self.channels for topic in topics), f"the channels {topics}")
        subscriptions = []
        with self._lock:
            for topic in topics:
                subscription = len(self._subscribed) + 1
                self._subscribed[subscription] = topic
                subscriptions.append({"id": subscription, "channelId": self.channels[topic]["id"]})
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        """(log time ns, payload) of every message on ``topic`` so far."""
        with self._lock:
            return list(self.messages.get(topic, []))

    def decode(self, topic: str, message: tuple[int, bytes]) -> Any:
        """A (log time, payload) of ``topic``, decoded."""
        return decode(self.channels[topic], message[1])

    def latest(self, topic: str) -> Any:
        """The newest message on ``topic``, decoded."""
        return self.decode(topic, self.received(topic)[-1])

    def close(self) -> None:
        self._ws.close()
        self._thread.join(timeout=WAIT)
