"""Identification from a calibration job on the emulator (silc_ros.ident, silc-ident, silc-rmc --model).

The identification sees maps and scans only; the printer's truth (its per-layer kernels
``EjetPrinter.layer_kernel``, its nominal kernel and variance) is read here to check it.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from silc_ros.cli.ident import main as ident_main
from silc_ros.cli.rmc import main as rmc_main
from silc_ros.cli.sim import main as sim_main
from silc_ros.ident import CalibrationLayer, IdentificationError, identify, load_model, make_plan, save_model
from silc_ros.ident.model_file import IdentifiedModel
from silc_ros.loop.calibration_job import print_plan
from silc_ros.model.plant import EjetPrinter, PrinterConfig

SEED = 1


@pytest.fixture(scope="module")
def job():
    """A 10-layer calibration job at 100 x 100 (8 random, 2 uniform), the printer's defaults."""
    config = PrinterConfig(seed=SEED)
    plan = make_plan(config.shape, seed=SEED)
    scans = print_plan(config, plan.pulse_width_us)
    layers = [CalibrationLayer(plan.pulse_width_us[i], scans[i], scans[i + 1], "job", i + 1)
              for i in range(plan.layers)]
    truth = EjetPrinter(config)
    kernels = np.stack([truth.layer_kernel(i + 1) for i in range(plan.layers)])
    return config, plan, scans, layers, kernels, identify(layers)


def test_every_layer_kernel_within_5_percent(job):
    config, plan, _, _, kernels, model = job
    random = [i for i, kind in enumerate(plan.kinds) if kind == "random"]
    errors = [np.linalg.norm(estimate - kernels[i]) / np.linalg.norm(kernels[i])
              for estimate, i in zip(model.layer_kernels_nm_per_um, random)]
    assert len(errors) == 8 and max(errors) < 0.05
    # the spreading's bias is reported, and is what the plain least squares would have left
    assert 0 < np.mean(model.spreading["kernel_bias_relative"]) < 0.05
    assert 0.5 * config.spreading_per_nm < model.spreading["coefficient_mean_per_nm"] < 1.5 * config.spreading_per_nm


def test_calibration_variance_bounds_and_noise(job):
    config, plan, _, _, kernels, model = job
    assert abs(model.exponent / config.calibration.exponent - 1) < 0.02
    assert model.exponent_interval[0] < model.exponent < model.exponent_interval[1]
    repeatable = config.kernel * (1 + config.repetitive_error)
    printer_relative = config.noise_variance / (1 + config.repetitive_error) ** 2   # per tap, of the repeatable kernel
    assert abs(model.relative_variance / printer_relative - 1) < 0.25
    assert np.linalg.norm(model.kernel_nm_per_um - repeatable) <= model.kernel_confidence_bound_nm_per_um
    random = np.array([kind == "random" for kind in plan.kinds])
    inside = (kernels[random] >= model.interval_lower_nm_per_um) & (kernels[random] <= model.interval_upper_nm_per_um)
    assert inside.mean() >= 0.95
    assert 0.5 * config.scan_noise_nm < model.scan_noise_nm < 1.5 * config.scan_noise_nm
    assert model.uniform_calibration["layers"] == 2


def test_confidence_bound_shrinks_as_one_over_sqrt_layers(job):
    *_, layers, _, model = job
    half = identify(layers[:4] + layers[8:])
    ratio = half.kernel_confidence_bound_nm_per_um / model.kernel_confidence_bound_nm_per_um
    assert 1.1 < ratio < 2.5            # sqrt(8/4) = 1.41 times the pooled variance's ratio


