"""Desired topography: the per-layer increment ``Δg_d`` and the film region.

A flat film (Afkhami et al. Sec. 4) adds ``Δg_d = 150 nm`` per layer over the film
region, so the desired total height after layer ``l`` is
``g_d(l) = l · Δg_d`` (Afkhami et al. eq. 3). Outside the film region nothing is to be
printed (``Δg_d = 0``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_INCREMENT_NM = 150.0


@dataclass(frozen=True, eq=False)
class Reference:
    """Per-layer desired increment map (nm) and boolean film mask."""

    increment_nm: np.ndarray
    film_mask: np.ndarray

    def __post_init__(self) -> None:
        inc = np.asarray(self.increment_nm, dtype=float)
        mask = np.asarray(self.film_mask, dtype=bool)
        if inc.ndim != 2 or inc.shape != mask.shape:
            raise ValueError(f"reference increment {inc.shape} and film mask {mask.shape} must be equal 2-D shapes")
        if not np.all(np.isfinite(inc)) or np.any(inc < 0):
            raise ValueError("reference increments must be finite and nonnegative (material is only added)")
        if not mask.any():
            raise ValueError("the film region is empty")
        object.__setattr__(self, "increment_nm", inc)
        object.__setattr__(self, "film_mask", mask)

    @property
    def shape(self) -> tuple[int, int]:
        return self.increment_nm.shape

    def total_nm(self, layer: int) -> np.ndarray:
        """Desired total height ``g_d(l) = l · Δg_d`` after ``layer`` layers."""
        return layer * self.increment_nm

    def increment_at(self, layer: int) -> np.ndarray:
        """Desired increment of layer ``layer`` (≥ 1): ``Δg_d``, the same every layer."""
        return self.increment_nm

    @property
    def layer_dependent(self) -> bool:
        """Whether ``increment_at`` changes with the layer (then ``total_nm(l) ≠ l · Δg_d``)."""
        return False


def flat_film(shape: tuple[int, int], increment_nm: float = DEFAULT_INCREMENT_NM) -> Reference:
    """Uniform film over the whole (periodic) grid, ``increment_nm`` per layer."""
    if not np.isfinite(increment_nm) or increment_nm <= 0:
        raise ValueError(f"layer increment must be positive, got {increment_nm}")
    return Reference(np.full(shape, float(increment_nm)), np.ones(shape, dtype=bool))
