"""Altın et al.'s run-to-run experiment driver and the silc-rmc CLI."""
import json

import numpy as np
import pytest

from silc_ros.analysis.rmc import IntervalKernel, design_rmc
from silc_ros.analysis.run_to_run import (
    format_table,
    late_growth_factor,
    persistent_vertex,
    plot_run_to_run,
    run_experiment,
    run_to_run_config,
    turning_iteration,
)
from silc_ros.cli.rmc import main
from silc_ros.laws.presets import no_silc_design
from silc_ros.model.kernels import gaussian_kernel
from silc_ros.model.plant import EjetPrinter, PrinterConfig

SMALL = PrinterConfig(rows=24, cols=24)


def test_printed_kernels_lie_within_the_interval_bounds():
    halfwidth = 2.0
    config = run_to_run_config(halfwidth, seed=4, base=SMALL)
    assert config.run_to_run and config.noise_mode == "interval" and config.repetitive_error == 0
    printer = EjetPrinter(config)
    impulse = np.zeros(config.shape)
    impulse[12, 12] = 1.0
    kernel = np.asarray(config.kernel)
    observed = []
    for iteration in (1, 2):
        increment, _ = printer.deposit(impulse, iteration)
        taps = increment[10:15, 10:15]
        assert np.all(taps >= kernel - halfwidth - 1e-12) and np.all(taps <= kernel + halfwidth + 1e-12)
        observed.append(taps)
    assert not np.allclose(observed[0], observed[1])  # drawn afresh every iteration
    assert np.abs(observed[0] - kernel).max() > 0.5 * halfwidth


def test_vertex_plant_kernels_lie_within_the_bounds_and_persist():
    level, iid_level = 3.0, 0.25
    vertex = persistent_vertex(SMALL.kernel, SMALL.shape, 1.0, level - iid_level)
    config = run_to_run_config(iid_level, seed=2, base=SMALL, kernel_offset=vertex.offset)
    printer = EjetPrinter(config)
    impulse = np.zeros(config.shape)
    impulse[12, 12] = 1.0
    kernel = np.asarray(config.kernel)
    observed = np.array([printer.deposit(impulse, j)[0][10:15, 10:15] for j in (1, 2, 3)])
    assert np.all(np.abs(observed - kernel) <= level + 1e-12)
    # the persistent part is the vertex: the taps stay within ± 0.25 of h_v every iteration
    assert np.all(np.abs(observed - vertex.kernel) <= iid_level + 1e-12)
    assert not np.allclose(observed[0], observed[1])


def test_vertex_plant_far_design_grows_at_the_predicted_rate_inside_design_converges():
    designs = (("inside", 1e-2, 1e-3), ("far", 1e-4, 1e-2))
    result = run_experiment(designs, sigma=1.0, level=3.0, iterations=40, seeds=(0,), base=SMALL, plant="vertex",
                            iid_level=0.25)
    inside, far = result.rows
    assert result.vertex is not None and result.vertex.spectral_radius == pytest.approx(far.persistent_radius)
    assert inside.verdicts[3] and inside.persistent_radius < 1
    assert inside.growth == pytest.approx(1.0, abs=1e-3)
    assert far.persistent_radius > 1.05
    # the unstable mode grows by ρ(T) per iteration (linear regime), the error norm turns upward
    assert far.mode_growth == pytest.approx(far.persistent_radius, rel=0.01)
    assert far.growth > 1.01
    assert 3 < far.turning_iteration < 35
    assert far.errors[0, -1] > 1.5 * far.errors[0].min()
    table = format_table(result)
    assert "| far |" in table and "worst-mode growth" in table
    head, separator, *rows = table.splitlines()
    cells = head.count("|") - 1          # a Markdown table: one separator cell per column, as many per row
    assert separator.count("---") == cells and all(row.count("|") - 1 == cells for row in rows), table


def test_turning_iteration():
    assert turning_iteration(np.array([3.0, 1.0, 0.5, 0.7, 2.0])) == 3


