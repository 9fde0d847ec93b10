"""The mapper's state on disk: everything needed to continue mapping bit for bit.

A state file holds the raw log-odds L, the filtered log-odds F, both known masks, the
cells' contradiction counts (change detection, cell_update.changed_sum), the grid's
window of the global cell lattice and the parameters that shaped them. F is saved
rather than recomputed because an incremental F and a batch v_n (*) L differ in float
rounding. The int8 OccupancyGrid values are recomputed on load (they follow L, F and the
output parameters).

Layout, all little-endian::

    MAGIC (12 bytes) | format version (u32) | header length (u32) | header (UTF-8 JSON)
    | raw (float32) | filtered (float32) | observed (bool) | filtered_known (bool)
    | contradictions (uint8) | SHA-256 of everything before it (32 bytes)

Format version 1 files (without the contradiction counts) are read too: their counts
start at 0.

Layers are row-major (rows, cols) arrays of the header's box, row 0 = lowest y. Writing is
atomic: a temporary file in the state file's own directory, fsync, rename over the old
file, fsync of the directory; a process killed while saving leaves the previous file
whole (and at most a hidden ``.<name>.*.partial`` file, removed by the next save).

Compatibility: a file is loaded only if its resolution, sensor model, clamping and
``filter_enabled`` equal the configuration's; they decide what L holds. The kernel does
not: a file saved with another kernel is loaded and F recomputed from L with the
configured one (OnlineMapper.set_filter), as a live kernel change does. Output
parameters only affect the recomputed values. Every failure is a StateError whose
message is one line.
"""

from __future__ import annotations

import glob
import hashlib
import itertools
import json
import os
import secrets
import struct
from contextlib import suppress
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..core.config import FilterConfig, MapperConfig
from ..core.grid import CellBox
from ..core.mapper import OnlineMapper
from ..errors import MapCapacityError, StateError

MAGIC = b"\x89MRFSTATE\r\n\x1a"
"""First bytes of every state file (non-ASCII first byte and CR LF: like PNG, so text-mode
copies and foreign files are told apart from damaged ones)."""
FORMAT_VERSION = 2
PREFIX = struct.Struct("<II")  # format version, header length
DIGEST_SIZE = hashlib.sha256().digest_size
MAX_HEADER_BYTES = 1 << 20
STATE_TYPES = {
    "raw": np.float32, "filtered": np.float32, "observed": np.bool_, "filtered_known": np.bool_,
    "contradictions": np.uint8,
}  # fmt: skip
"""The layers saved, in file order, and each one's type (little-endian in the file); the
value layers are recomputed."""
STATE_LAYERS = tuple(STATE_TYPES)
VERSION_LAYERS = {1: STATE_LAYERS[:4], FORMAT_VERSION: STATE_LAYERS}
"""The layers a file of each readable format version holds, in file order."""
FILTER_KEYS = {
    "mode": "kernel_mode",
    "size": "size",
    "sigma2": "sigma2",
    "exact_eps": "exact_eps",
    "filter_mode": "filter_mode",
}
"""The header's filter keys -> FilterConfig fields."""
PARTIAL_SUFFIX = ".partial"


@dataclass(frozen=True)
class SavedState:
    """A state file's contents: layers over ``box`` (global cell indices) and what shaped them."""

    path: Path
    box: CellBox
    shaping: dict[str, Any]
    filter: FilterConfig
    layers: dict[str, np.ndarray]


def shaping(config: MapperConfig) -> dict[str, Any]:
    """The configuration values that decide what L holds (a state must match them all)."""
    sensor = config.sensor
    return {
        "resolution": config.resolution,
        "p_hit": sensor.p_hit,
        "p_miss": sensor.p_miss,
        "clear_on_no_return": sensor.clear_on_no_return,
        "no_return_range": sensor.no_return_range,
        "max_range": sensor.max_range,
        "clamp": config.clamp,
        "clamp_min": config.clamp_min,
        "clamp_max": config.clamp_max,
        "filter_enabled": config.filter_enabled,
    }


