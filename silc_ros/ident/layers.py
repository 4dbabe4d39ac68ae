"""Calibration data: one printed layer = (pulse-width map, scan before, scan after).

The identification sees only what a lab has: the commanded pulse widths ``t_p`` (µs) of a layer
and the two topography scans (nm) around it. The height increment of the layer is

    Δg_l = s_after - s_before                                                    (I1)

(AFM scans of the same grid; their white noise enters twice).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import IdentificationError

__all__ = ["CalibrationLayer", "check_layers", "is_uniform"]


@dataclass(frozen=True, eq=False)
class CalibrationLayer:
    """One printed calibration layer.

    Attributes
    ----------
    pulse_width_us : ndarray
        The commanded pulse widths (µs), ``M x N``.
    scan_before_nm, scan_after_nm : ndarray
        Topography scans (nm) before and after printing it, ``M x N``.
    source : str
        Where the data came from (bag and layer, or file names), for the model file's provenance.
    layer : int
        The layer's number in its job (provenance).
    """

    pulse_width_us: np.ndarray
    scan_before_nm: np.ndarray
    scan_after_nm: np.ndarray
    source: str = ""
    layer: int = 0

    def __post_init__(self) -> None:
        names = ("pulse_width_us", "scan_before_nm", "scan_after_nm")
        arrays = [np.asarray(getattr(self, name), dtype=float) for name in names]
        where = f"{self.source or 'layer'} {self.layer}".strip()
        for name, arr in zip(names, arrays):
            if arr.ndim != 2 or arr.size == 0:
                raise IdentificationError(f"{where}: {name} must be a 2-D map, got shape {arr.shape}")
            bad = int(np.count_nonzero(~np.isfinite(arr)))
            if bad:
                raise IdentificationError(f"{where}: {name} has {bad} NaN/Inf values")
        if not (arrays[0].shape == arrays[1].shape == arrays[2].shape):
            raise IdentificationError(f"{where}: the map {arrays[0].shape} and the scans {arrays[1].shape}, "
                                      f"{arrays[2].shape} are of different grids")
        if np.any(arrays[0] < 0):
            raise IdentificationError(f"{where}: negative pulse widths")
        for name, arr in zip(names, arrays):
            object.__setattr__(self, name, arr)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.pulse_width_us.shape)

    @property
    def increment_nm(self) -> np.ndarray:
        """``Δg_l`` of (I1), nm."""
        return self.scan_after_nm - self.scan_before_nm


def is_uniform(pulse_width_us: np.ndarray, tolerance_us: float = 1e-6) -> bool:
    """Whether a map commands one pulse width everywhere (it identifies the gain, not the kernel's shape)."""
    arr = np.asarray(pulse_width_us)
    return bool(np.ptp(arr) <= tolerance_us)


def check_layers(layers: list[CalibrationLayer], kernel_shape: tuple[int, int]) -> tuple[int, int]:
    """The common grid of ``layers``, or :class:`IdentificationError` with the reason they cannot be used."""
    if not layers:
        raise IdentificationError("no calibration layers (the input holds no pulse-width maps)")
    shape = layers[0].shape
    for layer in layers[1:]:
        if layer.shape != shape:
            raise IdentificationError(f"{layer.source} layer {layer.layer} is on a {layer.shape[0]}x{layer.shape[1]} "
                                      f"grid, the first layer on {shape[0]}x{shape[1]}")
    if kernel_shape[0] > shape[0] or kernel_shape[1] > shape[1] or kernel_shape[0] % 2 == 0 \
            or kernel_shape[1] % 2 == 0:
        raise IdentificationError(f"kernel support {kernel_shape} must be odd and fit the {shape} grid")
    if shape[0] * shape[1] < 4 * kernel_shape[0] * kernel_shape[1]:
        raise IdentificationError(f"a {shape[0]}x{shape[1]} grid has too few pixels for a "
                                  f"{kernel_shape[0]}x{kernel_shape[1]} kernel")
    return shape