def test_experiment_rows_carry_the_rmc_figures_and_converged_errors():
    designs = (("inside", 1e-1, 1e-1), ("far", 1e-4, 1e-2))
    result = run_experiment(designs, sigma=1.0, level=1.0, iterations=8, seeds=(0, 1), base=SMALL)
    inside, far = result.rows
    analysis = design_rmc(no_silc_design(1.0, 1e-1, 1e-1), IntervalKernel.from_sigma(SMALL.kernel, 1.0, 1),
                          SMALL.shape)
    assert inside.r_max == pytest.approx(analysis.r_max)
    assert inside.verdicts[1] and not far.verdicts[1]
    assert inside.errors.shape == (2, 8)
    # a converged RMC design's error is its sensitivity at DC (the flat film lives there)
    assert inside.final_error[0] == pytest.approx(abs(analysis.sensitivity.ravel()[0]), abs=0.01)
    assert 0 < far.mean_square_gain < inside.mean_square_gain * 1e4
    assert "| inside |" in format_table(result)
    assert json.loads(json.dumps(result.as_dict()))["designs"][1]["label"] == "far"


def test_late_growth_factor():
    assert late_growth_factor(0.1 * 1.05 ** np.arange(20)) == pytest.approx(1.05)
    assert late_growth_factor(np.full(10, 0.3)) == pytest.approx(1.0)


def test_plot_run_to_run(tmp_path):
    result = run_experiment((("a", 1e-2, 1e-3),), iterations=3, seeds=(0,), base=SMALL)
    path = plot_run_to_run(result, tmp_path / "fig4b.png")
    assert path.stat().st_size > 1000


def test_cli_single_design_table_and_json(tmp_path, capsys):
    path = tmp_path / "one.json"
    assert main(["--q", "1", "--s", "1e-4", "--r", "1e-2", "--rows", "40", "--cols", "40", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "NOT satisfied" in out and "r_max (eq. 11)" in out
    data = json.loads(path.read_text())
    assert data["figures"]["rmc"] is False
    assert data["figures"]["r_int_nm_per_um"] == pytest.approx(25.0)
    assert "worst BCCB member ρ(T)" in out
    assert np.allclose(np.abs(data["worst_vertex"]["offset_nm_per_um"]), 1.0)


def test_cli_bounds_file(tmp_path, capsys):
    kernel = gaussian_kernel()
    bounds = tmp_path / "bounds.json"
    bounds.write_text(json.dumps({"lower": (0.9 * kernel).tolist(), "upper": (1.1 * kernel).tolist()}))
    assert main(["--s", "1e-2", "--r", "1e-3", "--bounds-file", str(bounds), "--rows", "20", "--cols", "20"]) == 0
    assert "r_int = ‖H_r‖₁ (Prop. 3)            15 nm/µm" in capsys.readouterr().out
    bounds.write_text(json.dumps({"lower": kernel.tolist(), "upper": (0.5 * kernel).tolist()}))
    assert main(["--bounds-file", str(bounds)]) == 2


def test_cli_map_writes_fig4a(tmp_path, capsys):
    png, js = tmp_path / "fig4a.png", tmp_path / "map.json"
    assert main(["--map", "--points", "31", "--rows", "50", "--cols", "50", "--plot", str(png), "--json", str(js)]) == 0
    assert png.stat().st_size > 1000
    data = json.loads(js.read_text())
    assert set(data["levels"]) == {"1", "2", "3"}
    assert "RMC map: 31x31" in capsys.readouterr().out


def test_cli_run_to_run_and_layer_stability(tmp_path, capsys):
    assert main(["--run-to-run", "--iterations", "3", "--seeds", "0", "--rows", "16", "--cols", "16",
                 "--json", str(tmp_path / "r2r.json")]) == 0
    assert "far s=1e-4 r=1e-2" in capsys.readouterr().out
    assert main(["--layer-stability", "--tests", "1,4", "--rows", "16", "--cols", "16", "--circle-points", "16",
                 "--plot", str(tmp_path / "rho.png")]) == 0
    out = capsys.readouterr().out
    assert "| test1 |" in out and "| test4 |" in out
    assert (tmp_path / "rho.png").stat().st_size > 1000
    path = tmp_path / "vertex.json"
    assert main(["--run-to-run", "--plant", "vertex", "--iterations", "3", "--seeds", "0", "--rows", "16",
                 "--cols", "16", "--json", str(path)]) == 0
    assert "worst vertex of ± 2.75σ" in capsys.readouterr().out
    data = json.loads(path.read_text())
    assert data["plant"] == "vertex" and data["level"] == 3.0
    assert np.allclose(np.abs(data["vertex"]["offset_nm_per_um"]), 2.75)
    assert main(["--run-to-run", "--plant", "vertex", "--target", "1e-4", "--iterations", "3"]) == 2
