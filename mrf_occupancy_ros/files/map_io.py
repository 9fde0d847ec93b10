"""map_server-compatible map files (PGM + YAML).

Arrays are OccupancyGrid-ordered: row 0 is the lowest y. Image files are the other way
up: their first row is the highest y. Trinary pixels: 0 occupied, 254 free, 205 unknown.
Scale pixels: 255 - round(2.55 * value) for known cells, 205 unknown. Loading follows
Nav2's map_server: p = (255 - pixel) / 255 (or pixel / 255 with negate), then the
thresholds; between them, scale maps get round(100 (p - free) / (occupied - free)).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..core.conversions import UNKNOWN, validate_thresholds
from ..errors import MapFileError

OCCUPIED_PIXEL, FREE_PIXEL, UNKNOWN_PIXEL = 0, 254, 205
PIXEL_CHUNK = 1 << 20
"""Cells converted to pixels at a time (occupancy_to_pixels' scratch: 8 bytes each)."""
CHUNK_CELLS = 1 << 24
"""Cells of a map read at a time where a whole map is scanned (its known part or count,
its overview in a figure): no temporary array of a big map's size."""
UNKNOWN_PIXEL_FREE_THRESH = 0.196
"""Largest free_thresh written with a trinary image (ROS 1 map_saver's value): pixel 205
means occupancy 1 - 205 / 255 = 0.196, so free_thresh 0.25 would load unknown as free."""


@dataclass(frozen=True)
class MapFile:
    """A map as map_server loads it: int8 OccupancyGrid values, row 0 = lowest y."""

    values: np.ndarray
    resolution: float
    origin: tuple[float, float, float]  # x, y (metres), yaw (radians) of cell [0, 0]
    mode: str = "trinary"
    occupied_thresh: float = 0.65
    free_thresh: float = 0.25


def occupancy_to_pixels(
    values: np.ndarray, mode: str = "trinary", occupied_thresh: float = 0.65, free_thresh: float = 0.25
) -> np.ndarray:
    """uint8 image (first row = highest y) of OccupancyGrid values.

    Trinary images classify any values, trinary (0 / 100 / -1) or percentages (scale
    output): occupied above occupied_thresh, free below free_thresh, else unknown. int8
    values (what the maps hold) go through a table of their 256 pixels: one pass.
    """
    pixels = np.empty(np.shape(values), dtype=np.uint8)
    for rows, part in pixel_chunks(values, mode, occupied_thresh, free_thresh):
        pixels[rows] = part
    return pixels


def row_chunks(shape: tuple[int, ...], cells: int | None = None) -> list[slice]:
    """Consecutive slices of the rows of an array of ``shape`` (rows, cols), each of about
    ``cells`` cells (CHUNK_CELLS if None; one row at least)."""
    step = max(1, (CHUNK_CELLS if cells is None else cells) // max(shape[1], 1))
    return [slice(start, min(start + step, shape[0])) for start in range(0, shape[0], step)]


def _check_mode(mode: str) -> None:
    if mode not in ("trinary", "scale"):
        raise ValueError(f"map mode must be 'trinary' or 'scale', got {mode!r}")


def pixel_chunks(
    values: np.ndarray, mode: str = "trinary", occupied_thresh: float = 0.65, free_thresh: float = 0.25
) -> Iterator[tuple[slice, np.ndarray]]:
    """occupancy_to_pixels a chunk of image rows at a time: (the rows, their pixels). int8
    (rows, cols) values go through the table of the 256 values' pixels, PIXEL_CHUNK cells
    at a time; other values in one chunk."""
    _check_mode(mode)
    if values.dtype != np.int8 or values.ndim != 2:
        yield slice(None), _pixels(values, mode, occupied_thresh, free_thresh)[::-1]
        return
    table = np.roll(_pixels(np.arange(-128, 128, dtype=np.int8), mode, occupied_thresh, free_thresh), -128)
    flipped = values[::-1].view(np.uint8)
    for rows in row_chunks(values.shape, PIXEL_CHUNK):  # take's indices are int64: 8 bytes a cell of scratch
        yield rows, np.take(table, flipped[rows])


def _pixels(values: np.ndarray, mode: str, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """occupancy_to_pixels without the flip, element by element."""
    pixels = np.full(values.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    if mode == "trinary":
        pixels[(values >= 0) & (values < 100.0 * free_thresh)] = FREE_PIXEL
        pixels[values > 100.0 * occupied_thresh] = OCCUPIED_PIXEL
    else:
        known = values >= 0
        pixels[known] = np.rint(255.0 - 2.55 * values[known].astype(np.float64)).astype(np.uint8)
    return pixels


def pixels_to_occupancy(
    pixels: np.ndarray,
    mode: str = "trinary",
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
    negate: bool = False,
) -> np.ndarray:
    """OccupancyGrid values (row 0 = lowest y) of a map image, as map_server loads it."""
    shade = pixels.astype(np.float64) / 255.0
    occupancy = shade if negate else 1.0 - shade
    values = np.full(pixels.shape, UNKNOWN, dtype=np.int8)
    occupied = occupancy > occupied_thresh
    free = occupancy < free_thresh
    if mode == "scale":  # 205 stays unknown; between the thresholds, Nav2's linear scale
        known = pixels != UNKNOWN_PIXEL
        occupied &= known
        free &= known
        between = ~occupied & ~free & known
        ratio = (occupancy[between] - free_thresh) / (occupied_thresh - free_thresh)
        values[between] = np.rint(ratio * 100.0)
    values[occupied] = 100
    values[free] = 0
    return np.ascontiguousarray(values[::-1])


def write_map(
    yaml_path: str | Path,
    values: np.ndarray,
    resolution: float,
    origin: tuple[float, float],
    mode: str = "trinary",
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> Path:
    """Write ``<stem>.pgm`` and ``<stem>.yaml`` (map_server format); returns the YAML path.

    Prefer trinary files for maps that planners load: a scale-mode PGM has no way to mark
    unknown cells for map_server (it reads unknown from a PNG's alpha channel only).
    """
    validate_thresholds(occupied_thresh, free_thresh)
    yaml_path = Path(yaml_path).with_suffix(".yaml")
    image_path = yaml_path.with_suffix(".pgm")
    _check_mode(mode)  # before any file is made
    values = np.asarray(values)
    note, loaded_free_thresh = "", free_thresh  # the pixels are classified by free_thresh
    if mode == "trinary" and free_thresh > UNKNOWN_PIXEL_FREE_THRESH:
        note = (
            f"# free_thresh is {UNKNOWN_PIXEL_FREE_THRESH}, not {free_thresh}: map_server reads the unknown "
            f"pixel 205 as occupancy 1 - 205/255 = {UNKNOWN_PIXEL_FREE_THRESH},\n# so a larger free_thresh "
            "would load the unknown cells as free. Occupied and free pixels are unchanged.\n"
        )
        loaded_free_thresh = UNKNOWN_PIXEL_FREE_THRESH
    with image_path.open("wb") as image:  # the pixels' own buffers: no copy of a large map
        image.write(f"P5\n{values.shape[1]} {values.shape[0]}\n255\n".encode("ascii"))
        for _, part in pixel_chunks(values, mode, occupied_thresh, free_thresh):
            image.write(np.ascontiguousarray(part).data)
    metadata = {
        "image": image_path.name,
        "mode": mode,
        "resolution": float(resolution),
        "origin": [round(float(origin[0]), 9), round(float(origin[1]), 9), 0.0],
        "negate": 0,
        "occupied_thresh": float(occupied_thresh),
        "free_thresh": float(loaded_free_thresh),
    }
    yaml_path.write_text(note + yaml.safe_dump(metadata, sort_keys=False, default_flow_style=None))
    return yaml_path


def write_map_pair(
    directory: str | Path,
    raw_values: np.ndarray,
    filtered_values: np.ndarray,
    resolution: float,
    origin: tuple[float, float],
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
    *,
    raw_stem: str,
    filtered_stem: str,
) -> list[Path]:
    """Write the raw and the filtered map as trinary ``<stem>.pgm`` + ``<stem>.yaml`` into
    ``directory`` (created if needed); returns the files written, raw first, image before YAML.

    Trinary whatever the maps' output mode: map_server keeps unknown cells unknown only in
    trinary PGMs. All four files are written in a fresh folder inside ``directory``, then
    renamed into place, image first: an existing entry (even a symlink pointing elsewhere)
    is replaced, never written through, a failed write replaces nothing, and a YAML never
    names a missing image.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".saving-", dir=directory) as staging:
        staged: list[Path] = []
        for stem, values in ((raw_stem, raw_values), (filtered_stem, filtered_values)):
            yaml_path = write_map(
                Path(staging) / f"{stem}.yaml",
                values,
                resolution,
                origin,
                "trinary",
                occupied_thresh,
                free_thresh,
            )
            staged += [yaml_path.with_suffix(".pgm"), yaml_path]
        return [path.replace(directory / path.name) for path in staged]


def read_map(yaml_path: str | Path) -> MapFile:
    """Load a map_server YAML and its PGM image; raises MapFileError."""
    yaml_path = Path(yaml_path)
    try:
        metadata = yaml.safe_load(yaml_path.read_text())
        x, y, yaw = (float(v) for v in metadata["origin"])
        mode = str(metadata.get("mode", "trinary"))
        occupied_thresh = float(metadata["occupied_thresh"])
        free_thresh = float(metadata["free_thresh"])
        resolution = float(metadata["resolution"])
        negate = bool(int(metadata.get("negate", 0)))
        pixels = read_pgm(yaml_path.parent / metadata["image"])
    except (OSError, KeyError, TypeError, IndexError, ValueError, yaml.YAMLError) as error:
        raise MapFileError(f"cannot read map {yaml_path}: {error}") from None
    values = pixels_to_occupancy(pixels, mode, occupied_thresh, free_thresh, negate)
    return MapFile(values, resolution, (x, y, yaw), mode, occupied_thresh, free_thresh)


def read_pgm(path: str | Path) -> np.ndarray:
    """A binary (P5) 8-bit PGM as a uint8 array, first row first."""
    data = Path(path).read_bytes()
    fields: list[bytes] = []
    position = 2
    if data[:2] != b"P5":
        raise MapFileError(f"{path} is not a binary PGM (P5)")
    while len(fields) < 3:
        while position < len(data) and data[position : position + 1].isspace():
            position += 1
        if data[position : position + 1] == b"#":
            position = data.index(b"\n", position) + 1
            continue
        start = position
        while position < len(data) and not data[position : position + 1].isspace():
            position += 1
        fields.append(data[start:position])
    width, height, maxval = (int(f) for f in fields)
    if maxval != 255:
        raise MapFileError(f"{path}: only 8-bit PGM is supported (maxval {maxval})")
    pixels = np.frombuffer(data, dtype=np.uint8, count=width * height, offset=position + 1)
    return pixels.reshape(height, width)
