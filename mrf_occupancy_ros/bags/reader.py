"""Reading recorded bags with ``rosbags`` (no ROS install): rosbag2 and ROS 1 alike.

A bag is told apart by its content, not its name: a rosbag2 directory (it has
metadata.yaml, whatever it is called, ``intel.bag`` too), a single ``.mcap`` or ``.db3``
file, a ROS 1 bag file (it starts with ``#ROSBAG V2.0``), or a folder of ROS 1 bag files
(a split recording, read as one). Messages come in log-time order as BagMessage objects
whose ``message`` is a rosbags object that ``messages`` reads like an rclpy one (ROS 1
messages included: their stamps are sec / nanosec too). ``cdr_messages`` gives every
message serialised as ROS 2 Jazzy CDR, ROS 1 ones converted, as a ROS 2 publisher sends it.
Every failure to open or read a bag is a BagError with a one-line message.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import apsw  # rosbags' sqlite3 storage engine (a dependency of rosbags)
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Qos
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import Reader as Ros2Reader
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from ..errors import BagError
from ..ingest.messages import TransformFields, transform_fields

try:  # rosbags' zstd: the standard library's from Python 3.14, its backport before
    from compression.zstd import ZstdError
except ImportError:
    from backports.zstd import ZstdError
from . import tf_wire
from .typestore import ROS1_TF_MESSAGE, TF_MESSAGE, TYPESTORE

ROS1_MAGIC = b"#ROSBAG V2.0\n"
ROS2_FILE_SUFFIXES = (".mcap", ".db3")
JAZZY_NAMES = {ROS1_TF_MESSAGE: TF_MESSAGE}
"""ROS 1 message types whose ROS 2 counterpart has another name."""

_READ_ERRORS: tuple[type[BaseException], ...] = (
    # rosbags' own: a bag it cannot open, a record it cannot parse, a type it cannot build
    AnyReaderError,
    Ros1ReaderError,
    Ros2ReaderError,
    SerdeError,
    TypesysError,
    # what rosbags' parsers let through on corrupt bytes (a random-corruption sweep of mcap,
    # sqlite3 and ROS 1 bags, 1500 trials, met all but the last three of these)
    apsw.Error,  # a corrupt .db3 page
    TypeError,  # a NULL where a .db3 holds its schema version
    struct.error,  # a record cut short
    ValueError,  # UnicodeDecodeError of a name or metadata.yaml, a bad enum value
    OverflowError,  # a length field beyond any file
    MemoryError,  # a length field that asks for gigabytes
    AssertionError,  # ROS 1 record headers are checked with assert
    KeyError,  # a connection id no index names
    IndexError,
    EOFError,
    OSError,  # and bz2's "Invalid data stream"
    ZstdError,
    RuntimeError,  # lz4 frame errors
)
"""What reading a bag may raise. Only rosbags code runs inside the guarded blocks, so these
become a one-line BagError without hiding errors of ours."""


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: its topic, type, log time (ns) and deserialised object."""

    topic: str
    msgtype: str
    log_time_ns: int
    message: Any


def one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return text or type(error).__name__


def _is_ros1(path: Path) -> bool:
    try:
        with path.open("rb") as handle:
            return handle.read(len(ROS1_MAGIC)) == ROS1_MAGIC
    except OSError:
        return False


def bag_files(path: Path) -> tuple[list[Path], bool]:
    """The files of the recording at ``path`` and whether it is rosbag2 (else ROS 1)."""
    if not path.exists():
        raise BagError(f"no such bag: {path}")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return [path], True
        ros1 = sorted(child for child in path.iterdir() if child.is_file() and _is_ros1(child))
        if ros1:
            return ros1, False
        raise BagError(f"{path} is neither a rosbag2 directory (no metadata.yaml) nor a folder of ROS 1 bags")
    if _is_ros1(path):
        return [path], False
    if path.suffix in ROS2_FILE_SUFFIXES:
        return [path], True
    raise BagError(f"{path} is not a rosbag2 directory, .mcap or .db3 file, or ROS 1 bag")


class _Recording(AnyReader):
    """rosbags' AnyReader over readers chosen by content. AnyReader itself goes by the
    '.bag' suffix, so it would open a rosbag2 folder named ``x.bag`` as ROS 1; its other
    attributes are set here as its own constructor sets them."""

    def __init__(self, paths: list[Path], is_rosbag2: bool):
        self.paths = paths
        self.is2 = is_rosbag2
        self.stack = None
        self.connections = []
        self.default_typestore = TYPESTORE
        self.typestore = get_typestore(Stores.EMPTY)
        self.readers = [Ros2Reader(p) for p in paths] if is_rosbag2 else [Ros1Reader(p) for p in paths]


