"""The printer's numbers do not depend on the CPU's SIMD width.

The shipped bags (``bags/``) are compared bit for bit with what a fresh printer prints on the user's
machine (``tests/test_replay_ways.py``), so the printer model must give the same doubles on a CPU with
AVX2 and on one with AVX-512. numpy picks its ufunc loops by CPU (``np.tanh`` on AVX2 differs from its
scalar loop in the last bit for about 4 arguments in 10) and OpenBLAS its dot-product kernel (so
``np.linalg.norm``'s summation order); the model uses neither. One machine cannot switch its CPU, but
both libraries can be told to use less of it: numpy ``NPY_DISABLE_CPU_FEATURES`` (every dispatch target,
its baseline loops only), OpenBLAS ``OPENBLAS_CORETYPE=Prescott`` (its SSE3 kernels). The same layers
printed under both and under the defaults must agree bit for bit: increments, scans and uncertainty.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from cell_processes import REPO

pytestmark = pytest.mark.process

PRINT = """
import hashlib, json, sys
import numpy as np
import pytest
from silc_ros.model.plant import EjetPrinter, PrinterConfig
printer = EjetPrinter(PrinterConfig(rows=64, cols=48, seed=3))
rng = np.random.default_rng(5)
out = {"uncertainty": [], "scans": [], "stack": []}
for layer in range(4):
    pulse = rng.uniform(printer.config.calibration.min_pulse_us, printer.config.calibration.max_pulse_us,
                        printer.config.shape)
    increment, uncertainty = printer.deposit_by_stack(printer.config.calibration.input_um(pulse), layer + 1)
    out["stack"].append([uncertainty.hex(), hashlib.sha256(increment.tobytes()).hexdigest()])
    printed = printer.print_layer(pulse)
    out["uncertainty"].append(printed.model_uncertainty.hex())
    out["scans"].append(hashlib.sha256(printer.scan().tobytes()).hexdigest())
out["topography"] = hashlib.sha256(printer.topography_nm.tobytes()).hexdigest()
json.dump(out, sys.stdout)
"""


def printed(**env: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", PRINT], cwd=REPO, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(REPO), **env})
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_the_printer_prints_the_same_doubles_with_and_without_simd_loops():
    from numpy._core._multiarray_umath import __cpu_dispatch__
    default = printed()
    narrow = printed(NPY_DISABLE_CPU_FEATURES=" ".join(__cpu_dispatch__), OPENBLAS_CORETYPE="Prescott")
    assert narrow == default
    assert len(set(default["uncertainty"])) == 4 and float.fromhex(default["uncertainty"][-1]) > 0
    # the array formulation and the compiled one agree here too (test_plant.py checks it more widely)
    assert [u for u, _ in default["stack"]] == default["uncertainty"]


def test_numpy_and_openblas_themselves_do_depend_on_the_cpu_here():
    """What the test above guards against is real on this machine (else it could not fail): numpy's
    SIMD ``tanh`` and OpenBLAS's dot product give other last bits than their narrow counterparts."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    script = ("import numpy as np, sys; x = np.random.default_rng(0).standard_normal(4096); "
              "t = np.random.default_rng(1).random(81); "
              "sys.stdout.write(np.tanh(x).tobytes().hex()[:64] + ' ' + np.tanh(x).sum().hex() + ' ' "
              "+ np.linalg.norm(t).hex())")
    run = lambda **env: subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                                       env={**os.environ, **env}).stdout
    default = run()
    narrow = run(NPY_DISABLE_CPU_FEATURES=" ".join(__cpu_dispatch__), OPENBLAS_CORETYPE="Prescott")
    if not any(__cpu_features__.get(f) for f in ("AVX2", "AVX512F")):
        pytest.skip("a CPU without AVX2 runs the narrow loops anyway")
    assert narrow != default
    assert np.isfinite(float.fromhex(default.split()[-1]))
