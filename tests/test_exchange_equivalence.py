"""A real-cell job (``--backend exchange`` + the virtual lab's Gwyddion files) equals the simulated job, in figures.

Runs ``benchmarks/exchange_equivalence.py`` (real processes: ``silc-cell``, ``silc-virtual-lab``)
on a small grid and few layers, a flat film and a pad (test 4 weights), the same seed as the
simulated job: every registered scan equals the true topography within 2 nm RMS inside the film,
edges excluded by a margin of MARGIN_PX pixels; the film roughness on the lab's true topography is
at most the simulated job's plus the RMS error of the registered scans; and the final total error
is within 2 % of the simulated job's plus what the scans' error can account for after 5 layers
(their largest RMS error over the reference's 5 x 150 nm: a 1 nm error is 0.13 % of the relative
total error, 3.6 % of its value 0.037 at this layer). The plain 2 % is the 25-layer 100 x 100
comparison of the script's default (the film 3750 nm, the error converged: docs/hardware.md).
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cell_processes import REPO

pytestmark = pytest.mark.dds

#: Film edge pixels left out of the scan comparison (a pad's edge rises ~150 nm per layer over 1-2 px).
MARGIN_PX = 4


def test_exchange_job_figures_equal_the_simulated_job(ros_env, tmp_path):
    out = tmp_path / "table.json"
    args = ["--layers", "5", "--grid", "32x32", "--afm-pixels", "160", "--field-scale", "1.5", "--margin",
            str(MARGIN_PX), "--json", str(out)]
    run = subprocess.run([sys.executable, "benchmarks/exchange_equivalence.py", *args], cwd=REPO, env=ros_env,
                         capture_output=True, text=True, timeout=600)
    assert out.exists(), run.stdout + run.stderr
    rows = {row["pattern"]: row for row in json.loads(out.read_text())}
    assert set(rows) == {"flat", "pad"}
    for pattern, row in rows.items():
        measured = row["scan_rms_error_nm_max"] / (row["layers"] * 150.0)
        assert abs(row["exchange_total_error"] - row["sim_total_error"]) <= 0.02 * row["sim_total_error"] + measured, \
            (pattern, row)
        assert row["exchange_roughness_nm"] <= row["sim_roughness_nm"] + row["scan_rms_error_nm_final"], (pattern, row)
        assert row["scan_rms_error_nm_max"] <= 2.0, (pattern, row)
