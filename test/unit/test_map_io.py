"""map_server map files (PGM + YAML) and PNG images, read back byte by byte."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from mrf_occupancy_ros.bags.outputs import known_cells
from mrf_occupancy_ros.errors import MapFileError
from mrf_occupancy_ros.files import map_io
from mrf_occupancy_ros.files.map_io import (
    occupancy_to_pixels,
    pixels_to_occupancy,
    read_map,
    read_pgm,
    write_map,
    write_map_pair,
)
from support.images import parse_pgm

RNG = np.random.default_rng(11)
TRINARY = RNG.choice(np.array([-1, 0, 100], dtype=np.int8), size=(7, 11))


def test_trinary_pgm_pixels_and_orientation(tmp_path):
    values = np.full((3, 4), -1, dtype=np.int8)
    values[0, 0] = 100  # lowest y, lowest x
    values[2, 3] = 0  # highest y, highest x
    values[1, 1] = 0
    values[1, 2] = 100
    yaml_path = write_map(tmp_path / "map", values, 0.05, (-1.0, 2.5))
    width, height, pixels = parse_pgm(yaml_path.with_suffix(".pgm"))
    assert (width, height) == (4, 3)
    # First image row = highest y: the map's row 2.
    expected = np.array([[205, 205, 205, 254], [205, 254, 0, 205], [0, 205, 205, 205]], dtype=np.uint8)
    np.testing.assert_array_equal(pixels, expected)


def test_yaml_has_the_map_server_keys(tmp_path):
    yaml_path = write_map(tmp_path / "sub_map.yaml", TRINARY, 0.05, (-3.25, 1.5), "trinary", 0.7, 0.2)
    assert yaml_path == tmp_path / "sub_map.yaml"
    metadata = yaml.safe_load(yaml_path.read_text())
    assert list(metadata) == [
        "image",
        "mode",
        "resolution",
        "origin",
        "negate",
        "occupied_thresh",
        "free_thresh",
    ]
    assert metadata["image"] == "sub_map.pgm"  # relative to the YAML, as map_server resolves it
    assert (tmp_path / "sub_map.pgm").is_file()
    assert metadata["mode"] == "trinary"
    assert metadata["resolution"] == 0.05
    assert metadata["origin"] == [-3.25, 1.5, 0.0]
    assert metadata["negate"] == 0
    assert metadata["occupied_thresh"] == 0.7


@pytest.mark.parametrize("shape", [(7, 11), (1, 1), (1, 30), (40, 1)])
def test_trinary_round_trip_of_free_and_occupied_cells(tmp_path, shape):
    values = RNG.choice(np.array([0, 100], dtype=np.int8), size=shape)
    loaded = read_map(write_map(tmp_path / "map", values, 0.1, (4.0, -2.0)))
    assert loaded.values.dtype == np.int8
    assert loaded.resolution == 0.1 and loaded.origin == (4.0, -2.0, 0.0) and loaded.mode == "trinary"
    np.testing.assert_array_equal(loaded.values, values)


def test_trinary_round_trip_keeps_unknown_cells_unknown(tmp_path):
    # Pixel 205 is occupancy 1 - 205/255 = 0.196; with free_thresh 0.25 in the YAML
    # map_server (and read_map) would load every unknown cell as free.
    loaded = read_map(write_map(tmp_path / "map", TRINARY, 0.05, (0.0, 0.0)))
    assert (TRINARY == -1).any()
    np.testing.assert_array_equal(loaded.values, TRINARY)


def test_scale_pgm_pixels(tmp_path):
    values = np.array([[0, 20, 50, 100, -1]], dtype=np.int8)
    yaml_path = write_map(tmp_path / "scaled", values, 0.05, (0.0, 0.0), mode="scale")
    _, _, pixels = parse_pgm(yaml_path.with_suffix(".pgm"))
    assert pixels.tolist() == [[255, 204, 128, 0, 205]]
    assert yaml.safe_load(yaml_path.read_text())["mode"] == "scale"


def nav2_scale_load(values: np.ndarray, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """What nav2_map_server (map_io.cpp, loadMapFromFile, MapMode::Scale) loads from an opaque
    grey image written from ``values``: occ = 1 - pixel / 255; 100 above occupied_thresh, 0
    below free_thresh, else rint((occ - free) / (occupied - free) * 100)."""
    pixels = np.rint(255.0 - 2.55 * values.astype(np.float64))
    occ = 1.0 - pixels / 255.0
    loaded = np.rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
    loaded[occ > occupied_thresh] = 100
    loaded[occ < free_thresh] = 0
    return loaded.astype(np.int8)


def test_scale_round_trip_keeps_known_extremes_and_unknown(tmp_path):
    values = np.array([[0, 100, -1, 10, 90, -1]], dtype=np.int8)
    loaded = read_map(write_map(tmp_path / "scaled", values, 0.05, (0.0, 0.0), mode="scale"))
    assert loaded.mode == "scale"
    assert loaded.values.tolist() == [[0, 100, -1, 0, 100, -1]]


def test_scale_round_trip_between_thresholds_follows_map_server(tmp_path):
    known = np.arange(0, 101, dtype=np.int8)[None, :]
    loaded = read_map(write_map(tmp_path / "scaled", known, 0.05, (0.0, 0.0), "scale", 0.65, 0.25))
    np.testing.assert_array_equal(loaded.values, nav2_scale_load(known, 0.65, 0.25))


def test_pixel_conversions_are_inverse_for_trinary():
    pixels = occupancy_to_pixels(TRINARY)
    assert pixels.dtype == np.uint8 and pixels.flags.c_contiguous
    np.testing.assert_array_equal(pixels[::-1], np.select([TRINARY == 100, TRINARY == 0], [0, 254], 205))
    with pytest.raises(ValueError, match="map mode"):
        occupancy_to_pixels(TRINARY, "raw")


@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_pixels_of_a_map_larger_than_one_chunk_equal_those_of_the_whole(monkeypatch, mode):
    values = RNG.integers(-128, 128, size=(23, 5), dtype=np.int16).astype(np.int8)
    whole = occupancy_to_pixels(values, mode)
    monkeypatch.setattr(map_io, "PIXEL_CHUNK", 12)  # two rows a chunk, the last one short
    np.testing.assert_array_equal(occupancy_to_pixels(values, mode), whole)
    np.testing.assert_array_equal(whole, occupancy_to_pixels(values.astype(np.int16), mode))


def test_a_map_written_a_chunk_of_rows_at_a_time_is_the_whole_maps_image(monkeypatch, tmp_path):
    """write_map streams the image (no map-sized pixel array): the file is that of the
    whole map's pixels; the known cells are counted a chunk at a time alike."""
    values = RNG.integers(-128, 128, size=(23, 5), dtype=np.int16).astype(np.int8)
    whole = occupancy_to_pixels(values)
    monkeypatch.setattr(map_io, "PIXEL_CHUNK", 12)
    monkeypatch.setattr(map_io, "CHUNK_CELLS", 7)
    assert [len(range(23)[rows]) for rows in map_io.row_chunks(values.shape, 12)] == [2] * 11 + [1]
    write_map(tmp_path / "map.yaml", values, 0.05, (0.0, 0.0))
    np.testing.assert_array_equal(read_pgm(tmp_path / "map.pgm"), whole)
    assert known_cells(values) == int(np.count_nonzero(values >= 0))
    write_map(tmp_path / "empty.yaml", np.zeros((0, 4), dtype=np.int8), 0.05, (0.0, 0.0))
    assert read_pgm(tmp_path / "empty.pgm").shape == (0, 4)