class BagReader:
    """An open bag (context manager): its topics and its messages in log-time order."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        files, self.is_rosbag2 = bag_files(self.path)
        try:
            self._reader = _Recording(files, self.is_rosbag2)
            self._reader.open()
        except _READ_ERRORS as error:
            raise BagError(f"cannot open bag {self.path}: {one_line(error)}") from None
        self._open = True
        self._migrations: dict[str, object] = {}

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def close(self) -> None:
        if self._open:
            self._open = False
            self._reader.close()

    @property
    def topics(self) -> dict[str, str]:
        """Message type of every topic in the bag."""
        return {c.topic: c.msgtype for c in self._reader.connections}

    @property
    def start_ns(self) -> int:
        """Log time of the first message (ns)."""
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        """Log time just after the last message (ns)."""
        return int(self._reader.end_time)

    def offered_qos(self, topic: str) -> list[Qos]:
        """The QoS profiles the recorded publishers of ``topic`` offered (rosbag2 metadata)."""
        return [
            profile
            for c in self._reader.connections
            if c.topic == topic
            for profile in getattr(c.ext, "offered_qos_profiles", [])
        ]

    def message_count(self, topics: Iterable[str] | None = None) -> int:
        """Messages on ``topics`` (all topics if None), from the bag's index."""
        return sum(c.msgcount for c in self._connections(topics))

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages on ``topics`` (all if None) in log-time order; raises BagError."""
        for connection, log_time, message in self._records(topics, decode=True):
            yield BagMessage(connection.topic, connection.msgtype, log_time, message)

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time ns, serialised bytes as stored) in log-time order; raises BagError."""
        for connection, log_time, raw in self._records(topics, decode=False):
            yield connection.topic, log_time, raw

    def cdr_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, ROS 2 type, log time ns, Jazzy CDR bytes) in log-time order: rosbag2
        messages as stored, ROS 1 ones converted (Header.seq dropped, tf/tfMessage as
        tf2_msgs/TFMessage); raises BagError."""
        for connection, log_time, raw in self._records(topics, decode=False):
            msgtype = JAZZY_NAMES.get(connection.msgtype, connection.msgtype)
            yield connection.topic, msgtype, log_time, self._to_cdr(raw, connection.msgtype, msgtype)

    def decode(self, raw: bytes, msgtype: str) -> Any:
        """A message object of ``raw_messages`` bytes; raises BagError."""
        try:
            return self._reader.deserialize(raw, msgtype)
        except _READ_ERRORS as error:
            raise BagError(f"cannot read a {msgtype} of {self.path}: {one_line(error)}") from None

    def transforms(self, raw: bytes, msgtype: str) -> list[TransformFields]:
        """The transforms of ``raw_messages`` bytes of a TFMessage, read from the bytes
        (tf_wire), or decoded if they do not parse there; raises BagError."""
        found = tf_wire.transforms(raw, self.is_rosbag2)
        if found is not None:
            return found
        return [transform_fields(transform) for transform in self.decode(raw, msgtype).transforms]

    def stamp_ns(self, raw: bytes) -> int:
        """The header stamp (ns) of ``raw_messages`` bytes of a message that starts with a
        std_msgs/Header, without decoding it (0 if too short): in CDR after the 4-byte
        encapsulation header, in ROS 1 after Header.seq."""
        if len(raw) < 12:
            return 0
        layout = ("<iI" if raw[1] & 1 else ">iI") if self.is_rosbag2 else "<II"
        sec, nanosec = struct.unpack_from(layout, raw, 4)
        return sec * 1_000_000_000 + nanosec

    def _to_cdr(self, raw: bytes, source_type: str, msgtype: str) -> bytes:
        if self.is_rosbag2:
            return raw
        from rosbags.convert.converter import migrate_message  # a slow import, for ROS 1 only

        try:
            message = self._reader.deserialize(raw, source_type)
            converted = migrate_message(
                self._reader.typestore, TYPESTORE, source_type, msgtype, self._migrations, message
            )
            return bytes(TYPESTORE.serialize_cdr(converted, msgtype))
        except _READ_ERRORS as error:
            raise BagError(f"cannot convert a {source_type} of {self.path}: {one_line(error)}") from None

    def _connections(self, topics: Iterable[str] | None) -> list[Any]:
        wanted = None if topics is None else set(topics)
        return [c for c in self._reader.connections if wanted is None or c.topic in wanted]

    def _records(self, topics: Iterable[str] | None, decode: bool) -> Iterator[tuple[Any, int, Any]]:
        """(connection, log time ns, the message or its serialised bytes) on ``topics``;
        read and decode errors become BagError."""
        connections = self._connections(topics)
        if not connections:
            return
        try:
            for connection, log_time, raw in self._reader.messages(connections=connections):
                payload = self._reader.deserialize(raw, connection.msgtype) if decode else bytes(raw)
                yield connection, int(log_time), payload
        except _READ_ERRORS as error:
            raise BagError(f"cannot read bag {self.path}: {one_line(error)}") from None


def read_messages(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """All messages on ``topics`` of the bag at ``path``, in log-time order."""
    with BagReader(path) as reader:
        yield from reader.messages(topics)
