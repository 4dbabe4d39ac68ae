"""The worst spatially invariant member of an interval plant: exact, by the zonotope's support function.

Beyond Altın et al.. Theorem 1 (``r_int ≤ r_max``) is a *sufficient* condition that
covers every member of the interval set ``h̲ ≤ h ≤ h̄`` (Altın et al. Sec. III-A),
spatially and iteration varying. For the members that are the same at every
droplet and every iteration (a persistent, BCCB plant ``H = H_o + ΔH``, the
"repetitive model error" of a real printer) the question has an exact answer.
With a first-order law ``F_{j+1} = L_f F_j + L_e E_j`` (Altın et al. eq. 4) the
iteration map ``T = L_f - L_e H`` is BCCB, so (Altın et al. Sec. II-C, property 2)

    ‖T‖₂ = ρ(T) = max_k |T_o(k) - L_e(k) ΔH(k)|,     T_o = L_f - L_e H_o,     (V1)

and the loop converges monotonically iff (V1) < 1, diverges iff > 1.

For a fixed bin ``k``, ``ΔH(k) = Σ_ab δ_ab e^{-iθ_ab(k)}`` with ``θ_ab(k) =
u a + v b`` (tap offset ``(a, b)``, ``(u, v)`` the bin's angular frequencies)
and ``|δ_ab| ≤ h_r(a, b)``, so ``T(k) = T_o(k) + Σ δ_ab w_ab(k)`` with
``w_ab = -L_e e^{-iθ_ab}`` ranges over a zonotope in the complex plane. The
largest modulus over a convex set is its support function maximised over
directions, ``max |T| = max_φ max_δ Re(e^{-iφ} T)``, and for a direction ``φ``
the inner maximum is the vertex

    δ_ab(φ) = h_r(a, b) · sign Re(e^{-iφ} w_ab(k)).                            (V2)

(V2) is constant on the arcs between the ``2K`` breakpoints
``φ = arg w_ab ± π/2`` (``K`` taps), so evaluating (V2) at each arc's midpoint
and taking the largest ``|T(k)|`` gives the exact maximum over the whole
interval set at bin ``k`` (attained at a vertex, as in Altın et al. Prop. 1). The
largest over bins is the exact worst-case spectral radius over all BCCB
members, and its maximising vertex is a kernel of the set:
``h_v = h_o + δ``. Cost: ``O(bins · K²)`` instead of ``2^K`` vertices (about 0.05 s
at 100×100 with a 5×5 kernel, ``benchmarks/bench_rmc.py``).

Units as in :mod:`silc_ros.analysis.rmc`: filters as the controller applies them
(``L_e`` in µm per nm), kernels and radii in nm/µm.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft

from ..model.kernels import kernel_offsets, kernel_transfer
from .rmc import IntervalKernel


@dataclass(frozen=True, eq=False)
class WorstVertex:
    """The vertex of the interval set that maximises the iteration map's spectral radius (V1).

    Attributes
    ----------
    offset : ndarray
        ``δ = h_v - h_o`` (nm/µm, kernel shape); each tap is ``± h_r`` (or 0 where ``h_r = 0``).
    kernel : ndarray
        ``h_v = h_o + δ``, the worst spatially invariant plant.
    spectral_radius : float
        ``ρ(T) = max_k |T_o(k) - L_e(k) ΔH_v(k)|`` with the vertex plant (> 1: the loop diverges on it).
    nominal_radius : float
        ``‖T_o‖∞`` for comparison.
    bin : tuple of int
        Half-spectrum index ``(row, col)`` where the maximum is attained.
    """

    offset: np.ndarray
    kernel: np.ndarray
    spectral_radius: float
    nominal_radius: float
    bin: tuple[int, int]

    def as_dict(self) -> dict:
        return {"offset_nm_per_um": self.offset.tolist(), "kernel_nm_per_um": self.kernel.tolist(),
                "spectral_radius": self.spectral_radius, "nominal_spectral_radius": self.nominal_radius,
                "bin": list(self.bin)}


def bin_phases(kernel_shape: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    """``θ_ab(k) = u a + v b`` for every tap and half-spectrum bin, shape ``(K,) + half spectrum``.

    Consistent with :func:`silc_ros.model.kernels.kernel_transfer`: ``H(k) = Σ_ab h_ab e^{-iθ_ab(k)}``.
    """
    rows, cols = shape
    u = 2.0 * np.pi * scipy.fft.fftfreq(rows)[:, None]
    v = 2.0 * np.pi * scipy.fft.rfftfreq(cols)[None, :]
    offsets = kernel_offsets(np.zeros(kernel_shape))
    return np.stack([u * a + v * b for a, b in offsets])


def worst_bin_moduli(closed_loop: np.ndarray, error_filter: np.ndarray, radius: np.ndarray,
                     shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Per bin, the largest ``|T(k)|`` over the interval set and the tap signs that reach it.

    Parameters
    ----------
    closed_loop, error_filter : ndarray
        ``T_o`` and ``L_e`` on the half spectrum.
    radius : ndarray
        Tap radii ``h_r`` (nm/µm, kernel shape, nonnegative).
    shape : tuple of int
        The print grid.

    Returns
    -------
    moduli : ndarray
        ``max |T(k)|`` per half-spectrum bin (V2).
    signs : ndarray
        ``(K,) + half spectrum`` signs in {-1, 0, +1} of the maximising vertex at each bin.
    """
    radius = np.asarray(radius, dtype=float)
    t_o = np.asarray(closed_loop, dtype=complex)
    w = -np.asarray(error_filter, dtype=complex)[None] * np.exp(-1j * bin_phases(radius.shape, shape))
    base = np.angle(w)
    breaks = np.sort(np.concatenate([base + np.pi / 2, base - np.pi / 2]) % (2 * np.pi), axis=0)
    gaps = np.diff(np.concatenate([breaks, breaks[:1] + 2 * np.pi]), axis=0)
    directions = breaks + 0.5 * gaps                                    # (2K,) + bins: one per arc
    r = radius.ravel()[:, None, None]
    best_modulus = np.abs(t_o)
    best_signs = np.zeros(w.shape)
    for phi in directions:
        signs = np.sign(np.real(np.exp(-1j * phi)[None] * w))
        modulus = np.abs(t_o + np.sum(r * signs * w, axis=0))
        better = modulus > best_modulus
        best_modulus = np.where(better, modulus, best_modulus)
        best_signs = np.where(better[None], signs, best_signs)
    return best_modulus, best_signs


