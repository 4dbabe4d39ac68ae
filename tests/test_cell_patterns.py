"""Patterned and constrained jobs in the ROS cell: the same reference and law as silc-sim, the same metrics.

Real ``silc-cell`` runs (recorder, printer, controller, supervisor as processes over DDS). The
simulation side builds its job with the same functions silc-sim uses (``job_reference``,
``DesignOptions``/``build_design``, ``simulate``); the cell's live metrics (the supervisor's summary),
the metrics recomputed from the bag, and every scan and map equal the simulation's.
"""
from __future__ import annotations

import json
import signal
import subprocess

import numpy as np
import pytest

from cell_bags import assert_same_reference
from cell_processes import REPO, cell_cmd
from silc_ros.laws.design import DesignOptions, build_design
from silc_ros.loop.simulator import simulate
from silc_ros.model.patterns import job_reference, read_error_weights
from silc_ros.model.plant import PrinterConfig
from silc_ros.ros.bag_record import merged_record

GRID = (24, 24)
METRICS = ("layer_error", "total_error", "roughness_nm", "model_uncertainty")


def _simulation(options: DesignOptions, pattern: str, layers: int, seed: int, keep_out=None):
    config = PrinterConfig(rows=GRID[0], cols=GRID[1], seed=seed)
    reference = job_reference(pattern, GRID, 150.0, keep_out)
    design = build_design(options, calibration=config.calibration, reference=reference)
    return reference, simulate(design, config, layers, reference=reference, keep_maps=True)


def _assert_cell_equals_simulation(bag, reference, sim, layers: int) -> None:
    record = merged_record(bag, None)
    assert record.layers == layers and sorted(record.maps) == list(range(1, layers + 1))
    assert_same_reference(record.reference, reference, layers)          # recorded in the bag (job_reference)
    for layer in range(1, layers + 1):
        np.testing.assert_array_equal(record.maps[layer], sim.pulse_widths_us[layer - 1], err_msg=f"map {layer}")
        np.testing.assert_array_equal(record.scans[layer], sim.scans_nm[layer - 1], err_msg=f"scan {layer}")
    live = json.loads((bag / "cell" / "summary.json").read_text())["metrics"]    # the supervisor's, live
    for name in METRICS:
        expected = sim.series(name)
        np.testing.assert_allclose([m[name] for m in live], expected, rtol=1e-12, err_msg=f"live {name}")
        np.testing.assert_allclose([getattr(m, name) for m in record.metrics()], expected, rtol=1e-12,
                                   err_msg=f"from the bag {name}")


