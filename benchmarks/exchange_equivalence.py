"""A real-cell job through the file exchange and the virtual lab against the simulated job (experiment, not a test).

For each pattern (flat film, pad): the simulated job (``simulate``, the same numbers as a
``silc-cell`` job on the emulator, bit for bit: tests/test_faults_kill.py) and a ``silc-cell
--backend exchange --virtual-lab`` job on the same seed, whose virtual lab prints with the same
printer and writes Gwyddion files with tilt, bow, scan-line offsets, scars, a rotation up to ±2°
and a shift up to ±3 µm. Reported, on the lab's true topography:

* final total error of the exchange job against the simulated job's (criterion: within 2 %);
* final film roughness against the simulated job's plus the RMS error of the registered scans;
* RMS of registered scan minus true topography inside the film, edges excluded by ``--margin``
  pixels, over every layer (criterion: <= 2 nm).

Run: ``nice -n 10 .venv/bin/python benchmarks/exchange_equivalence.py [--layers 25] [--grid 100x100]``
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from silc_ros.cell.exchange import ExchangeLayout  # noqa: E402
from silc_ros.cell.exchange_lab import inner_film, scan_errors_nm, truth, truth_figures  # noqa: E402
from silc_ros.laws.presets import preset  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.patterns import job_reference  # noqa: E402
from silc_ros.model.plant import PrinterConfig  # noqa: E402

#: Criteria of the comparison (docs/hardware.md).
TOTAL_ERROR_TOLERANCE, SCAN_RMS_NM = 0.02, 2.0


def compare(pattern: str, layers: int, grid: tuple[int, int], seed: int, work: Path, lab_args: list[str],
            margin: int, env: dict | None = None, timeout: float = 3600.0) -> dict:
    """Run both jobs; the figures and the criteria (one pattern)."""
    from silc_ros.cli.cell import merged_record
    reference = job_reference(pattern, grid)
    sim = simulate(preset("test4"), PrinterConfig(rows=grid[0], cols=grid[1], seed=seed), layers, reference=reference,
                   keep_maps=True)
    bag, exchange = work / f"bag_{pattern}", work / f"exchange_{pattern}"
    started = time.monotonic()
    cmd = [sys.executable, "-m", "silc_ros.cli.cell", "--backend", "exchange", "--exchange-dir", str(exchange),
           "--test", "4", "--layers", str(layers), "--seed", str(seed), "--grid", f"{grid[0]}x{grid[1]}",
           "--pattern", pattern, "--bag", str(bag), "--no-report", "--force"]
    lab = subprocess.Popen([sys.executable, "-m", "silc_ros.cli.virtual_lab", "--exchange-dir", str(exchange),
                            "--seed", str(seed), "--grid", f"{grid[0]}x{grid[1]}", *lab_args],
                           cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        cell = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    finally:
        lab.terminate()
        lab.wait(timeout=30)
    if cell.returncode != 0:
        raise RuntimeError(f"the exchange job failed ({cell.returncode}):\n{cell.stdout[-3000:]}\n"
                           f"{cell.stderr[-3000:]}")
    wall = time.monotonic() - started
    job = next((exchange / "outbox").iterdir()).name
    layout = ExchangeLayout(exchange)
    figures = truth_figures(layout, job, reference, layers)
    record = merged_record(bag, "")
    scans = {n: record.scans[n] for n in range(1, layers + 1)}
    errors = scan_errors_nm(layout, job, scans, reference, margin)
    by_margin = {m: max(scan_errors_nm(layout, job, scans, reference, m).values()) for m in range(0, 7)}
    sim_final, ex_final = sim.metrics[-1], figures[-1]
    # the roughness away from the grid's border (the emulator's grid is periodic: its film has no edge there)
    inner = inner_film(reference, layers, margin)
    target = reference.total_nm(layers)
    inner_rough = {"sim": float(np.std((sim.scans_nm[-1] - target)[inner])),
                   "exchange": float(np.std((truth(layout, job, layers) - target)[inner]))}
    rel = abs(ex_final.total_error - sim_final.total_error) / sim_final.total_error
    rough_bound = sim_final.roughness_nm + errors[layers]
    return {"pattern": pattern, "layers": layers, "grid": f"{grid[0]}x{grid[1]}", "seed": seed,
            "sim_total_error": sim_final.total_error, "exchange_total_error": ex_final.total_error,
            "total_error_rel_diff": rel, "total_error_ok": rel <= TOTAL_ERROR_TOLERANCE,
            "sim_roughness_nm": sim_final.roughness_nm, "exchange_roughness_nm": ex_final.roughness_nm,
            "roughness_bound_nm": rough_bound,
            "roughness_inside_margin_nm": inner_rough, "roughness_ok": ex_final.roughness_nm <= rough_bound,
            "scan_rms_error_nm_max": max(errors.values()), "scan_rms_error_nm_final": errors[layers],
            "scan_rms_ok": max(errors.values()) <= SCAN_RMS_NM, "margin_px": margin,
            "scan_rms_error_nm_max_by_margin_px": by_margin, "scan_rms_error_nm_by_layer": errors, "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layers", type=int, default=25)
    p.add_argument("--grid", default="100x100")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--patterns", default="flat,pad")
    p.add_argument("--margin", type=int, default=3, help="film edge pixels excluded from the scan error (default 3)")
    p.add_argument("--afm-pixels", type=int, default=512)
    p.add_argument("--field-scale", type=float, default=1.2)
    p.add_argument("--json", help="write the table as JSON here")
    args = p.parse_args(argv)
    grid = tuple(int(v) for v in args.grid.split("x"))
    rows = []
    with tempfile.TemporaryDirectory(prefix="exchange-eq-") as tmp:
        for pattern in args.patterns.split(","):
            row = compare(pattern, args.layers, grid, args.seed, Path(tmp),
                          ["--afm-pixels", str(args.afm_pixels), "--field-scale", str(args.field_scale)], args.margin)
            rows.append(row)
            print(f"{pattern:5s} total error sim {row['sim_total_error']:.5f} exchange "
                  f"{row['exchange_total_error']:.5f} "
                  f"({100 * row['total_error_rel_diff']:.2f} %, ok {row['total_error_ok']}); roughness sim "
                  f"{row['sim_roughness_nm']:.3f} exchange {row['exchange_roughness_nm']:.3f} <= "
                  f"{row['roughness_bound_nm']:.3f} nm ({row['roughness_ok']}); registered scans vs truth max "
                  f"{row['scan_rms_error_nm_max']:.3f} nm RMS ({row['scan_rms_ok']}); {row['wall_s']:.0f} s",
                  flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0 if all(r["total_error_ok"] and r["roughness_ok"] and r["scan_rms_ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
