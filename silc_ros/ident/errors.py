"""The errors of identification: one class, one sentence a lab can act on."""
from __future__ import annotations

__all__ = ["IdentificationError"]


class IdentificationError(ValueError):
    """Calibration data that cannot give the model asked for (too few layers, rank-deficient maps,
    scans of another grid, NaN, a bag without maps, a malformed model or plan file)."""
