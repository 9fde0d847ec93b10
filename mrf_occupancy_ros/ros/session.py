"""One rclpy context with its executor and nodes, opened and closed in one place.

The node's main, ``mrf_replay --live`` and the benchmark's live item each run in a session
of their own: a context (not rclpy's global one) initialised without rclpy's signal
handlers (the caller decides what SIGINT and SIGTERM do), one single-threaded executor,
spun by the caller or by a background thread, and on close every node destroyed and the
context shut down, in that order.
"""

from __future__ import annotations

import threading
from types import TracebackType

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import LoggingSeverity, get_logger_level, set_logger_level
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

RCL_LOGGER = "rcl"


def init_quietly(args: list[str] | None, context: Context) -> None:
    """``rclpy.init`` without rcl's own log line about unusable arguments ("Failed to parse
    global arguments"): the exception raised names the problem. A ``--log-level rcl:=...``
    argument still sets rcl's level."""
    level = get_logger_level(RCL_LOGGER)
    set_logger_level(RCL_LOGGER, LoggingSeverity.FATAL)
    try:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    finally:
        if get_logger_level(RCL_LOGGER) == LoggingSeverity.FATAL:  # not set by --log-level
            set_logger_level(RCL_LOGGER, level)


class RosSession:
    """A context initialised with ``args`` (command-line ROS arguments), its executor and
    the nodes added to it. Raises rclpy's RCLError or UnknownROSArgsError for unusable
    arguments (nothing is left open then)."""

    def __init__(self, args: list[str] | None = None):
        self.context = Context()
        init_quietly(args, self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes: list[Node] = []
        self._spinner: threading.Thread | None = None

    def add(self, node: Node) -> Node:
        """Spin ``node`` in this session (it must have been made with ``self.context``)."""
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def create_node(self, name: str) -> Node:
        return self.add(rclpy.create_node(name, context=self.context))

    def spin_once(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def spin_in_background(self) -> None:
        """Spin in a daemon thread until close."""
        self._spinner = threading.Thread(target=self.executor.spin, name="ros-session", daemon=True)
        self._spinner.start()

    def ok(self) -> bool:
        return self.context.ok()

    def close(self) -> None:
        """Stop spinning, destroy the nodes (last added first) and shut the context down."""
        self.executor.shutdown()
        if self._spinner is not None:
            self._spinner.join(timeout=5.0)
        for node in reversed(self._nodes):
            node.destroy_node()
        self._nodes.clear()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> RosSession:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()
