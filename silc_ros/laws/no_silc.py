"""First-order norm-optimal SILC (NO-SILC), Altın et al. Sec. VII-B.

Minimises, at every iteration and spatial frequency,

    J = q |E_{j+1}|² + s |F_{j+1}|² + r |F_{j+1} - F_j|²

where ``q`` weights the error, ``s`` the input and ``r`` the change of input
from iteration to iteration. The minimising update ``F_{j+1} = L_f F_j + L_e E_j``
has the filters

    L_f = (r + q |H0|²) / (q |H0|² + s + r),     L_e = q H0* / (q |H0|² + s + r).

In layer-to-layer printing the error a first-order law learns from is the
layer error ``Δe`` (the increment the layer missed); in the run-to-run mode of
Altın et al. Sec. VII (one layer on a fresh substrate per iteration) it is the
layer's whole error, which is the same thing.
"""
from __future__ import annotations

import numpy as np

from .spectral_law import SpectralLaw


def check_weights(**weights: float) -> None:
    """Raise ``ValueError`` unless every weight is finite and nonnegative."""
    for name, value in weights.items():
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ValueError(f"weight {name} must be finite and nonnegative, got {value!r}")


def no_silc_filters(transfer: np.ndarray, q: float, s: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """NO-SILC learning filters ``(L_f, L_e)`` for the nominal transfer ``H0``.

    Parameters
    ----------
    transfer : ndarray
        ``H0(u, v)`` (any shape; usually the ``rfft2`` half spectrum).
    q, s, r : float
        Error, input and input-change weights (Altın et al. Sec. VII-B).
    """
    check_weights(q=q, s=s, r=r)
    if s + r <= 0 and np.any(transfer == 0):
        raise ValueError("s + r must be positive where H0 vanishes")
    power = np.abs(transfer) ** 2
    denominator = q * power + s + r
    return (r + q * power) / denominator, q * np.conj(transfer) / denominator


def no_silc_law(transfer: np.ndarray, q: float, s: float, r: float) -> SpectralLaw:
    """NO-SILC as a :class:`SpectralLaw` acting on the layer error ``Δe``."""
    input_filter, error_filter = no_silc_filters(transfer, q, s, r)
    zeros = np.zeros_like(error_filter)
    return SpectralLaw("no_silc", input_filter, zeros, error_filter, zeros,
                       {"q": float(q), "s": float(s), "r": float(r)})
