"""Compiled loops of the controller's update around the FFTs (:class:`~silc_ros.loop.controller.LayerController`).

- :func:`take_scan`: the scan's finiteness check and its copies (float64 for the transform, float32 kept
  as the previous scan) in one pass;
- :func:`wire_pulse`: the inverse calibration, the saturation to the pulse-width limits, the rounding
  to float32 of the wire, the count of clipped pixels and the applied input in one pass.

:func:`wire_pulse` is the arithmetic of :class:`~silc_ros.model.calibration.PulseCalibration` for
its default exponent ``alpha = 1.5`` (``t_p = t_ref (f / f_ref)²``, ``f = f_ref sqrt(t_p / t_ref)``):
squares, square roots, products and quotients are correctly rounded, so it equals the numpy
calibration bit for bit (``tests/test_controller_sim.py`` checks it). Other exponents take the numpy
path (``np.power`` is not correctly rounded and its SIMD variants differ by CPU).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def take_scan(scan, as_float64, kept):
    """Copy the float32 ``scan`` into ``as_float64`` and ``kept``; ``False`` if it has a NaN or an Inf."""
    bad = 0
    rows, cols = scan.shape
    for i in range(rows):
        for j in range(cols):
            v = scan[i, j]
            bad += (v - v) != 0              # NaN or Inf (v - v is NaN); branch-free, vectorised
            as_float64[i, j] = v
            kept[i, j] = v
    return bad == 0


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _maximum(a, b):
    return a if (a >= b or a != a) else b               # np.maximum: NaN propagates


@njit(cache=True, nogil=True, error_model="numpy")
def wire_pulse(input_um, reference_pulse_us, unit_input_um, min_pulse_us, max_pulse_us, pulse_us, applied_um,
               applied_copy_um):
    """Pulse widths of ``input_um`` as they go on the wire, and the input the printer applies.

    ``pulse_us`` (float32) receives ``clip(t_ref (max(f, 0) / f_ref)², t_min, t_max)``, ``applied_um``
    and ``applied_copy_um`` (float64) receive ``f_ref sqrt(max(t_p, 0) / t_ref)``. Returns the number of
    pixels where the law's input was clipped (negative, or its pulse width outside the limits).
    Branch-free (selects), so that the loop is vectorised.
    """
    clipped = 0
    unit = unit_input_um == 1.0           # V_ref = 1 fL (the default): x / 1 is x, one division less
    rows, cols = input_um.shape
    for i in range(rows):
        for j in range(cols):
            f = input_um[i, j]
            x = _maximum(f, 0.0) if unit else _maximum(f, 0.0) / unit_input_um
            wanted = reference_pulse_us * (x * x)
            clipped += (f < 0) | (wanted > max_pulse_us) | (wanted < min_pulse_us)
            # np.clip: min(max(x, lo), hi), NaN propagating, the bound where equal
            width = wanted if (wanted != wanted or wanted > min_pulse_us) else min_pulse_us
            width = width if (width != width or width < max_pulse_us) else max_pulse_us
            wire = np.float32(width)
            pulse_us[i, j] = wire
            applied = unit_input_um * np.sqrt(_maximum(np.float64(wire), 0.0) / reference_pulse_us)
            applied_um[i, j] = applied
            applied_copy_um[i, j] = applied
    return clipped


_WARM = False


def warm_up() -> None:
    """Compile the loops here, or load them from the on-disk cache, on a tiny problem (once per process)."""
    global _WARM
    if _WARM:
        return
    scan, maps = np.zeros((2, 2), dtype=np.float32), np.zeros((2, 2, 2))    # 2-D maps, rows of a stack
    take_scan(scan, maps[0], scan.copy())
    wire_pulse(maps[0], 1.0, 1.0, 0.0, 1.0, scan.copy(), np.zeros((2, 2)), maps[1])
    _WARM = True