def test_model_file_round_trip_and_defects(job, tmp_path):
    *_, model = job
    path = save_model(model, tmp_path / "model.json")
    again = load_model(path)
    assert np.array_equal(again.kernel_nm_per_um, model.kernel_nm_per_um)
    assert again.calibration == model.calibration and again.provenance == model.provenance
    data = json.loads(path.read_text())
    data["interval_lower_nm_per_um"][2][2] = data["interval_upper_nm_per_um"][2][2] + 1
    with pytest.raises(IdentificationError, match="exceeds"):
        IdentifiedModel.from_dict(data)
    data = json.loads(path.read_text())
    del data["exponent"]
    with pytest.raises(IdentificationError, match="lacks the fields exponent"):
        IdentifiedModel.from_dict(data)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(IdentificationError, match="not JSON"):
        load_model(tmp_path / "bad.json")


def test_plan_print_identify_certify_run(tmp_path, capsys):
    """The README's steps: plan, print it (the emulator), identify, certify, simulate from the model."""
    plan, record, model = tmp_path / "plan.npz", tmp_path / "calib.npz", tmp_path / "model.json"
    assert ident_main(["--plan", str(plan), "--grid", "48x48", "--random-layers", "6"]) == 0
    assert sim_main(["--calibration-job", str(plan), "--calibration-out", str(record), "--grid", "48x48",
                     "--seed", "4"]) == 0
    assert ident_main([str(record), "--output", str(model)]) == 0
    assert load_model(model).shape == (48, 48)
    capsys.readouterr()
    assert rmc_main(["--model", str(model), "--rows", "48", "--cols", "48", "--s", "0.1", "--r", "1e-3"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("CERTIFIED: NO-SILC q=1 s=0.1 r=0.001")
    assert rmc_main(["--model", str(model), "--rows", "48", "--cols", "48", "--s", "1e-4", "--r", "1e-2"]) == 1
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("NOT CERTIFIED") and "raise s to ≥" in line
    assert rmc_main(["--model", str(model), "--run-to-run"]) == 2      # not silently ignored: one line
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--run-to-run prints on the emulator's own interval plant" in err[0], err
    assert sim_main(["--model", str(model), "--grid", "48x48", "--layers", "3", "--quiet",
                     "--json", str(tmp_path / "run.json")]) == 0
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["config"]["design_printer"]["kernel_nm_per_um"] == load_model(model).design_kernel_nm_per_um.tolist()
    # a campaign from the model: the law and the learner designed on it; build 1 is that law alone, bit for bit
    assert sim_main(["--model", str(model), "--grid", "48x48", "--layers", "3", "--builds", "2", "--quiet",
                     "--json", str(tmp_path / "builds.json")]) == 0
    (campaign,) = next(iter(json.loads((tmp_path / "builds.json").read_text())["campaigns"].values()))
    assert campaign["config"]["design_printer"]["kernel_nm_per_um"] == run["config"]["design_printer"][
        "kernel_nm_per_um"]
    def figures(layers):
        return [(m["layer_error"], m["total_error"], m["roughness_nm"]) for m in layers]
    assert figures(campaign["builds"][0]["layers"]) == figures(run["layers"])
    assert figures(campaign["builds"][1]["layers"]) != figures(run["layers"])


@pytest.mark.parametrize("case, message", [
    ("uniform", "too few layers for the unknowns: uniform maps only"),
    ("one", "too few layers for the unknowns: 1 random-pulse layer"),
    ("grid", "grid"),
    ("nan", "NaN"),
    ("empty", "no pulse-width maps"),
])
def test_bad_data_is_one_line_and_exit_2(job, tmp_path, capsys, case, message):
    _, plan, scans, *_ = job
    maps = plan.pulse_width_us
    if case == "uniform":
        maps, scans = maps[8:], scans[8:]
    elif case == "one":
        maps, scans = maps[:1], scans[:2]
    elif case == "grid":
        scans = scans[:, :, :50]
    elif case == "nan":
        scans = scans.copy()
        scans[3, 5, 5] = np.nan
    elif case == "empty":
        maps, scans = maps[:0], scans[:1]
    np.savez(tmp_path / "record.npz", pulse_width_us=maps, scans_nm=scans)
    capsys.readouterr()
    assert ident_main([str(tmp_path / "record.npz"), "-o", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("silc-ident: error:") and message in err
    assert not (tmp_path / "m.json").exists()


def test_identify_from_a_recorded_bag_and_a_bag_without_maps(tmp_path, capsys):
    """A recorded job of this project (bags/test4_seed0, a SILC-MPC job) is read, and refused: its maps are
    smooth, they cannot identify a kernel (a calibration job's random maps can); the same bag without its
    pulse-width maps is refused too. One line each, exit 2."""
    from pathlib import Path

    from msg_tools.bag_reader import read_bag
    from msg_tools.bag_writer import BagWriter

    bag = Path(__file__).resolve().parents[1] / "bags" / "test4_seed0"
    assert ident_main([str(bag), "-o", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{bag} layer" in err and "rank-deficient layer" in err
    writer = BagWriter(tmp_path / "no_maps")
    for message in read_bag(bag):
        if not message.topic.endswith("pulse_width_map"):
            writer.add_topic(message.topic, message.type_name)
            writer.write(message.topic, message.data, message.log_time_ns)
    writer.close()
    capsys.readouterr()
    assert ident_main([str(tmp_path / "no_maps"), "-o", str(tmp_path / "n.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "has no pulse-width maps" in err


def test_calibration_job_in_the_cell_is_recorded_and_identifies(ros_env, tmp_path):
    """``silc-cell --calibration-job``: the controller node replays the plan (parameter calibration_plan), the
    bag holds the plan's maps and the scans, silc-ident identifies from the bag; ``--model`` is checked up
    front (a bad file: one line, exit 2)."""
    import subprocess

    from cell_processes import REPO, cell_cmd
    from silc_ros.ros.bag_record import read_cell_bag

    plan_path, bag, model = tmp_path / "plan.npz", tmp_path / "calib_bag", tmp_path / "model.json"
    assert ident_main(["--plan", str(plan_path), "--grid", "32x32", "--random-layers", "5",
                       "--uniform-pulses-us", "800"]) == 0
    cmd = cell_cmd("--calibration-job", str(plan_path), "--seed", "2", "--grid", "32x32", "--bag", str(bag),
                   "--no-report")
    proc = subprocess.run(cmd, cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    record = read_cell_bag(bag)
    plan = np.load(plan_path)["pulse_width_us"]
    assert sorted(record.maps) == list(range(1, 7))
    for layer, expected in enumerate(plan, start=1):
        np.testing.assert_array_equal(record.maps[layer], expected)
    assert ident_main([str(bag), "-o", str(model)]) == 0
    assert load_model(model).layer_kernels_nm_per_um.shape[0] == 5
    # a job designed on the model: the controller node (parameter model_file) pre-prints with its gain and
    # calibration, not the defaults
    from silc_ros.loop.simulator import preprint_pulse_width_us
    run = subprocess.run(cell_cmd("--model", str(model), "--layers", "2", "--grid", "32x32", "--seed", "2",
                                  "--bag", str(tmp_path / "designed"), "--no-report"),
                         cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=150)
    assert run.returncode == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    believed = load_model(model).nominal_config(PrinterConfig(rows=32, cols=32))
    first = read_cell_bag(tmp_path / "designed").maps[1]
    np.testing.assert_allclose(first, preprint_pulse_width_us(believed), rtol=1e-6)
    assert abs(float(first.mean()) - preprint_pulse_width_us(PrinterConfig(rows=32, cols=32))) > 1.0
    (tmp_path / "bad.json").write_text("{}")
    bad = subprocess.run(cell_cmd("--model", str(tmp_path / "bad.json"), "--layers", "2", "--grid", "32x32",
                                  "--bag", str(tmp_path / "x")), cwd=REPO, env=ros_env, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "is not a silc-ros identified model file" in bad.stderr
