"""Controller state, the simulation loop, the reproduction of Afkhami et al.'s findings, and silc-sim."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from silc_ros.laws.presets import PRESETS, preset
from silc_ros.loop.simulator import build_controller, simulate
from silc_ros.model.metrics import compute_layer_metrics
from silc_ros.model.plant import EjetPrinter, PrinterConfig
from silc_ros.model.references import flat_film

SMALL = PrinterConfig(rows=32, cols=32)


def test_simulation_is_deterministic_bit_for_bit():
    a = simulate(preset(4), SMALL.with_(seed=3), 6, keep_maps=True)
    b = simulate(preset(4), SMALL.with_(seed=3), 6, keep_maps=True)
    assert all(np.array_equal(x, y) for x, y in zip(a.scans_nm + a.pulse_widths_us, b.scans_nm + b.pulse_widths_us))
    assert [m.layer_error for m in a.metrics] == [m.layer_error for m in b.metrics]


def test_controller_restored_from_checkpoint_continues_identically():
    config = SMALL.with_(seed=1)
    reference = flat_film(config.shape)
    printer = EjetPrinter(config)
    controller = build_controller(preset(6), config, reference)
    pulse = controller.start(printer.scan())
    maps, checkpoint = [], None
    for layer in range(1, 6):
        printer.print_layer(pulse)
        pulse, _ = controller.update(printer.scan())
        maps.append(pulse)
        if layer == 2:
            checkpoint = controller.state()
            scans_after = []
        elif checkpoint is not None:
            scans_after.append(printer.scan())
    fresh = build_controller(preset(6), config, reference)
    fresh.restore(**checkpoint)
    replayed = [fresh.update(scan)[0] for scan in scans_after]
    assert all(np.array_equal(x, y) for x, y in zip(replayed, maps[2:]))


def test_controller_output_is_float32_and_saturated_to_limits():
    config = SMALL.with_(calibration=SMALL.calibration.__class__(max_pulse_us=1100.0))
    result = simulate(preset(1), config, 4, keep_maps=True)
    for pulse in result.pulse_widths_us:
        assert pulse.dtype == np.float32 and pulse.min() >= 0 and pulse.max() <= 1100.0


def test_controller_refuses_bad_scans():
    config = SMALL
    controller = build_controller(preset(2), config, flat_film(config.shape))
    controller.start(np.zeros(config.shape, np.float32))
    with pytest.raises(ValueError, match="shape"):
        controller.update(np.zeros((3, 3), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        controller.update(np.full(config.shape, np.nan, np.float32))
    assert controller.layer == 0


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_learns_the_repetitive_error_on_an_lti_plant(name):
    """Noise and LPV off, 10 % repetitive error: the layer error is learned; total error too unless
    the design weights the layer error more (test 3 lets total error drift, as Afkhami et al. Fig. 4b shows)."""
    config = SMALL.with_(noise_variance=0.0, spreading_per_nm=0.0, scan_noise_nm=0.0)
    result = simulate(preset(name), config, 25)
    layer, total = result.series("layer_error"), result.series("total_error")
    assert layer[-1] < 0.5 * max(layer)
    q = preset(name).weights.q
    if q[1] >= q[0]:
        assert total[-1] < 0.5 * total[0]
    else:
        assert total[-1] > total[0]


def test_seed_a_findings_hold_on_a_few_seeds():
    """Layer-error emphasis (test 3) vs total-error emphasis (test 1), and SILC-MPC vs SILC (Afkhami et al. Fig. 4)."""
    def final(name, series):
        return np.mean([simulate(preset(name), SMALL.with_(seed=s), 25).series(series)[-5:].mean() for s in range(3)])
    total = {t: final(t, "total_error") for t in ("test1", "test3", "test4")}
    assert total["test3"] > total["test1"] > total["test4"]
    roughness = simulate(preset(4), SMALL, 25).series("roughness_nm")
    assert roughness[-1] < 0.5 * roughness[0]


def test_metrics_definitions():
    reference = flat_film((4, 4), 150.0)
    previous = np.zeros((4, 4))
    scan = np.full((4, 4), 120.0)
    m = compute_layer_metrics(reference, 1, previous, scan, 0.25, 1.5)
    assert m.layer_error == pytest.approx(30 / 150) and m.total_error == pytest.approx(30 / 150)
    assert m.roughness_nm == 0.0 and m.model_uncertainty == 0.25 and m.update_ms == 1.5
    scan[0, 0] = 124.0
    assert compute_layer_metrics(reference, 1, previous, scan).roughness_nm > 0


def run_cli(*args, cwd):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "silc_ros.cli.sim", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=120)


@pytest.mark.process
def test_silc_sim_writes_json_and_plot(tmp_path):
    out = run_cli("--test", "5", "--layers", "4", "--grid", "24x20", "--seed", "2", "--json", str(tmp_path / "r.json"),
                  "--plot", str(tmp_path / "r.png"), cwd=tmp_path.parent)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("layer ") >= 4
    payload = json.loads((tmp_path / "r.json").read_text())
    assert payload["config"]["seed"] == 2 and payload["config"]["printer"]["rows"] == 24
    assert [row["layer"] for row in payload["layers"]] == [1, 2, 3, 4]
    assert set(payload["layers"][0]) == {"layer", "layer_error", "total_error", "roughness_nm",
                                         "model_uncertainty", "update_ms"}
    assert (tmp_path / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.process
def test_silc_sim_compare_prints_a_table(tmp_path):
    out = run_cli("--compare", "2,4", "--layers", "3", "--grid", "16x16", "--quiet", "--seeds", "0-1",
                  "--json", str(tmp_path / "c.json"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "test 2" in out.stdout and "test 4" in out.stdout and "mean_total_error_last10" in out.stdout
    assert len(json.loads((tmp_path / "c.json").read_text())["runs"]["test 4: SILC-MPC N=2 P_N=1"]) == 2


@pytest.mark.process
@pytest.mark.parametrize("args", [["--grid", "10by10"], ["--controller", "ho_silc", "--q", "1", "1"],
                                  ["--controller", "silc_mpc", "--q", "1", "1", "--s", "0.1", "0.1", "--r", "0.1"],
                                  ["--layers", "0"]])
def test_silc_sim_bad_arguments_give_a_clear_error(args, tmp_path):
    out = run_cli(*args, cwd=tmp_path)
    assert out.returncode == 2 and "error:" in out.stderr


@pytest.mark.process
def test_silc_sim_pattern_with_keep_out_runs_the_constrained_law(tmp_path):
    mask = np.zeros((24, 24))
    mask[10:14, 10:14] = 1
    np.save(tmp_path / "hole.npy", mask)
    out = run_cli("--controller", "silc_mpc_constrained", "--q", "0.6", "0.6", "0.6", "--s", "0.02", "0.02",
                  "--r", "0.007", "0.007", "--terminal", "1", "--pattern", "pad", "--keep-out",
                  str(tmp_path / "hole.npy"), "--grid", "24x24", "--layers", "3", "--json", str(tmp_path / "k.json"),
                  cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "solver" in out.stdout and "KKT residual" in out.stdout
    layers = json.loads((tmp_path / "k.json").read_text())["layers"]
    assert all("solver_iterations" in row and row["solver_residual"] >= 0 for row in layers)


def test_keep_out_pixels_get_no_droplets():
    from silc_ros.laws.design import DesignOptions, build_design
    from silc_ros.model.patterns import square_pad, with_keep_out
    config = PrinterConfig(rows=24, cols=24)
    keep_out = np.zeros(config.shape, bool)
    keep_out[10:14, 10:14] = True
    reference = with_keep_out(square_pad(config.shape), keep_out)
    for name in ("test4",):
        for algorithm in (None, "silc_mpc_constrained"):
            design = build_design(DesignOptions(preset=name, algorithm=algorithm), calibration=config.calibration,
                                  reference=reference)
            result = simulate(design, config, 4, reference=reference, keep_maps=True)
            assert all(np.all(p[keep_out] == 0) for p in result.pulse_widths_us[1:])


@pytest.mark.process
def test_silc_sim_margin_weight_runs_the_weighted_constrained_law(tmp_path):
    law = ["--controller", "silc_mpc_constrained", "--q", "0.6", "0.6", "0.6", "--s", "0.02", "0.02",
           "--r", "0.007", "0.007", "--terminal", "1", "--pattern", "pad", "--grid", "24x24", "--layers", "3"]
    out = run_cli(*law, "--margin-weight", "0.3", "--json", str(tmp_path / "w.json"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "margin weight 0.3" in out.stdout and "KKT residual" in out.stdout
    weighted = json.loads((tmp_path / "w.json").read_text())
    assert all(row["solver_iterations"] > 0 for row in weighted["layers"][1:])
    np.save(tmp_path / "w.npy", np.full((24, 24), 0.5))
    assert run_cli(*law, "--error-weights", str(tmp_path / "w.npy"), cwd=tmp_path).returncode == 0
    for bad in (["--margin-weight", "1.5"], ["--margin-weight", "0.3", "--error-weights", "w.npy"]):
        out = run_cli(*law, *bad, cwd=tmp_path)
        assert out.returncode == 2 and "error:" in out.stderr
    out = run_cli("--test", "4", "--margin-weight", "0.3", "--grid", "12x12", "--layers", "2", cwd=tmp_path)
    assert out.returncode == 2 and "silc_mpc_constrained" in out.stderr


@pytest.mark.process
def test_silc_sim_roughness_weight_runs_the_weighted_constrained_law(tmp_path):
    law = ["--controller", "silc_mpc_constrained", "--q", "0.6", "0.6", "0.6", "--s", "0.02", "0.02",
           "--r", "0.007", "0.007", "--terminal", "1", "--pattern", "pad", "--grid", "24x24", "--layers", "4"]
    runs = {}
    for name, extra in (("plain", []), ("rough", ["--roughness-weight", "3"]),
                        ("both", ["--roughness-weight", "3", "--margin-weight", "0.5"])):
        out = run_cli(*law, *extra, "--json", str(tmp_path / f"{name}.json"), cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        runs[name] = json.loads((tmp_path / f"{name}.json").read_text())
    assert "roughness weight 3" in json.dumps(runs["rough"]) and "margin weight 0.5" in json.dumps(runs["both"])
    final = {name: run["layers"][-1] for name, run in runs.items()}
    assert final["rough"]["roughness_nm"] < final["plain"]["roughness_nm"]        # the term flattens the film
    assert final["both"]["roughness_nm"] != final["rough"]["roughness_nm"]        # and the margin weight still acts
    for bad in (["--roughness-weight", "-1"], ["--roughness-weight", "nan"]):
        out = run_cli(*law, *bad, cwd=tmp_path)
        assert out.returncode == 2 and "roughness weight" in out.stderr
    out = run_cli("--test", "4", "--roughness-weight", "1", "--grid", "12x12", "--layers", "2", cwd=tmp_path)
    assert out.returncode == 2 and "silc_mpc_constrained" in out.stderr
