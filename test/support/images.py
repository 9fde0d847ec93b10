"""PGM and PNG files decoded without the package's own readers (struct + zlib), so that a
test of a writer never reads back through the code under test."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np


def parse_pgm(path: Path) -> tuple[int, int, np.ndarray]:
    """A P5 PGM written as 'P5\\n<w> <h>\\n255\\n' + pixels (what write_map promises)."""
    data = path.read_bytes()
    magic, size, maxval, pixels = data.split(b"\n", 3)
    width, height = map(int, size.split())
    assert magic == b"P5" and maxval == b"255"
    assert len(pixels) == width * height
    return width, height, np.frombuffer(pixels, np.uint8).reshape(height, width)


def parse_png(path: Path) -> tuple[dict, np.ndarray]:
    """A PNG decoded with zlib + struct: IHDR fields and the (h, w[, 3]) pixels."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    position, chunks = 8, []
    while position < len(data):
        (length,) = struct.unpack(">I", data[position : position + 4])
        kind = data[position + 4 : position + 8]
        payload = data[position + 8 : position + 8 + length]
        (crc,) = struct.unpack(">I", data[position + 8 + length : position + 12 + length])
        assert crc == zlib.crc32(kind + payload), f"bad CRC in {kind!r}"
        chunks.append((kind, payload))
        position += 12 + length
    assert position == len(data)
    kinds = [kind for kind, _ in chunks]
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND" and b"IDAT" in kinds
    width, height, depth, colour, compression, filtering, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    header = {"width": width, "height": height, "depth": depth, "colour": colour}
    assert (compression, filtering, interlace) == (0, 0, 0)
    channels = {0: 1, 2: 3}[colour]
    raw = zlib.decompress(b"".join(payload for kind, payload in chunks if kind == b"IDAT"))
    stride = 1 + width * channels
    assert len(raw) == height * stride
    rows = np.frombuffer(raw, np.uint8).reshape(height, stride)
    assert (rows[:, 0] == 0).all(), "only filter type 0 is decoded here"
    pixels = rows[:, 1:].reshape((height, width) if channels == 1 else (height, width, 3))
    return header, pixels
