"""Plausibility of a topography scan, the same for every reader (controller, supervisor).

A scan is learned from or measured only if it has the job's grid, is finite and
its heights are plausible: ``|height| <= max_abs_nm`` (default 1 mm, far above any
film this cell prints and far below what a corrupted float produces).
"""
from __future__ import annotations

import numpy as np

#: Default largest plausible |height| of a scan (nm).
MAX_SCAN_ABS_NM = 1e6


def check_scan(array: np.ndarray, shape: tuple[int, int] | None, max_abs_nm: float = MAX_SCAN_ABS_NM) -> str:
    """``""`` if ``array`` is a plausible scan of grid ``shape`` (``None``: any), else the reason it is not."""
    arr = np.asarray(array)
    if arr.ndim != 2:
        return f"scan is {arr.ndim}-D, expected 2-D"
    if shape is not None and arr.shape != tuple(shape):
        return f"grid is {arr.shape[0]}x{arr.shape[1]}, expected {shape[0]}x{shape[1]}"
    finite = np.isfinite(arr)
    if not finite.all():
        return f"{int(finite.size - finite.sum())} NaN/Inf values"
    peak = float(np.max(np.abs(arr))) if arr.size else 0.0
    if peak > max_abs_nm:
        return f"|height| {peak:.6g} nm beyond the plausible {max_abs_nm:g} nm"
    return ""
