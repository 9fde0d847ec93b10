"""mrf_replay on damaged bags: an mcap cut in half, a sqlite3 bag cut in half, without its
messages table or with a NULL schema version, as a single file or a bag directory. Each is
exit code 2 and one line on stderr, never a traceback, and no output is written. And
BagReader on randomly damaged mcap, sqlite3 and ROS 1 bags: each read either succeeds or
raises BagError, never another exception."""

from __future__ import annotations

import random
import shutil
import sqlite3
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from mrf_occupancy_ros.bags.reader import BagReader
from mrf_occupancy_ros.bags.replay import main
from mrf_occupancy_ros.errors import BagError
from mrf_occupancy_ros.sim.cli import Shape, simulate
from support.paths import CORRIDOR


def cut_in_half(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def drop_messages_table(path: Path) -> None:
    with sqlite3.connect(path) as database:
        database.execute("DROP TABLE messages")


def null_schema_version(path: Path) -> None:
    with sqlite3.connect(path) as database:
        database.executescript(
            "DROP TABLE schema; CREATE TABLE schema(schema_version INTEGER, ros_distro TEXT);"
            " INSERT INTO schema VALUES (NULL, 'jazzy');"
        )


@pytest.fixture(scope="module")
def sqlite_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The corridor simulated into a sqlite3 bag directory."""
    bag = tmp_path_factory.mktemp("sqlite") / "corridor"
    simulate("corridor", bag, storage="sqlite3")
    return bag


def damaged_bag(tmp_path: Path, source: Path, storage_file: str, damage: Callable[[Path], None]) -> Path:
    """A copy of the bag directory ``source`` whose storage file is damaged."""
    bag = tmp_path / source.name
    shutil.copytree(source, bag)
    damage(bag / storage_file)
    return bag


def one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main([*argv, "--no-progress"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("mrf_replay: "), captured.err
    assert "Traceback" not in captured.err and not captured.out
    return lines[0]


@pytest.mark.parametrize("what", ["file", "directory"])
def test_an_mcap_cut_in_half(tmp_path: Path, capsys: pytest.CaptureFixture[str], what: str) -> None:
    bag = damaged_bag(tmp_path, CORRIDOR, "corridor.mcap", cut_in_half)
    target = bag / "corridor.mcap" if what == "file" else bag
    message = one_line_error([str(target), "--out", str(tmp_path / "out")], capsys)
    assert f"cannot open bag {target}" in message
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize(
    "damage",
    [cut_in_half, drop_messages_table, null_schema_version],
    ids=["cut_in_half", "no_messages_table", "null_schema_version"],
)
@pytest.mark.parametrize("what", ["file", "directory"])
def test_a_damaged_sqlite3_bag(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    sqlite_bag: Path,
    damage: Callable[[Path], None],
    what: str,
) -> None:
    bag = damaged_bag(tmp_path, sqlite_bag, "corridor.db3", damage)
    target = bag / "corridor.db3" if what == "file" else bag
    message = one_line_error([str(target), "--out", str(tmp_path / "out")], capsys)
    assert str(target) in message and ("cannot open bag" in message or "cannot read bag" in message), message
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_the_module_exits_2_with_one_line(tmp_path: Path, sqlite_bag: Path) -> None:
    """``python -m mrf_occupancy_ros.bags.replay`` as a process, on both kinds of damage."""
    bags = [
        damaged_bag(tmp_path / "mcap", CORRIDOR, "corridor.mcap", cut_in_half) / "corridor.mcap",
        damaged_bag(tmp_path / "sqlite", sqlite_bag, "corridor.db3", drop_messages_table),
    ]
    for bag in bags:
        command = [
            sys.executable,
            "-m",
            "mrf_occupancy_ros.bags.replay",
            str(bag),
            "--out",
            str(tmp_path / "out"),
        ]
        result = subprocess.run(command, capture_output=True, text=True, timeout=60)
        assert result.returncode == 2, result.stderr
        (line,) = result.stderr.splitlines()
        assert line.startswith(f"mrf_replay: cannot open bag {bag}") and not result.stdout, result.stderr


def damage_bytes(data: bytes, rng: random.Random) -> bytes:
    """``data`` cut short, with a block zeroed, or with 1-63 bytes overwritten at random."""
    damaged = bytearray(data)
    kind = rng.choice(["cut", "zero", "overwrite"])
    if kind == "cut":
        return bytes(damaged[: rng.randrange(len(damaged))])
    start = rng.randrange(len(damaged))
    if kind == "zero":
        end = min(len(damaged), start + rng.randrange(1, 256))
        damaged[start:end] = bytes(end - start)
        return bytes(damaged)
    for _ in range(rng.randrange(1, 64)):
        damaged[rng.randrange(len(damaged))] = rng.randrange(256)
    return bytes(damaged)


@pytest.fixture(scope="module")
def ros1_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The corridor simulated into a ROS 1 bag file (TF poses, as real ROS 1 bags have)."""
    bag = tmp_path_factory.mktemp("ros1") / "corridor.bag"
    simulate("corridor", bag, shape=Shape(pose_type="tf", ros1=True))
    return bag


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "ros1"])
def test_randomly_damaged_bags_read_cleanly_or_raise_bag_error(
    tmp_path: Path, sqlite_bag: Path, ros1_bag: Path, kind: str
) -> None:
    """20 seeded damages of each kind of bag: opening and reading every message (decoded, and
    as Jazzy CDR) either succeeds or raises BagError; any other exception fails the test."""
    source, storage_file = {
        "mcap": (CORRIDOR, "corridor.mcap"),
        "sqlite3": (sqlite_bag, "corridor.db3"),
        "ros1": (ros1_bag, None),
    }[kind]
    rng = random.Random(f"damage-{kind}")
    outcomes = {"read": 0, "BagError": 0}
    for trial in range(20):
        if storage_file is None:
            bag = tmp_path / f"{trial}.bag"
            bag.write_bytes(damage_bytes(source.read_bytes(), rng))
        else:
            bag = tmp_path / str(trial)
            shutil.copytree(source, bag)
            (bag / storage_file).write_bytes(damage_bytes((bag / storage_file).read_bytes(), rng))
        try:
            with BagReader(bag) as reader:
                sum(1 for _ in reader.messages())
                sum(1 for _ in reader.cdr_messages())
            outcomes["read"] += 1
        except BagError as error:
            assert "\n" not in str(error) and str(bag) in str(error), str(error)
            outcomes["BagError"] += 1
    assert outcomes["BagError"] >= 6, outcomes  # the damage does reach the parsers
