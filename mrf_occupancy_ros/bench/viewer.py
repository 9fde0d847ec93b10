"""A stand-in for the Foxglove app in mrf_bench's live item: a WebSocket client (the
``websockets`` package, subprotocol ``foxglove.sdk.v1``) subscribed to every channel the
node's live view advertises, in a thread of its own, counting the messages and bytes it
receives by topic (it decodes nothing, as a fast app would not block the server)."""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from collections import Counter
from typing import Any

from ..errors import LiveError

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
SUBSCRIPTION = struct.Struct("<I")


def free_port() -> int:
    """A TCP port free now (the OS's choice)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class ViewerClient:
    """Subscribed to everything the server on ``port`` advertises, until ``close``."""

    def __init__(self, port: int, timeout: float):
        from websockets.sync.client import connect  # a test and bench dependency, not the node's

        deadline = time.monotonic() + timeout
        while True:
            try:
                self._ws: Any = connect(
                    f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None, legacy=True
                )
                break
            except (OSError, TimeoutError) as error:
                if time.monotonic() > deadline:
                    raise LiveError(f"no Foxglove view on port {port}: {error}") from None
                time.sleep(0.1)
        self.messages: Counter[str] = Counter()
        self.bytes: Counter[str] = Counter()
        self._topics: dict[int, str] = {}  # by subscription id (= channel id)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for frame in self._ws:
                if isinstance(frame, str):
                    self._on_json(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    topic = self._topics.get(SUBSCRIPTION.unpack_from(frame, 1)[0], "?")
                    self.messages[topic] += 1
                    self.bytes[topic] += len(frame)
        except ConnectionClosed:
            pass

    def _on_json(self, message: dict[str, Any]) -> None:
        if message.get("op") != "advertise":
            return
        channels = [channel for channel in message["channels"] if channel["id"] not in self._topics]
        self._topics.update({channel["id"]: channel["topic"] for channel in channels})
        subscriptions = [{"id": channel["id"], "channelId": channel["id"]} for channel in channels]
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def close(self) -> dict[str, Any]:
        """Disconnect; what was received: messages and bytes by topic."""
        self._ws.close()
        self._thread.join(timeout=5.0)
        return {"messages": dict(sorted(self.messages.items())), "bytes": dict(sorted(self.bytes.items()))}