def filter_header(filter_config: FilterConfig) -> dict[str, Any]:
    """The header's ``filter`` object (its keys are part of the file format: FILTER_KEYS)."""
    return {key: getattr(filter_config, field) for key, field in FILTER_KEYS.items()}


def _dtype(name: str) -> np.dtype:
    return np.dtype(STATE_TYPES[name]).newbyteorder("<")


# -- writing --------------------------------------------------------------------------
def save_state(path: str | Path, mapper: OnlineMapper) -> Path:
    """Write ``mapper``'s state to ``path`` atomically (its directory is created if needed);
    returns the path. Raises StateError, leaving any previous file as it was."""
    path = Path(path)
    box = mapper.grid.box
    header = {
        "box": [box.x0, box.y0, box.x1, box.y1],
        "shaping": shaping(mapper.config),
        "filter": filter_header(mapper.config.filter),
        "layers": {name: _dtype(name).str for name in STATE_LAYERS},
    }
    header_bytes = json.dumps(header, sort_keys=True).encode()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_partials(path)
        descriptor, temporary = _create_partial(path)
        try:
            with os.fdopen(descriptor, "wb") as stream:
                digest = hashlib.sha256()
                head = [MAGIC, PREFIX.pack(FORMAT_VERSION, len(header_bytes)), header_bytes]
                layers = (_flat_bytes(_saved_layer(mapper, name), _dtype(name)) for name in STATE_LAYERS)
                for chunk in itertools.chain(head, layers):  # a known mask made only when written
                    digest.update(chunk)
                    stream.write(chunk)
                stream.write(digest.digest())
                stream.flush()
                os.fsync(stream.fileno())
            os.replace(temporary, path)
        except BaseException:
            with suppress(FileNotFoundError):
                os.unlink(temporary)
            raise
        _fsync_directory(path.parent)
    except OSError as error:
        raise StateError(f"cannot write state {path}: {error.strerror or error}") from None
    return path


def _saved_layer(mapper: OnlineMapper, name: str) -> np.ndarray:
    """A layer as the file holds it: the known flags as the mapper tells them from L and F
    (core/known.py), the other layers as the mapper holds them."""
    return getattr(mapper, name) if name in ("observed", "filtered_known") else mapper.grid[name]


def _flat_bytes(array: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The array's cells as a flat uint8 view (no copy for native little-endian layers)."""
    return np.ascontiguousarray(array, dtype=dtype).reshape(-1).view(np.uint8)


def _create_partial(path: Path) -> tuple[int, Path]:
    """A new, exclusively created ``.<name>.<random>.partial`` beside ``path`` (mode 0666
    less the umask, like any file the node writes)."""
    while True:
        partial = path.with_name(f".{path.name}.{secrets.token_hex(6)}{PARTIAL_SUFFIX}")
        try:
            return os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), partial
        except FileExistsError:
            continue


def _remove_partials(path: Path) -> None:
    """Temporary files of saves of ``path`` that were killed before their rename."""
    for partial in path.parent.glob(f".{glob.escape(path.name)}.*{PARTIAL_SUFFIX}"):
        with suppress(FileNotFoundError):
            partial.unlink()


def _fsync_directory(directory: Path) -> None:
    descriptor = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


# -- reading --------------------------------------------------------------------------
def read_state(path: str | Path) -> SavedState:
    """The contents of the state file at ``path``; raises StateError if it is missing,
    foreign, of another format version, truncated or damaged."""
    path = Path(path)
    try:
        with path.open("rb") as stream:
            return _read(path, stream, os.fstat(stream.fileno()).st_size)
    except OSError as error:
        raise StateError(f"cannot read state {path}: {error.strerror or error}") from None


