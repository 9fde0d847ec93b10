"""``ros2 run mrf_occupancy_ros mrf_mapper``: the node in a session of its own until SIGINT
or SIGTERM, then its shutdown work (state and map files), then exit 0; exit 2 with one line
on stderr for unusable arguments or parameters.
"""

from __future__ import annotations

import re
import signal
import sys
import threading

from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from ..core import engine
from ..errors import StartupError
from .node import MrfMapperNode
from .session import RosSession

STOP_CHECK_PERIOD = 0.1
"""Seconds between checks for a stop request (SIGINT / SIGTERM) while spinning."""
RCL_SOURCE_LOCATION = re.compile(r",? at \S+:\d+")
"""The ``, at /path/file.c:123`` parts of an rcl error message."""
INVALID_VALUE = re.compile(
    r"Invalid parameter value \((?P<value>.*)\) for parameter\. Reason: (?P<reason>.*): (?P<name>[^:]+)$"
)
"""rclpy's InvalidParameterValueException text: value, reason, then the parameter's name."""
STARTUP_ERRORS = (StartupError, ParameterException, _rclpy.RCLError, _rclpy.UnknownROSArgsError)


def startup_message(error: Exception) -> str:
    """One line naming why the node cannot start (rcl's source locations left out)."""
    if isinstance(error, _rclpy.UnknownROSArgsError):
        return f"unknown ROS arguments: {error}"
    invalid = INVALID_VALUE.match(str(error)) if isinstance(error, ParameterException) else None
    if invalid:  # rclpy names the parameter last: "name := value: reason" reads as it was set
        return f"{invalid['name']} := {invalid['value']}: {invalid['reason']}"
    return " ".join(RCL_SOURCE_LOCATION.sub("", str(error)).split()) or type(error).__name__


def start(args: list[str] | None = None) -> tuple[RosSession, MrfMapperNode]:
    """The node's session (initialised with ``args``, the command line) and the node in it,
    not yet spinning; raises one of STARTUP_ERRORS for unusable arguments or parameters,
    with nothing left open."""
    session = RosSession(args)
    try:
        return session, MrfMapperNode(context=session.context)
    except BaseException:
        session.close()
        raise


def main(args: list[str] | None = None) -> None:
    """Run the node. Our own signal handlers only ask the spin loop to stop, so the context
    is still valid while ``finish`` saves (its log lines reach /rosout); a second signal
    does not cut it short."""
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: stop.set())
    engine.load_in_background()  # the numpy engine maps until the numba kernels are loaded
    try:
        session, node = start(args)
    except STARTUP_ERRORS as error:
        print(f"mrf_mapper: {startup_message(error)}", file=sys.stderr)
        sys.exit(2)
    session.add(node)
    try:
        while not stop.is_set() and session.ok():
            session.spin_once(STOP_CHECK_PERIOD)
    except ExternalShutdownException:
        pass
    finally:
        node.finish()
        session.close()


if __name__ == "__main__":
    main()