def worst_vertex(closed_loop: np.ndarray, error_filter: np.ndarray, interval: IntervalKernel,
                 shape: tuple[int, int]) -> WorstVertex:
    """The exact worst spatially invariant member of ``interval`` for the law ``(T_o, L_e)`` (V1, V2)."""
    moduli, signs = worst_bin_moduli(closed_loop, error_filter, interval.radius, shape)
    index = np.unravel_index(int(np.argmax(moduli)), moduli.shape)
    offset = signs[(slice(None),) + index].reshape(interval.radius.shape) * interval.radius
    kernel = interval.centre + offset
    radius = spectral_radius(closed_loop, error_filter, offset, shape)
    return WorstVertex(offset, kernel, radius, float(np.max(np.abs(closed_loop))), (int(index[0]), int(index[1])))


def iteration_map_moduli(closed_loop: np.ndarray, error_filter: np.ndarray, kernel_offset: np.ndarray,
                         shape: tuple[int, int]) -> np.ndarray:
    """``|T(k)| = |T_o(k) - L_e(k) ΔH(k)|`` per half-spectrum bin for a persistent tap offset ``ΔH``."""
    delta = kernel_transfer(np.asarray(kernel_offset, dtype=float), shape)
    return np.abs(np.asarray(closed_loop) - np.asarray(error_filter) * delta)


def spectral_radius(closed_loop: np.ndarray, error_filter: np.ndarray, kernel_offset: np.ndarray,
                    shape: tuple[int, int]) -> float:
    """``ρ(T) = max_k |T(k)|`` (V1): the per-iteration growth (> 1) or decay factor of the slowest mode."""
    return float(np.max(iteration_map_moduli(closed_loop, error_filter, kernel_offset, shape)))
