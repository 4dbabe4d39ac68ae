"""A message's signature is transport: it stays in the message, and nothing a user sees names it.

The cell signs every map and scan (``job=<id>;layer=<n>;auth=<tag>`` as the label of the leading
dimension, made by the cell's own :func:`silc_ros.ros.interface.grid_to_msg` with a real run key) and
every diagnostic status (an ``auth`` value). ``msg-tools export`` names files, CSV columns, npz arrays
and titles by job and layer only; the recorded labels keep the tag (``dim_labels``), so the bag still
verifies. The supervisor's discovery line shows the readers of each ready report, not its tag.
"""
from __future__ import annotations

import contextlib
import csv
import io
import struct
from pathlib import Path

import numpy as np
import pytest

from msg_tools.bag_writer import BagWriter
from msg_tools.cli import main
from msg_tools.grids import decode_array_message
from silc_ros.cell.auth import CellKey, new_token
from silc_ros.cell.messages import DIAG_CONTROLLER_READY, OK, Status
from silc_ros.cell.supervisor_job import GraphView, SupervisorJob, SupervisorOptions
from silc_ros.ros.interface import grid_to_msg, msg_to_grid

JOB, TOPIC, LAYERS, SHAPE = "job-signed-7", "/topography_scan", 3, (6, 9)
KEY = CellKey.from_hex(new_token())


def png_text(path: Path) -> dict[str, str]:
    """The ``tEXt`` chunks of a PNG (matplotlib writes its ``metadata`` there), read by the PNG layout."""
    data, found, at = path.read_bytes(), {}, 8
    while at < len(data):
        length, kind = struct.unpack(">I4s", data[at:at + 8])
        if kind == b"tEXt":
            key, _, value = data[at + 8:at + 8 + length].partition(b"\0")
            found[key.decode("latin-1")] = value.decode("latin-1")
        at += 12 + length
    return found


def scan(layer: int) -> np.ndarray:
    return (np.arange(np.prod(SHAPE), dtype=np.float32).reshape(SHAPE) + 150.0 * layer)


@pytest.fixture(scope="module")
def signed_bag(tmp_path_factory) -> Path:
    from rclpy.serialization import serialize_message
    path = tmp_path_factory.mktemp("signed") / "job"
    with BagWriter(path) as writer:
        writer.add_topic(TOPIC, "std_msgs/msg/Float32MultiArray")
        for layer in range(LAYERS):
            writer.write(TOPIC, serialize_message(grid_to_msg(scan(layer), JOB, layer, KEY)), 1_000 + layer)
    return path


def tags(bag: Path) -> list[str]:
    """The 32-hex-digit tags of the bag's messages, read back through the cell's own decoder."""
    from msg_tools.bag_reader import deserialize, read_bag
    found = [msg_to_grid(deserialize(m)).auth for m in read_bag(bag, topics=[TOPIC])]
    assert len(found) == LAYERS and all(len(t) >= 32 for t in found), found
    return found


def export(*args: str) -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        code = main(["export", *args])
    assert code == 0, out.getvalue()


def assert_no_tag(text: str, bag_tags: list[str]) -> None:
    assert "auth" not in text and not any(t in text for t in bag_tags), text


def test_the_label_keeps_the_tag_and_the_identity_drops_it(signed_bag):
    bag_tags = tags(signed_bag)
    from msg_tools.bag_reader import deserialize, read_bag
    message = decode_array_message(deserialize(next(read_bag(signed_bag))))
    assert message.identity == {"job": JOB, "layer": "0"}
    assert message.tags == {"auth": bag_tags[0]}
    assert message.dim_labels[0] == f"job={JOB};layer=0;auth={bag_tags[0]}"


def test_png_files_and_titles_name_job_and_layer_only(signed_bag, tmp_path):
    bag_tags = tags(signed_bag)
    export(str(signed_bag), "--topic", TOPIC, "--to", "png", "-o", str(tmp_path / "pngs"))
    names = sorted(p.name for p in (tmp_path / "pngs").iterdir())
    assert names == [f"topography_scan_job-{JOB}_layer-{layer:04d}.png" for layer in range(LAYERS)]
    for path in (tmp_path / "pngs").iterdir():
        title = png_text(path)["Title"]
        assert_no_tag(title, bag_tags)
        assert JOB in title and "layer" in title
    export(str(signed_bag), "--topic", TOPIC, "--to", "png", "--grid", "-o", str(tmp_path / "grid.png"))
    assert_no_tag(png_text(tmp_path / "grid.png")["Title"], bag_tags)


def test_csv_and_npz_carry_job_and_layer_not_the_tag(signed_bag, tmp_path):
    bag_tags = tags(signed_bag)
    export(str(signed_bag), "--topic", TOPIC, "--to", "csv", "-o", str(tmp_path / "s.csv"))
    with (tmp_path / "s.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["log_time_ns", "job", "layer", "row", "col", "value"]
    assert len(rows) == 1 + LAYERS * SHAPE[0] * SHAPE[1]
    assert_no_tag((tmp_path / "s.csv").read_text(), bag_tags)
    export(str(signed_bag), "--topic", TOPIC, "--to", "npz", "-o", str(tmp_path / "s.npz"))
    with np.load(tmp_path / "s.npz") as npz:
        assert sorted(npz.files) == ["data", "dim_labels", "label_job", "label_layer", "log_time_ns"]
        assert list(npz["label_layer"]) == list(range(LAYERS))
        np.testing.assert_array_equal(npz["data"][:, 0], np.stack([scan(i) for i in range(LAYERS)]))
        # the recorded layout stays verbatim: the tags are there for whoever verifies the bag
        assert [label.split(";auth=")[1] for label in npz["dim_labels"][:, 0]] == bag_tags


def test_the_supervisors_discovery_line_shows_readers_not_the_tag():
    sup = SupervisorJob(SupervisorOptions(job_id=JOB, layers=1), 0.0, key=KEY)
    values = {"pulse_width_map": "2", "diagnostics": "2", "job_reference": "1"}
    tag = KEY.status_tag(OK, DIAG_CONTROLLER_READY, "ready", "/", values)
    sup.on_statuses([Status(OK, DIAG_CONTROLLER_READY, "ready", "/", {**values, "auth": tag})], 0.5)
    lines = [o.text for o in sup.tick(2.5, GraphView()) if hasattr(o, "text")]   # reported after 2 s
    line = next(text for text in lines if "ready reports" in text)
    assert "controller/ready (pulse_width_map 2, diagnostics 2, job_reference 1)" in line, line
    assert "auth" not in line and tag not in line
