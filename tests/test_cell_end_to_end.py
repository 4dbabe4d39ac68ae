"""``silc-cell`` end to end: exit code, bag read back with rosbags, metrics equal ``simulate``, loopback only."""
from __future__ import annotations

import os
import subprocess
import threading

import numpy as np

from cell_bags import read_with_rosbags, rosbags_grid
from cell_processes import REPO, cell_cmd, descendants, sample_sockets
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import simulate
from silc_ros.model.plant import PrinterConfig
from silc_ros.ros.bag_record import read_cell_bag

LAYERS = 25
GRID = (24, 24)
METRICS = ("layer_error", "total_error", "roughness_nm", "model_uncertainty")


def _is_loopback(proto: str, address: str) -> bool:
    if proto.endswith("6"):
        if address == "00000000000000000000000001000000":            # ::1
            return True
        if address.startswith("0000000000000000FFFF0000"):            # ::ffff:a.b.c.d
            return address[-2:] == "7F"
        return False
    return address[-2:] == "7F"                                      # 127.x.x.x (little-endian hex)


def test_cell_job_bag_metrics_and_loopback(ros_env, tmp_path):
    bag = tmp_path / "cell_bag"
    report = tmp_path / "report.png"
    summary = tmp_path / "summary.json"
    cmd = cell_cmd("--test", "4", "--layers", str(LAYERS), "--seed", "3", "--bag", str(bag), "--report",
                   str(report), "--grid", f"{GRID[0]}x{GRID[1]}", "--summary-json", str(summary))
    proc = subprocess.Popen(cmd, cwd=REPO, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    seen: dict[int, set] = {}
    stop = threading.Event()
    sampler = threading.Thread(target=sample_sockets, args=(lambda: descendants(proc.pid) - {proc.pid}, seen, stop),
                               daemon=True)
    sampler.start()
    try:
        out, err = proc.communicate(timeout=150)
    finally:
        stop.set()
        sampler.join(timeout=5)
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
            proc.wait()
    assert proc.returncode == 0, f"stdout:\n{out}\nstderr:\n{err}"
    progress = [line for line in out.splitlines() if line.startswith("[supervisor] layer ")]
    assert len(progress) == LAYERS
    assert f"bag: {bag}" in out and str(report) in out
    assert report.stat().st_size > 10_000 and summary.exists()

    # no process of the cell had a socket on a non-loopback address
    assert len(seen) >= 4, f"sampled sockets of too few cell processes: {seen}"
    bad = {pid: [s for s in socks if not _is_loopback(*s)] for pid, socks in seen.items()}
    assert not any(bad.values()), f"non-loopback sockets: {bad}"

    # every message decodes with the independent rosbags reader
    messages = read_with_rosbags(bag)
    by_topic: dict[str, list] = {}
    for topic, msgtype, msg in messages:
        by_topic.setdefault(topic, []).append((msgtype, msg))
    assert set(by_topic) == {"/job_command", "/pulse_width_map", "/topography_scan", "/topography_image",
                             "/diagnostics", "/job_reference"}
    scans = [rosbags_grid(m) for _, m in by_topic["/topography_scan"]]
    maps = [rosbags_grid(m) for _, m in by_topic["/pulse_width_map"]]
    assert [layer for _, layer, _ in scans] == list(range(0, LAYERS + 1))
    assert [layer for _, layer, _ in maps] == list(range(1, LAYERS + 1))
    assert len({job for job, _, _ in scans + maps}) == 1
    images = [m for _, m in by_topic["/topography_image"]]
    assert len(images) == LAYERS + 1
    first = images[0]
    assert (first.encoding, first.height, first.width, first.step, first.header.frame_id) == \
        ("32FC1", GRID[0], GRID[1], 4 * GRID[1], "afm")
    np.testing.assert_array_equal(np.frombuffer(bytes(first.data), "<f4").reshape(GRID), scans[0][2])

    # metrics from the bag equal silc-sim's for the same test and seed
    record = read_cell_bag(bag)
    assert record.duplicates == 0 and record.layers == LAYERS
    # the bag knows its job by itself: metadata.yaml custom_data, and the reference it was printed against
    custom = record.custom_data
    assert (custom["job_id"], custom["layers"], custom["seed"], custom["grid"], custom["test"], custom["pattern"]) \
        == (record.job_id, str(LAYERS), "3", f"{GRID[0]}x{GRID[1]}", "test4", "flat")
    assert "-p seed:=3" in custom["printer_params"] and "-p preset:=test4" in custom["controller_params"]
    np.testing.assert_array_equal(record.reference.increment_at(LAYERS), np.full(GRID, 150.0))
    from_bag = record.metrics()
    sim = simulate(preset("test4"), PrinterConfig(rows=GRID[0], cols=GRID[1], seed=3), LAYERS, keep_maps=True)
    assert len(from_bag) == LAYERS
    for name in METRICS:
        np.testing.assert_allclose([getattr(m, name) for m in from_bag], sim.series(name), rtol=1e-5, err_msg=name)
    for layer in range(1, LAYERS + 1):
        np.testing.assert_allclose(record.maps[layer], sim.pulse_widths_us[layer - 1], rtol=1e-6)
        np.testing.assert_allclose(record.scans[layer], sim.scans_nm[layer - 1], rtol=1e-5, atol=1e-3)


def test_cell_run_to_run_on_a_persistent_vertex_equals_simulate(ros_env, tmp_path):
    """Altın et al.'s experiment in the cell: the printer node gets the vertex as ``kernel_offset``."""
    from silc_ros.analysis.run_to_run import persistent_vertex, run_to_run_config
    from silc_ros.laws.presets import no_silc_design
    from silc_ros.loop.simulator import preprint_pulse_width_us

    iterations, seed = 12, 5
    base = PrinterConfig(rows=GRID[0], cols=GRID[1])
    vertex = persistent_vertex(base.kernel, GRID, 1.0, 2.75)
    config = run_to_run_config(0.25, seed, base, vertex.offset)
    offset = "[" + ",".join(repr(float(v)) for v in vertex.offset.ravel()) + "]"
    bag = tmp_path / "r2r"
    cmd = cell_cmd("--algorithm", "no_silc", "--q", "1", "--s", "1e-4", "--r", "1e-2", "--run-to-run",
                   "--noise-mode", "interval", "--layers", str(iterations), "--seed", str(seed),
                   "--grid", f"{GRID[0]}x{GRID[1]}", "--bag", str(bag), "--no-report",
                   "--printer-param", "interval_halfwidth:=0.25", "--printer-param", "repetitive_error:=0.0",
                   "--printer-param", "spreading_per_nm:=0.0", "--printer-param", f"kernel_offset:={offset}",
                   # the pre-print measures the printer's true gain; the controller node is told it
                   "--controller-param", f"first_pulse_width_us:={preprint_pulse_width_us(config)!r}")
    proc = subprocess.run(cmd, cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    record = read_cell_bag(bag)
    assert record.duplicates == 0 and record.layers == iterations
    assert record.printer_config["kernel_offset_nm_per_um"] == vertex.offset.tolist()
    assert record.printer_config["run_to_run"] is True
    sim = simulate(no_silc_design(1.0, 1e-4, 1e-2), config, iterations, keep_maps=True)
    from_bag = record.metrics()
    for name in ("layer_error", "roughness_nm"):
        np.testing.assert_allclose([getattr(m, name) for m in from_bag], sim.series(name), rtol=1e-5, err_msg=name)
    for layer in range(1, iterations + 1):
        np.testing.assert_allclose(record.maps[layer], sim.pulse_widths_us[layer - 1], rtol=1e-6)
