"""The transforms of a serialised tf2_msgs/TFMessage, read straight from its bytes.

A robot's /tf holds tens of thousands of messages (robot_state_publisher republishes every
fixed joint many times a second), and the bag survey reads all of them. Building message
objects for each (rosbags' deserialiser) and then reading their fields costs about 25 us a
message; the layout is fixed, so reading the fields with ``struct`` from the bytes costs a
tenth of that. Two layouts: ROS 1 (little-endian, packed: Header.seq, uint32 stamp, strings
as uint32 length + bytes) and rosbag2's CDR (4-byte encapsulation header, little- or
big-endian, int32 sec, strings with their NUL, each field aligned to its size from the end
of the encapsulation header). Anything else, or bytes that do not parse to their end,
gives None: the caller then decodes the message with rosbags.
"""

from __future__ import annotations

import struct

from ..ingest.messages import TransformFields

_ROS1_COUNT, _ROS1_HEADER = struct.Struct("<I"), struct.Struct("<III")
_ROS1_VALUES = struct.Struct("<7d")
_CDR = {
    0x00: (struct.Struct(">I"), struct.Struct(">iI"), struct.Struct(">7d")),  # CDR_BE
    0x01: (struct.Struct("<I"), struct.Struct("<iI"), struct.Struct("<7d")),  # CDR_LE
}


def transforms(raw: bytes, rosbag2: bool) -> list[TransformFields] | None:
    """The transforms of one TFMessage's bytes as a bag stores them (``rosbag2``: CDR, else
    ROS 1), or None if they are not a TFMessage this module reads."""
    try:
        return _cdr(raw) if rosbag2 else _ros1(raw)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError):
        return None


def _ros1(raw: bytes) -> list[TransformFields] | None:
    (count,) = _ROS1_COUNT.unpack_from(raw, 0)
    at, found = 4, []
    for _ in range(count):
        _, sec, nanosec = _ROS1_HEADER.unpack_from(raw, at)
        (size,) = _ROS1_COUNT.unpack_from(raw, at + 12)
        at += 16
        parent = raw[at : at + size].decode()
        at += size
        (size,) = _ROS1_COUNT.unpack_from(raw, at)
        at += 4
        child = raw[at : at + size].decode()
        at += size
        found.append(TransformFields(parent, child, sec, nanosec, _ROS1_VALUES.unpack_from(raw, at)))
        at += 56
    return found if at == len(raw) else None


def _cdr(raw: bytes) -> list[TransformFields] | None:
    if len(raw) < 8 or raw[0] != 0 or raw[1] not in _CDR:
        return None
    uint32, stamp, values = _CDR[raw[1]]

    def string(at: int) -> tuple[str, int]:
        at += -(at - 4) % 4
        (size,) = uint32.unpack_from(raw, at)
        if size < 1 or raw[at + 3 + size] != 0:
            raise ValueError("not a NUL-terminated CDR string")
        return raw[at + 4 : at + 3 + size].decode(), at + 4 + size

    (count,) = uint32.unpack_from(raw, 4)
    at, found = 8, []
    for _ in range(count):
        at += -(at - 4) % 4
        sec, nanosec = stamp.unpack_from(raw, at)
        parent, at = string(at + 8)
        child, at = string(at)
        at += -(at - 4) % 8
        found.append(TransformFields(parent, child, sec, nanosec, values.unpack_from(raw, at)))
        at += 56
    return found if 0 <= len(raw) - at < 8 else None
