"""The suite's shared fixtures and hooks (test/unit, test/component, test/docs).

Helpers and builders live in test/support (imported as ``support.x``, pytest.ini's
``pythonpath``); the fixtures here are the ones several test modules use.

Subprocesses the tests start (mrf_replay, mrf_mapper, a plain ``python -c``) import this
checkout's package and test/support: the repository and test/ lead their PYTHONPATH, as
pytest.ini's ``pythonpath`` leads the test process's sys.path (the venv's editable install
may point at another checkout).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from support.dds import Launcher, next_domain_id, node_launcher
from support.paths import REPO, TEST


def pytest_configure(config: pytest.Config) -> None:
    """This checkout and test/ first on every subprocess's PYTHONPATH (see above)."""
    inherited = [entry for entry in os.environ.get("PYTHONPATH", "").split(os.pathsep) if entry]
    os.environ["PYTHONPATH"] = os.pathsep.join(dict.fromkeys([str(REPO), str(TEST), *inherited]))


LONGEST_FIRST = (
    "component/test_replay_live.py",
    "component/test_real_recordings.py",
    "component/test_node_state.py",
    "docs/test_real_data.py",
    "unit/test_fuzz_core.py",
    "component/test_node_process.py",
    "unit/test_state.py",
    "component/test_replay.py",
)
"""The modules of the longest tests (5-20 s each: processes on DDS, real logs, fuzzing),
run first. pytest.ini's ``--dist loadgroup`` hands the tests out one at a time (a module
marked xdist_group as one unit, first: test_package's colcon build, test_cluster's
cluster), so the long ones spread over both workers and short ones fill them to the end."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """LONGEST_FIRST's modules first, in that order; the rest as collected."""
    rank = {str(TEST / module): k for k, module in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(str(item.path), len(rank)))


@pytest.fixture
def domain_id() -> int:
    """A ROS_DOMAIN_ID of this test's own (this xdist worker's share of DOMAIN_POOL)."""
    return next_domain_id()


@pytest.fixture
def launch() -> Iterator[Launcher]:
    """Start mapper nodes in-process (``launch(cli_args=None, fast=True, **parameter_overrides)``),
    in a context of their own on a domain of their own; all torn down after the test."""
    with node_launcher() as start:
        yield start
