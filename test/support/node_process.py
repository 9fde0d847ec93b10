"""The installed mrf_mapper executable as a subprocess on a domain of its own: started with
a params file (the shipped one with overrides), its exit awaited within bounds, its
diagnostics read."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml

from support.dds import FAST, WAIT, Harness, dds_environment
from support.installed import INSTALL_DIRS, installed_script
from support.paths import CONFIG

EXECUTABLE = installed_script("mrf_mapper")


def params_file(tmp_path: Path, **overrides: Any) -> Path:
    """The shipped params file with FAST and ``overrides`` applied."""
    document = yaml.safe_load((CONFIG / "mrf_mapper.yaml").read_text())
    document["/**"]["ros__parameters"].update(FAST, **overrides)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


@contextmanager
def mapper_process(domain_id: int, log: Path, *ros_args: str) -> Iterator[subprocess.Popen[bytes]]:
    """The executable running on ``domain_id`` (output in ``log``); killed if still running."""
    assert EXECUTABLE.is_file(), f"mrf_mapper is not installed in {INSTALL_DIRS}: run `make setup`"
    with log.open("wb") as output:
        process = subprocess.Popen(
            [str(EXECUTABLE), "--ros-args", *ros_args],
            env=dds_environment(domain_id),
            stdout=output,
            stderr=subprocess.STDOUT,
        )
        try:
            yield process
        finally:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=WAIT)


def wait_exit(process: subprocess.Popen[bytes]) -> int:
    try:
        return process.wait(timeout=WAIT)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"the node did not exit within {WAIT} s") from None


def diagnostics_value(inbox: Any, key: str) -> int | None:
    """``key`` of the newest diagnostics, as an int (None before any)."""
    if not inbox.messages:
        return None
    values = {pair.key: pair.value for pair in inbox.latest.status[0].values}
    return int(values.get(key, 0))


def publish_until_heard(harness: Harness, publisher: Any, rejected: Any, diagnostics: Any, key: str) -> int:
    """Publish ``rejected`` (a message the node refuses) until the node's ``key`` counter
    (scans_received / poses_received) is above 0; returns it. The node's readers are best
    effort: what is sent before a reader has matched the probe's writer is dropped."""
    deadline = time.monotonic() + WAIT
    publisher.publish(rejected)
    while not harness.wait(lambda: diagnostics_value(diagnostics, key), 0.5):
        assert time.monotonic() < deadline, f"no {key} within {WAIT} s"
        publisher.publish(rejected)
    return diagnostics_value(diagnostics, key) or 0
