"""PGM and PNG files decoded without the package's own code (plain bytes, Pillow), so that a
test of a writer never reads back through the code under test; figure pixels located by
matplotlib's own transforms."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def parse_pgm(path: Path) -> tuple[int, int, np.ndarray]:
    """A P5 PGM written as 'P5\\n<w> <h>\\n255\\n' + pixels (what write_map promises)."""
    data = path.read_bytes()
    magic, size, maxval, pixels = data.split(b"\n", 3)
    width, height = map(int, size.split())
    assert magic == b"P5" and maxval == b"255"
    assert len(pixels) == width * height
    return width, height, np.frombuffer(pixels, np.uint8).reshape(height, width)


def read_png(path: Path) -> np.ndarray:
    """A PNG's (h, w, 3) RGB pixels, first row at the top, decoded by Pillow."""
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def pixel_at(ax: Axes, x: float, y: float, pixels: np.ndarray) -> np.ndarray:
    """The RGB pixel of a saved figure where ``ax`` draws the point (x, y) of its data
    (the figure saved at its own dpi, without cropping: display pixels are file pixels)."""
    column, row_from_bottom = ax.transData.transform((x, y))
    return pixels[int(pixels.shape[0] - row_from_bottom), int(column)]