def _read(path: Path, stream: BinaryIO, size: int) -> SavedState:
    magic = stream.read(len(MAGIC))
    if magic != MAGIC:
        raise StateError(f"{path} is not a mapper state file")
    prefix = stream.read(PREFIX.size)
    if len(prefix) < PREFIX.size:
        raise StateError(f"{path} is truncated ({size} bytes)")
    version, header_length = PREFIX.unpack(prefix)
    if version not in VERSION_LAYERS:
        readable = " and ".join(map(str, VERSION_LAYERS))
        raise StateError(f"{path} has state format version {version}; this version reads {readable}")
    names = VERSION_LAYERS[version]
    if header_length > min(MAX_HEADER_BYTES, size):
        raise StateError(f"{path} is damaged: its header length {header_length} is impossible")
    header_bytes = stream.read(header_length)
    box, saved_shaping, saved_filter = _parse_header(path, header_bytes, names)
    shape = (box.y1 - box.y0, box.x1 - box.x0)
    cells = shape[0] * shape[1]
    expected = len(MAGIC) + PREFIX.size + header_length + DIGEST_SIZE
    expected += cells * sum(_dtype(name).itemsize for name in names)
    if size != expected:
        raise StateError(f"{path} is truncated or damaged: {size} bytes, its header describes {expected}")
    digest = hashlib.sha256(magic + prefix + header_bytes)
    layers: dict[str, np.ndarray] = {}
    for name in names:
        layer = np.empty(shape, dtype=_dtype(name))
        flat = layer.reshape(-1).view(np.uint8)
        if stream.readinto(flat) != flat.size:
            raise StateError(f"{path} is truncated")
        digest.update(flat)
        layers[name] = layer
    if stream.read(DIGEST_SIZE) != digest.digest():
        raise StateError(f"{path} is damaged: its checksum does not match its contents")
    return SavedState(path, box, saved_shaping, saved_filter, layers)


def _parse_header(
    path: Path, header_bytes: bytes, names: tuple[str, ...]
) -> tuple[CellBox, dict[str, Any], FilterConfig]:
    try:
        header = json.loads(header_bytes)
        x0, y0, x1, y1 = (int(v) for v in header["box"])
        saved_filter = dict(header["filter"])
        saved_shaping = dict(header["shaping"])
        layer_types = dict(header["layers"])
    except (ValueError, TypeError, KeyError, AttributeError) as error:
        raise StateError(f"{path} is damaged: unreadable header ({type(error).__name__})") from None
    if not saved_filter.keys() <= FILTER_KEYS.keys():
        raise StateError(f"{path} is damaged: unreadable header (filter keys {sorted(saved_filter)})")
    try:
        filter_config = FilterConfig(**{FILTER_KEYS[key]: value for key, value in saved_filter.items()})
    except (ValueError, TypeError) as error:
        raise StateError(f"cannot use state {path}: {' '.join(str(error).split())}") from None
    if layer_types != {name: _dtype(name).str for name in names}:
        raise StateError(f"{path} holds other layers than this version's: {sorted(layer_types)}")
    if x1 < x0 or y1 < y0:
        raise StateError(f"{path} is damaged: its box {[x0, y0, x1, y1]} is inside out")
    return CellBox(x0, y0, x1, y1), saved_shaping, filter_config


# -- restoring ------------------------------------------------------------------------
def restore_mapper(state: SavedState, config: MapperConfig) -> OnlineMapper:
    """A mapper of ``config`` holding the saved map; raises StateError if the file was
    shaped by other parameters or does not fit max_cells. A saved kernel other than
    ``config.filter`` is replaced by it (F recomputed from L)."""
    current = shaping(config)
    problems = [
        f"{name} is {state.shaping.get(name)!r} there but {value!r} here"
        for name, value in current.items()
        if state.shaping.get(name) != value
    ]
    problems += [f"unknown setting {name!r}" for name in sorted(state.shaping.keys() - current.keys())]
    if problems:
        raise StateError(f"{state.path} was made with other parameters: {'; '.join(problems)}")
    try:
        mapper = OnlineMapper(replace(config, filter=state.filter))
        mapper.restore(state.box, state.layers)
        if state.filter != config.filter:
            mapper.set_filter(config.filter)
    except (ValueError, MapCapacityError) as error:
        raise StateError(f"cannot use state {state.path}: {' '.join(str(error).split())}") from None
    return mapper


def load_state(path: str | Path, config: MapperConfig) -> OnlineMapper:
    """read_state then restore_mapper: the saved map in a mapper of ``config``."""
    return restore_mapper(read_state(path), config)