def test_read_map_with_negate_and_a_commented_pgm(tmp_path):
    # negate: p = pixel / 255, so black is free and white occupied.
    (tmp_path / "neg.pgm").write_bytes(
        b"P5\n# made by hand\n3 2\n# still header\n255\n" + bytes([0, 255, 128, 255, 0, 0])
    )
    (tmp_path / "neg.yaml").write_text(
        "image: neg.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 1\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    loaded = read_map(tmp_path / "neg.yaml")
    assert loaded.mode == "trinary" and loaded.resolution == 0.5 and loaded.origin == (1.0, 2.0, 0.0)
    # Image row 0 (top) is the map's highest row.
    assert loaded.values.tolist() == [[100, 0, 0], [0, 100, -1]]
    np.testing.assert_array_equal(read_pgm(tmp_path / "neg.pgm"), [[0, 255, 128], [255, 0, 0]])
    np.testing.assert_array_equal(
        pixels_to_occupancy(np.array([[0, 255, 128]], np.uint8), negate=True, free_thresh=0.196),
        [[0, 100, -1]],
    )


GOOD_YAML = {
    "image": "m.pgm",
    "resolution": 0.05,
    "origin": [0, 0, 0],
    "occupied_thresh": 0.6,
    "free_thresh": 0.2,
}
GOOD_PGM = b"P5\n1 1\n255\n\x00"


@pytest.mark.parametrize(
    ("metadata", "pgm"),
    [
        ({"occupied_thresh": None}, GOOD_PGM),
        ({"image": "missing.pgm"}, None),
        ({"origin": [0, 0]}, GOOD_PGM),
        ({"resolution": "x"}, GOOD_PGM),
        ({}, b"P2\n1 1\n255\n0"),
        ({}, b"P5\n1 1\n65535\n\x00\x00"),
        ("[not, a, mapping", GOOD_PGM),
    ],
    ids=[
        "no_occupied_thresh",
        "missing_image",
        "short_origin",
        "bad_resolution",
        "ascii_pgm",
        "16_bit",
        "bad_yaml",
    ],
)
def test_unreadable_maps_raise_map_file_error(tmp_path, metadata, pgm):
    if isinstance(metadata, dict):
        fields = {k: v for k, v in {**GOOD_YAML, **metadata}.items() if v is not None}
        (tmp_path / "m.yaml").write_text(yaml.safe_dump(fields))
    else:
        (tmp_path / "m.yaml").write_text(metadata)
    if pgm is not None:
        (tmp_path / "m.pgm").write_bytes(pgm)
    with pytest.raises(MapFileError):
        read_map(tmp_path / "m.yaml")
    # The same files with the fault removed load fine.
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(GOOD_YAML))
    (tmp_path / "m.pgm").write_bytes(GOOD_PGM)
    assert read_map(tmp_path / "m.yaml").values.tolist() == [[100]]


