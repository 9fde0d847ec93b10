"""Running a command-line tool with its stderr on a pseudo-terminal, as from a shell, or on a
pipe, as from a script; and what a progress bar on stderr looks like."""

from __future__ import annotations

import fcntl
import os
import re
import select
import struct
import subprocess
import sys
import tempfile
import termios
import time
from dataclasses import dataclass

COLUMNS = 100
"""The pseudo-terminal's width (a terminal of no size gets tqdm bars of no width)."""
BAR = re.compile(r"\r[^\r\n]*\| (\d+)/(\d+) \[\d\d:\d\d<\d\d:\d\d, +(\d+(?:\.\d+)?)scan/s\]")
"""A tqdm bar of scans with its count, total, time left and rate: (count, total, rate)."""
BAR_TOTAL = re.compile(r"\r(?:([^\r\n]*): )? *\d+%\|[^\r\n]*\| \d+/(\d+) \[[^\]]*scan/s\]")
"""Any tqdm bar of scans, the rate maybe unknown yet: (its description, its total)."""


@dataclass(frozen=True)
class Run:
    """A finished run of a tool."""

    returncode: int
    stdout: str
    stderr: str
    """Exactly the bytes written (no newline translation by the terminal), decoded."""


def run_module(module: str, *args: str, terminal: bool, timeout: float = 120.0) -> Run:
    """``python -m module args`` with this interpreter (and environment: PYTHONPATH) and
    stdout on a file, stderr on a pseudo-terminal (``terminal``) or a pipe."""
    command = [sys.executable, "-m", module, *args]
    with tempfile.TemporaryFile() as stdout:
        if not terminal:
            done = subprocess.run(command, stdout=stdout, stderr=subprocess.PIPE, timeout=timeout)
            stdout.seek(0)
            return Run(done.returncode, stdout.read().decode(), done.stderr.decode())
        leader, follower = os.openpty()
        fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, COLUMNS, 0, 0))
        attributes = termios.tcgetattr(follower)
        attributes[1] &= ~termios.OPOST  # no "\n" -> "\r\n": the tool's own bytes
        termios.tcsetattr(follower, termios.TCSANOW, attributes)
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=stdout, stderr=follower)
        os.close(follower)
        try:
            stderr = _read_until_closed(leader, time.monotonic() + timeout)
            returncode = process.wait(timeout=timeout)
        finally:
            os.close(leader)
            if process.poll() is None:
                process.kill()
                process.wait()
        stdout.seek(0)
        return Run(returncode, stdout.read().decode(), stderr.decode())


def _read_until_closed(leader: int, deadline: float) -> bytes:
    """All the pseudo-terminal receives until the last writer closes it."""
    chunks = []
    while (left := deadline - time.monotonic()) > 0:
        if not select.select([leader], [], [], left)[0]:
            continue
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # EIO: the child and its children have closed it
            break
        if not chunk:
            break
        chunks.append(chunk)
    else:
        raise TimeoutError("the tool did not finish in time")
    return b"".join(chunks)


def bars_drawn(stderr: str) -> list[tuple[int, int, float]]:
    """(count, total, rate) of every bar drawn on ``stderr``."""
    return [(int(n), int(total), float(rate)) for n, total, rate in BAR.findall(stderr)]


def on_screen(stderr: str) -> list[str]:
    """The lines left on a terminal once every carriage return has overwritten its line."""
    return [line.rsplit("\r", 1)[-1] for line in stderr.split("\n")]


def bar_totals(stderr: str) -> dict[str, set[int]]:
    """The totals of the bars drawn on ``stderr``, by description ("" for none)."""
    totals: dict[str, set[int]] = {}
    for what, total in BAR_TOTAL.findall(stderr):
        totals.setdefault(what, set()).add(int(total))
    return totals
