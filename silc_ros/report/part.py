"""The part of a job as the report draws it: scans per layer, the desired height, the pitch (plain arrays).

No matplotlib here: :class:`PartPictures` validates the data once and answers
what the panels show (which layers, the shared colour range, the total-error
map ``e_L = g_d(L) − s_L`` of Afkhami et al. eq. 3, the cross-section), so the same
choices are tested without drawing and reused by every front end (``silc-cell``
from a bag, ``silc-sim`` from memory, later campaigns).

Heights are the AFM scans ``s_l`` in nm above the substrate's mean plane
(layer 0 is the substrate), exactly what the metrics use; ``g_d(L)`` is the
desired total height after the last layer ``L`` drawn.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np


@dataclass(frozen=True, eq=False)
class PartPictures:
    """Scans and reference of one job, checked once.

    Attributes
    ----------
    scans_nm : mapping of int to ndarray
        Layer ``l`` → scan ``s_l`` (``M × N``, nm); layer 0 (the substrate) is
        optional. At least one printed layer (``l ≥ 1``) is required.
    desired_nm : ndarray, optional
        ``g_d(L)`` (``M × N``, nm), the desired total height after the last
        scanned layer ``L``. Without it there is no error map and no reference.
    pitch_um : float
        Pixel pitch in µm (axes of every map).
    label : str
        What the job is (law, seed), shown above the part panels.
    """

    scans_nm: Mapping[int, np.ndarray]
    desired_nm: np.ndarray | None = None
    pitch_um: float = 1.0
    label: str = ""

    def __post_init__(self) -> None:
        scans = {}
        for layer, scan in self.scans_nm.items():
            if isinstance(layer, bool) or not isinstance(layer, (int, np.integer)) or layer < 0:
                raise ValueError(f"scan layers are integers >= 0, got {layer!r}")
            array = np.asarray(scan, dtype=float)
            if array.ndim != 2 or 0 in array.shape:
                raise ValueError(f"the scan of layer {layer} must be a non-empty 2-D array, got shape {array.shape}")
            if not np.all(np.isfinite(array)):
                raise ValueError(f"the scan of layer {layer} has NaN or Inf values")
            scans[int(layer)] = array
        if not any(layer >= 1 for layer in scans):
            raise ValueError("no printed layer (layer >= 1) to draw")
        shapes = {a.shape for a in scans.values()}
        if len(shapes) != 1:
            raise ValueError(f"scans have different shapes {sorted(shapes)}")
        desired = self.desired_nm
        if desired is not None:
            desired = np.asarray(desired, dtype=float)
            if desired.shape != next(iter(shapes)):
                raise ValueError(f"desired height {desired.shape} does not match the scans {next(iter(shapes))}")
            if not np.all(np.isfinite(desired)):
                raise ValueError("the desired height has NaN or Inf values")
        if not np.isfinite(self.pitch_um) or self.pitch_um <= 0:
            raise ValueError(f"pitch_um must be positive, got {self.pitch_um!r}")
        object.__setattr__(self, "scans_nm", dict(sorted(scans.items())))
        object.__setattr__(self, "desired_nm", desired)

    @property
    def shape(self) -> tuple[int, int]:
        """Grid ``(M, N)`` in pixels."""
        return next(iter(self.scans_nm.values())).shape

    @property
    def printed_layers(self) -> list[int]:
        """Scanned layers ``≥ 1``, ascending."""
        return [layer for layer in self.scans_nm if layer >= 1]

    @property
    def last_layer(self) -> int:
        return self.printed_layers[-1]

    def shown_layers(self) -> list[int]:
        """First, middle and last printed layer (fewer when fewer were printed)."""
        layers = self.printed_layers
        picks = (layers[0], layers[len(layers) // 2], layers[-1])
        return sorted(set(picks))

    @property
    def patterned(self) -> bool:
        """True when the desired height varies in space (a pattern, not a flat film)."""
        return self.desired_nm is not None and bool(np.ptp(self.desired_nm) > 0)

    def error_nm(self) -> np.ndarray | None:
        """Total-error map ``e_L = g_d(L) − s_L`` of the last layer (Afkhami et al. eq. 3), nm."""
        if self.desired_nm is None:
            return None
        return self.desired_nm - self.scans_nm[self.last_layer]

    def height_range_nm(self) -> tuple[float, float]:
        """The colour range shared by the heightmaps (and the reference of a patterned job)."""
        maps = [self.scans_nm[layer] for layer in self.shown_layers()]
        if self.patterned:
            maps.append(self.desired_nm)
        low = min(float(m.min()) for m in maps)
        high = max(float(m.max()) for m in maps)
        return (low, high) if high > low else (low - 0.5, high + 0.5)

    def error_center_nm(self) -> float:
        """The centre of the error map's diverging colour scale: the mean of ``e_L`` (nm).

        A flat film ends with a mean bias (a few nm) much larger than its spatial error; a scale
        centred on 0 then paints every pixel the same saturated colour. Centred on the mean, the
        colours show where the part is higher or lower than on average, and the title gives the mean.
        """
        error = self.error_nm()
        return float(np.mean(error)) if error is not None else 0.0

    def error_range_nm(self) -> float:
        """Half-width of the error map's colour range about :meth:`error_center_nm`: the 99th percentile
        of ``|e_L − mean e_L|`` (nm, > 0).

        A percentile, not the peak, so that a few edge pixels of a pad (errors of a whole layer
        stack) do not wash out the film's error; the colour bar extends beyond it.
        """
        error = self.error_nm()
        peak = float(np.percentile(np.abs(error - self.error_center_nm()), 99)) if error is not None else 0.0
        return peak if peak > 0 else 1.0

    @property
    def profile_row(self) -> int:
        """The row of the cross-section: the middle row of the grid (through the centre of a pad or ring)."""
        return self.shape[0] // 2

    def profile_x_um(self) -> np.ndarray:
        """Pixel centres along the cross-section, µm."""
        return (np.arange(self.shape[1]) + 0.5) * self.pitch_um

    def extent_um(self) -> tuple[float, float, float, float]:
        """``imshow`` extent (left, right, bottom, top) in µm, row 0 at the top."""
        rows, cols = self.shape
        return (0.0, cols * self.pitch_um, rows * self.pitch_um, 0.0)