def test_write_map_rejects_bad_thresholds(tmp_path):
    with pytest.raises(ValueError):
        write_map(tmp_path / "m", TRINARY, 0.05, (0.0, 0.0), occupied_thresh=0.2, free_thresh=0.6)
    assert not any(tmp_path.iterdir())


def test_write_map_pair_writes_both_maps_trinary_under_their_stems(tmp_path):
    raw = RNG.integers(-1, 101, size=(5, 6)).astype(np.int8)  # scale values: classified on write
    filtered = TRINARY
    directory = tmp_path / "new" / "folder"
    written = write_map_pair(
        directory, raw, filtered, 0.1, (-2.0, 3.5), 0.7, 0.2, raw_stem="grid_raw", filtered_stem="grid"
    )
    names = ["grid_raw.pgm", "grid_raw.yaml", "grid.pgm", "grid.yaml"]
    assert written == [directory / name for name in names]
    assert sorted(path.name for path in directory.iterdir()) == sorted(names)  # no staging folder left
    for stem, values in (("grid_raw", raw), ("grid", filtered)):
        metadata = yaml.safe_load((directory / f"{stem}.yaml").read_text())
        assert metadata["image"] == f"{stem}.pgm" and metadata["mode"] == "trinary"
        assert metadata["origin"] == [-2.0, 3.5, 0.0] and metadata["resolution"] == 0.1
        assert (metadata["occupied_thresh"], metadata["free_thresh"]) == (0.7, 0.196)
        pixels = read_pgm(directory / f"{stem}.pgm")
        np.testing.assert_array_equal(pixels, occupancy_to_pixels(values, "trinary", 0.7, 0.2), err_msg=stem)
    expected_raw = np.where(raw > 70, 100, np.where((raw >= 0) & (raw < 20), 0, -1))
    np.testing.assert_array_equal(read_map(directory / "grid_raw.yaml").values, expected_raw)
    np.testing.assert_array_equal(read_map(directory / "grid.yaml").values, filtered)


def test_write_map_pair_replaces_symlinks_and_replaces_nothing_on_failure(tmp_path, monkeypatch):
    outside = tmp_path / "precious.txt"
    outside.write_text("keep me")
    directory = tmp_path / "maps"
    directory.mkdir()
    (directory / "map.pgm").symlink_to(outside)
    write_map_pair(directory, TRINARY, TRINARY, 0.05, (0.0, 0.0), raw_stem="map_raw", filtered_stem="map")
    assert outside.read_text() == "keep me" and not (directory / "map.pgm").is_symlink()
    np.testing.assert_array_equal(read_pgm(directory / "map.pgm"), occupancy_to_pixels(TRINARY))

    # The filtered map's write fails (disk full) after the raw one's: no file is replaced.
    before = {path.name: path.read_bytes() for path in directory.iterdir()}

    def full_disk_for_the_filtered_map(yaml_path, *args):
        if Path(yaml_path).stem == "map":
            raise OSError(28, "No space left on device")
        return write_map(yaml_path, *args)

    monkeypatch.setattr(map_io, "write_map", full_disk_for_the_filtered_map)
    with pytest.raises(OSError, match="No space left"):
        write_map_pair(
            directory, TRINARY[:2], TRINARY[:2], 0.05, (0.0, 0.0), raw_stem="map_raw", filtered_stem="map"
        )
    assert {path.name: path.read_bytes() for path in directory.iterdir()} == before
