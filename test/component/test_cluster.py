"""mrf_replay on Dask distributed (cluster.py): a real LocalCluster of 2 worker processes
maps simulated corridor bags into the serial map bit for bit; --scheduler errors are one
line and exit 2; --jobs 1 never imports dask. --jobs 2 runs on local_cluster(2), the
function that made the module's cluster: that one stands in, so no second cluster starts."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np
import pytest

from mrf_occupancy_ros.bags import replay
from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import plan_bag
from mrf_occupancy_ros.bags.replay import main
from mrf_occupancy_ros.core.filtering import filter_map
from mrf_occupancy_ros.files.params import load_params_file
from mrf_occupancy_ros.sim.cli import simulate
from support.paths import CORRIDOR, CORRIDOR_PARAMS

LAYERS = ("raw", "filtered", "observed", "filtered_known", "raw_values", "filtered_values")
LOOPBACK = "tcp://127.0.0.1:"

pytestmark = pytest.mark.xdist_group("local_cluster")
"""One xdist worker runs this module: one LocalCluster (and one pair of bags) for all of it."""


@pytest.fixture(scope="module")
def cluster():
    """A running LocalCluster of 2 worker processes, as `dask scheduler` + 2 `dask worker`.
    (Dask is imported here, not at collection: only the xdist worker of this module pays.)"""
    from mrf_occupancy_ros.bags.cluster import local_cluster

    with local_cluster(2) as running:
        yield running


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """Two corridor bags of different noise and pose topics, as test_replay.py maps them."""
    folder = tmp_path_factory.mktemp("cluster_bags")
    simulate("corridor", folder / "a", seed=11)
    simulate("corridor", folder / "b", seed=12, pose_type="odom")
    return [folder / "a", folder / "b"]


@pytest.fixture(scope="module")
def serial(bags):
    """The two bags mapped in order in this process (read only)."""
    return map_bags([plan_bag(path) for path in bags], corridor_values(), jobs=1)


def corridor_values() -> dict:
    return load_params_file(CORRIDOR_PARAMS)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_the_local_cluster_is_two_spawned_processes_listening_on_localhost_only(cluster):
    info = cluster.scheduler_info
    assert cluster.scheduler_address.startswith(LOOPBACK)
    assert cluster.scheduler.http_server.address == "127.0.0.1"  # health routes only, no dashboard
    assert len(info["workers"]) == 2
    for address, worker in info["workers"].items():
        assert address.startswith(LOOPBACK) and worker["nanny"].startswith(LOOPBACK)
        assert worker["nthreads"] == 1
    from distributed import Client

    with Client(cluster, set_as_default=False) as client:
        pids = client.run(os.getpid)
        http = client.run(lambda dask_worker: dask_worker.http_server.address)
    assert len(set(pids.values())) == 2 and os.getpid() not in pids.values()
    assert set(http.values()) == {"127.0.0.1"}


def test_bags_mapped_on_two_workers_equal_the_serial_map_bit_for_bit(cluster, bags, serial):
    plans = [plan_bag(path) for path in bags]
    values = corridor_values()
    seen: list[int] = []
    parallel = map_bags(plans, values, scheduler=cluster.scheduler_address, progress=seen.append)
    assert serial.combine == "sum of 2 per-bag maps"
    assert parallel.combine == (
        f"sum of 2 per-bag maps, mapped in parallel by the Dask cluster at {cluster.scheduler_address} "
        "(2 workers)"
    )
    for layer in LAYERS:
        np.testing.assert_array_equal(getattr(serial.mapper, layer), getattr(parallel.mapper, layer))
    assert serial.mapper.origin == parallel.mapper.origin and serial.mapper.shape == parallel.mapper.shape
    assert seen == [96, 192]  # progress as each bag, in order, comes back
    for one, other in zip(serial.runs, parallel.runs, strict=True):
        assert one.plan == other.plan and one.stats.scans_integrated == other.stats.scans_integrated == 96
        assert (one.first_ns, one.last_ns) == (other.first_ns, other.last_ns)
        assert one.stats.newest_integrated_stamp_ns == other.stats.newest_integrated_stamp_ns
        assert one.path.shape == (96, 2)
        np.testing.assert_array_equal(one.path, other.path)  # the laser's path, for maps.png
    assert len(parallel.views) == len(serial.views) == 2 * 96
    assert parallel.truth is not None
    np.testing.assert_array_equal(parallel.truth.occupied, serial.truth.occupied)
    held_serial = map_bags(plans, values, holdout_every=4)
    held = map_bags(plans, values, holdout_every=4, scheduler=cluster.scheduler_address)
    assert len(held.held_out) == len(held_serial.held_out) == 2 * 24
    np.testing.assert_array_equal(held.mapper.raw, held_serial.mapper.raw)


def test_jobs_2_maps_on_a_local_cluster_of_2_and_the_per_bag_maps_add_up(cluster, bags, serial, monkeypatch):
    """map_bags(jobs=2) (``--jobs 2``) asks local_cluster for 2 workers and maps there, bit
    for bit the serial map; that map is the sum of the bags mapped alone, L = L_a + L_b on
    the common lattice, and F = v_n (*) L (the filter is linear)."""
    asked: list[int] = []

    @contextmanager
    def the_running_cluster(workers: int):
        asked.append(workers)
        yield cluster

    monkeypatch.setattr("mrf_occupancy_ros.bags.cluster.local_cluster", the_running_cluster)
    plans = [plan_bag(path) for path in bags]
    assert [p.pose_topic for p in plans] == ["/pose", "/odom"]  # found without --pose-topic
    values = corridor_values()
    parallel = map_bags(plans, values, jobs=2)
    assert asked == [2]
    assert (
        parallel.combine
        == "sum of 2 per-bag maps, mapped in parallel by 2 Dask worker processes (local cluster)"
    )
    for layer in LAYERS:
        np.testing.assert_array_equal(getattr(serial.mapper, layer), getattr(parallel.mapper, layer))
    assert serial.mapper.origin == parallel.mapper.origin
    total = np.zeros(serial.mapper.shape)
    for plan in plans:
        alone = map_bags([plan], values).mapper
        x0 = round((alone.origin[0] - serial.mapper.origin[0]) / 0.1)
        y0 = round((alone.origin[1] - serial.mapper.origin[1]) / 0.1)
        total[y0 : y0 + alone.shape[0], x0 : x0 + alone.shape[1]] += alone.raw
    np.testing.assert_allclose(serial.mapper.raw, total, atol=1e-5)
    np.testing.assert_allclose(
        serial.mapper.filtered, filter_map(serial.mapper.raw, serial.mapper.kernel), atol=1e-4
    )


def test_mrf_replay_scheduler_writes_the_serial_maps(cluster, bags, tmp_path, capsys):
    common = [*map(str, bags), "--params", str(CORRIDOR_PARAMS), "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "serial")]) == 0
    assert main([*common, "--out", str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address]) == 0
    for name in ("map_raw.pgm", "map_filtered.pgm", "map_raw.yaml", "map_filtered.yaml"):
        assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes()
    summary = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert summary["scheduler"] == cluster.scheduler_address and summary["scans_integrated"] == 192
    assert "Dask cluster at" in summary["combine"]
    assert "Traceback" not in capsys.readouterr().err


def test_a_worker_that_cannot_open_a_bag_is_one_line_and_exit_2(cluster, tmp_path, monkeypatch, capsys):
    """The bag is there when planned but gone when a worker opens it (as on a worker that
    does not see the client's filesystem)."""
    simulate("corridor", tmp_path / "gone", seed=3)

    def plan_then_remove(path, options):
        plan = plan_bag(path, options)
        if path.name == "gone":
            for file in path.iterdir():
                file.unlink()
            path.rmdir()
        return plan

    monkeypatch.setattr(replay, "plan_bag", plan_then_remove)
    args = [str(CORRIDOR), str(tmp_path / "gone"), "--out", str(tmp_path / "out"), "--no-progress"]
    assert main([*args, "--scheduler", cluster.scheduler_address]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("mrf_replay: ") for line in lines)  # 2 plans, 1 error
    error = lines[-1]
    assert f"{tmp_path / 'gone'}: a Dask worker failed: no such bag" in error
    assert "workers need mrf_occupancy_ros installed and must open the bags at these paths" in error


def test_an_unreachable_scheduler_is_one_line_and_exit_2_within_seconds(tmp_path, capsys):
    address = f"{LOOPBACK}{free_port()}"
    started = time.perf_counter()
    code = main([str(CORRIDOR), "--out", str(tmp_path), "--no-progress", "--scheduler", address])
    elapsed = time.perf_counter() - started
    assert code == 2 and elapsed < 15.0
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 2  # the bag's plan, then the error
    assert lines[0].startswith("mrf_replay: corridor: 96 scans")
    assert lines[1].startswith(f"mrf_replay: cannot reach the Dask scheduler at {address}: ")


def test_with_clamping_the_bags_map_in_order_here_without_the_cluster(bags):
    values = corridor_values() | {"clamp": True}
    plans = [plan_bag(path) for path in bags]
    for where in ({"scheduler": f"{LOOPBACK}{free_port()}"}, {"jobs": 2}):  # never contacted, none started
        result = map_bags(plans, values, **where)
        assert "in order" in result.combine and "clamping" in result.notes[0]
        assert (
            values["clamp_min"] - 1e-6
            <= result.mapper.raw.min()
            < result.mapper.raw.max()
            <= values["clamp_max"] + 1e-6
        )


def test_with_one_job_dask_is_never_imported(tmp_path):
    probe = (
        "import sys\n"
        "from mrf_occupancy_ros.bags.replay import main\n"
        f"assert main([{str(CORRIDOR)!r}, '--out', {str(tmp_path)!r}, '--no-progress']) == 0\n"
        "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))\n"
    )
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert run.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--jobs", "2", "--scheduler", "tcp://10.0.0.5:8786"], "--jobs goes without --scheduler"),
        (["--live", "--scheduler", "tcp://10.0.0.5:8786"], "--scheduler goes without --live"),
    ],
)
def test_scheduler_option_conflicts_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(CORRIDOR), *argv])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
