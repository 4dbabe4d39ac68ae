"""``msg-tools export`` keeps the grid: npz/csv round trips, PNGs per message named by job and layer.

Bags are written with the real ``BagWriter`` and rclpy serialization (no DDS). A known synthetic
topography goes through every format and comes back: exactly from npz and csv, through the colormap
from the PNG pixels (within 8-bit colour resolution).
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from picture_helpers import map_boxes, panel_cells, read_png

from msg_tools.arrays import numpy_to_float32_multiarray, numpy_to_image
from msg_tools.bag_writer import BagWriter
from msg_tools.export import HEIGHTMAP_CMAP, PngOptions, file_stem
from msg_tools.grids import ArrayMessage, as_grid, parse_labels

REPO = Path(__file__).resolve().parents[1]
SCAN, IMAGE, PLAIN = "/cell/topography_scan", "/cell/topography_image", "/plain"
SHAPE = (12, 20)
LAYERS = 4


def topography(layer: int) -> np.ndarray:
    """A tilted bump: height grows with x and with the layer (nm)."""
    y, x = np.mgrid[0:SHAPE[0], 0:SHAPE[1]]
    return (layer * 150.0 + 40.0 * x / SHAPE[1] + 25.0 * np.exp(-((x - 12) ** 2 + (y - 5) ** 2) / 8.0)
            ).astype(np.float32)


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    from rclpy.serialization import serialize_message

    path = tmp_path_factory.mktemp("export") / "job_bag"
    with BagWriter(path) as writer:
        writer.add_topic(SCAN, "std_msgs/msg/Float32MultiArray")
        writer.add_topic(IMAGE, "sensor_msgs/msg/Image")
        writer.add_topic(PLAIN, "std_msgs/msg/Float32MultiArray")
        for layer in range(LAYERS):
            t = 1_000_000_000 + layer * 1000
            msg = numpy_to_float32_multiarray(topography(layer)[None], [f"job=j-1;layer={layer}", "rows", "cols"])
            writer.write(SCAN, serialize_message(msg), t)
            writer.write(IMAGE, serialize_message(numpy_to_image(topography(layer), "32FC1", "afm")), t + 1)
        writer.write(PLAIN, serialize_message(numpy_to_float32_multiarray(np.arange(6.0))), 5)
    return path


def export(bag: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "msg_tools.cli", "export", str(bag), *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


# -- pure helpers --------------------------------------------------------------------------------------------
@given(st.dictionaries(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,6}", fullmatch=True),
                       st.from_regex(r"[A-Za-z0-9.-]{0,8}", fullmatch=True), min_size=1, max_size=4))
def test_labels_round_trip(pairs):
    assert parse_labels(";".join(f"{k}={v}" for k, v in pairs.items())) == pairs


def test_labels_grids_and_names():
    assert parse_labels("rows") == {} and parse_labels("") == {} and parse_labels("a=1;rows") == {}
    assert as_grid(np.zeros((1, 1, 3, 4))).shape == (3, 4)
    assert as_grid(np.zeros((2, 3, 4))) is None and as_grid(np.zeros(5)) is None
    message = ArrayMessage(np.zeros((1, 2, 2)), ("job=j-1;layer=7", "rows", "cols"), {"job": "j-1", "layer": "7"})
    assert file_stem("/cell/topography_scan", message, 3) == "cell_topography_scan_job-j-1_layer-0007"
    assert file_stem("/x", ArrayMessage(np.zeros((2, 2))), 3) == "x_00003"
    assert PngOptions(unit="nm").colorbar_label == "nm" and PngOptions().colorbar_label == "value"
    with pytest.raises(ValueError, match="LOW < HIGH"):
        PngOptions(value_range=(2.0, 1.0))


# -- npz and csv: exact round trips ---------------------------------------------------------------------------
@pytest.mark.process
def test_npz_keeps_layout_and_labels(bag, tmp_path):
    out = tmp_path / "scan.npz"
    assert export(bag, "--topic", SCAN, "--to", "npz", "-o", str(out)).returncode == 0
    data = np.load(out)
    assert data["data"].shape == (LAYERS, 1, *SHAPE)
    for layer in range(LAYERS):
        np.testing.assert_array_equal(data["data"][layer, 0], topography(layer))
    assert data["dim_labels"].tolist() == [[f"job=j-1;layer={n}", "rows", "cols"] for n in range(LAYERS)]
    assert data["label_job"].tolist() == ["j-1"] * LAYERS
    assert data["label_layer"].dtype == np.int64 and data["label_layer"].tolist() == list(range(LAYERS))
    image = tmp_path / "image.npz"
    assert export(bag, "--topic", IMAGE, "--to", "npz", "-o", str(image)).returncode == 0
    img = np.load(image)
    assert img["data"].shape == (LAYERS, *SHAPE) and img["dim_labels"][0].tolist() == ["height", "width"]


@pytest.mark.process
def test_csv_one_row_per_pixel_with_job_and_layer(bag, tmp_path):
    out = tmp_path / "scan.csv"
    assert export(bag, "--topic", SCAN, "--to", "csv", "-o", str(out)).returncode == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "log_time_ns,job,layer,row,col,value"
    assert len(lines) == 1 + LAYERS * SHAPE[0] * SHAPE[1]
    rebuilt = np.full((LAYERS, *SHAPE), np.nan)
    for line in lines[1:]:
        _, job, layer, row, col, value = line.split(",")
        assert job == "j-1"
        rebuilt[int(layer), int(row), int(col)] = float(value)
    for layer in range(LAYERS):
        np.testing.assert_array_equal(rebuilt[layer].astype(np.float32), topography(layer))
    plain = tmp_path / "plain.csv"
    assert export(bag, "--topic", PLAIN, "--to", "csv", "-o", str(plain)).returncode == 0
    assert plain.read_text().splitlines()[:2] == ["log_time_ns,index,value", "5,0,0"]


# -- png: by content --------------------------------------------------------------------------------------------
@pytest.mark.process
def test_png_per_message_named_by_job_and_layer_round_trips(bag, tmp_path):
    out = tmp_path / "png"
    res = export(bag, "--topic", SCAN, "--to", "png", "--unit", "nm", "-o", str(out))
    assert res.returncode == 0, res.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == [f"cell_topography_scan_job-j-1_layer-{n:04d}.png" for n in range(LAYERS)]
    sizes = set()
    for layer in range(LAYERS):
        rgb = read_png(out / names[layer])
        sizes.add(rgb.shape)
        heightmap, colorbar = map_boxes(rgb, HEIGHTMAP_CMAP)[:2]
        width, height = heightmap[2] - heightmap[0], heightmap[3] - heightmap[1]
        assert abs(width / height - SHAPE[1] / SHAPE[0]) < 0.05        # rows x cols kept, not a stripe
        assert colorbar[3] - colorbar[1] > 2 * (colorbar[2] - colorbar[0])   # a vertical colour bar beside it
        cells = panel_cells(rgb, heightmap, SHAPE, HEIGHTMAP_CMAP, inset=1)
        truth = topography(layer)
        expected = (truth - truth.min()) / (truth.max() - truth.min())
        assert np.nanmax(np.abs(cells - expected)) < 0.02, layer
    assert sizes == {(500, 600, 3)}


@pytest.mark.process
def test_png_of_an_image_topic_and_a_grid_of_all(bag, tmp_path):
    out = tmp_path / "img"
    assert export(bag, "--topic", IMAGE, "--to", "png", "--pitch-um", "0.5", "--range", "0", "700",
                  "-o", str(out)).returncode == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [f"cell_topography_image_{i:05d}.png" for i in range(LAYERS)]
    rgb = read_png(out / names[3])
    box = map_boxes(rgb, HEIGHTMAP_CMAP)[0]
    cells = panel_cells(rgb, box, SHAPE, HEIGHTMAP_CMAP, inset=1)
    assert np.nanmax(np.abs(cells - np.clip(topography(3) / 700.0, 0, 1))) < 0.02   # the fixed range holds
    grid = tmp_path / "all.png"
    assert export(bag, "--topic", SCAN, "--to", "png", "--grid", "-o", str(grid)).returncode == 0
    maps = [b for b in map_boxes(read_png(grid), HEIGHTMAP_CMAP) if b[2] - b[0] > 60]
    assert len(maps) == LAYERS


@pytest.mark.process
def test_export_refuses_clearly(bag, tmp_path):
    res = export(bag, "--topic", "/missing", "--to", "npz", "-o", str(tmp_path / "x.npz"))
    assert res.returncode == 1 and res.stderr.strip() == f"export: no messages on /missing in {bag}"
    res = export(bag, "--topic", SCAN, "--to", "png", "--range", "5", "1", "-o", str(tmp_path / "p"))
    assert res.returncode == 2 and "LOW < HIGH" in res.stderr and "Traceback" not in res.stderr
