"""mrf_replay on damaged bags: an mcap cut in half, a sqlite3 bag cut in half or without its
messages table, as a single file or a bag directory. Each is exit code 2 and one line on
stderr, never a traceback, and no output is written."""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from mrf_occupancy_ros.bags.replay import main
from mrf_occupancy_ros.sim.cli import simulate
from support.paths import CORRIDOR


def cut_in_half(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def drop_messages_table(path: Path) -> None:
    with sqlite3.connect(path) as database:
        database.execute("DROP TABLE messages")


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
    "damage", [cut_in_half, drop_messages_table], ids=["cut_in_half", "no_messages_table"]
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