def _run(ros_env, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    proc = subprocess.run(cell_cmd(*args), cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc


def test_pad_with_the_constrained_law_equals_silc_sim(ros_env, tmp_path):
    layers, seed = 8, 2
    bag = tmp_path / "pad"
    _run(ros_env, "--test", "4", "--algorithm", "silc_mpc_constrained", "--pattern", "pad", "--margin-weight", "0.2",
         "--grid", f"{GRID[0]}x{GRID[1]}", "--layers", str(layers), "--seed", str(seed), "--bag", str(bag),
         "--no-report")
    options = DesignOptions(preset="test4", algorithm="silc_mpc_constrained", margin_weight=0.2)
    reference, sim = _simulation(options, "pad", layers, seed)
    _assert_cell_equals_simulation(bag, reference, sim, layers)
    record = merged_record(bag, None)
    custom = record.custom_data
    assert custom["pattern"] == "pad" and "margin weight 0.2" in custom["law"]
    # the report's part pictures draw the recorded reference beside the result
    from silc_ros.cli.cell import _part_pictures
    np.testing.assert_array_equal(_part_pictures(record)["desired_nm"], reference.total_nm(layers))
    assert "-p algorithm:=silc_mpc_constrained" in custom["controller_params"]
    assert "-p margin_weight:=0.2" in custom["controller_params"]


def test_layer_dependent_pattern_equals_silc_sim(ros_env, tmp_path):
    """The stopping staircase: bands stop after 5 and 10 layers; Δg_d(l) and g_d(l) change with the layer."""
    layers, seed = 12, 4
    bag = tmp_path / "stairs"
    _run(ros_env, "--test", "4", "--pattern", "stopping-staircase", "--grid", f"{GRID[0]}x{GRID[1]}",
         "--layers", str(layers), "--seed", str(seed), "--bag", str(bag), "--no-report")
    reference, sim = _simulation(DesignOptions(preset="test4"), "stopping_staircase", layers, seed)
    assert reference.layer_dependent
    _assert_cell_equals_simulation(bag, reference, sim, layers)


def test_resume_carries_pattern_keep_out_and_constrained_weights(ros_env, tmp_path):
    """Interrupted mid-job and resumed without any option; the pattern's files may be gone by then."""
    layers, seed = 8, 1
    mask = np.zeros(GRID)
    mask[10:13, 10:14] = 1
    np.save(tmp_path / "mask.npy", mask)
    weights = np.where(job_reference("pad", GRID).film_mask, 1.0, 0.3)
    np.save(tmp_path / "w.npy", weights)
    bag = tmp_path / "job"
    cmd = cell_cmd("--test", "4", "--algorithm", "silc_mpc_constrained", "--pattern", "pad", "--keep-out",
                   str(tmp_path / "mask.npy"), "--error-weights", str(tmp_path / "w.npy"), "--roughness-weight", "2",
                   "--grid", f"{GRID[0]}x{GRID[1]}", "--layers", str(layers), "--seed", str(seed), "--bag", str(bag),
                   "--no-report", "--pace", "0.4")
    proc = subprocess.Popen(cmd, cwd=REPO, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("[supervisor] layer   3/"):
            proc.send_signal(signal.SIGINT)
            break
    rest, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, "".join(lines) + rest
    (tmp_path / "mask.npy").unlink()
    (tmp_path / "w.npy").unlink()
    resumed = _run(ros_env, "--resume", str(bag))
    assert "resuming into" in resumed.stdout
    options = DesignOptions(preset="test4", algorithm="silc_mpc_constrained", roughness_weight=2.0,
                            error_weight_map=read_error_weights(bag / "cell" / "error_weights.npy"))
    np.testing.assert_array_equal(options.error_weight_map, weights)
    np.save(tmp_path / "mask_again.npy", mask)
    reference, sim = _simulation(options, "pad", layers, seed, keep_out=str(tmp_path / "mask_again.npy"))
    _assert_cell_equals_simulation(bag, reference, sim, layers)
    stored = json.loads((bag / "cell" / "job.json").read_text())["options"]
    assert stored["pattern"] == "pad" and stored["roughness_weight"] == 2.0 and stored["keep_out"]


@pytest.mark.process
def test_bad_pattern_options_are_one_line_before_anything_starts(tmp_path):
    """Refused by silc-cell itself (the same builders as silc-sim): exit 2, one line, no bag directory."""
    mask = tmp_path / "mask.npy"
    np.save(mask, np.ones((3, 3)))
    cases = {("--pattern", "nope"): "unknown pattern 'nope'",
             ("--pattern", str(tmp_path / "gone.png")): "No such file",
             ("--margin-weight", "0.2"): "need the silc_mpc_constrained law",
             # a mask of another size is resampled to the grid, as a pattern file: this one keeps out everything
             ("--pattern", "pad", "--keep-out", str(mask)): "the film region is empty",
             ("--test", "2", "--pattern", "pad", "--error-weights", str(mask)): "need the silc_mpc_constrained law"}
    for args, expected in cases.items():
        bag = tmp_path / "never"
        proc = subprocess.run(cell_cmd(*args, "--bag", str(bag)), cwd=REPO, capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert proc.stderr.count("\n") == 1 and expected in proc.stderr, (args, proc.stderr)
        assert not bag.exists()
