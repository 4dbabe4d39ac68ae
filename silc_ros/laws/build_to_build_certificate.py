"""Robust monotonic convergence from build to build: the interval certificate and the gain it chooses.

Equations (C1)-(C6) are derived in ``docs/build_to_build.md`` ("A build-domain convergence
certificate"), in the spirit of the robust monotonic-convergence (RMC) criterion of Altın et al.
for interval plants through the DFT.

The build-domain iteration of the LPV learner (:mod:`silc_ros.laws.build_to_build_lpv`) on the
input, linearised (no bound active) and per spatial frequency ``ω`` (BCCB, as Altın et al.):
``F^{k+1} = F^k + β ⊛ (F_opt - F^k)`` with ``F_opt = S (g_d - r̂_k)`` the minimiser of (L4) from
the mean residual ``r̂_k`` of (L3) and ``S(ω)`` its per-frequency gain on the nominal model. With
``x_k = F^k - F*`` (``F*`` prints the part with no repeatable error) and ``z_k = S P_k`` (``P_k``
build ``k``'s true operator ``Σ_l φ_l h_l``), at a learned bin (``β = 1``)::

    x_{k+1} = (1/k) Σ_{j<=k} (1 - z_j) x_j + w_k                                       (C1)

(``w_k`` the averaged non-repeatable part). The repeatable part of ``P`` is an interval set: a gain
error ``|δ| <= ε_rep`` of the whole kernel (the repetitive error ``δ h0`` of Afkhami et al. 2022)
and each tap within ``± (ε_tap + ε_spread) h0_ab``::

    P̄ ∈ Z(ω) = H0(ω) (1 + [-ε_rep, ε_rep]) + Σ_ab [-r_ab, r_ab] e^{-iθ_ab(ω)},
    r_ab = (ε_tap + ε_spread) h0_ab,    ε_spread = e^{2 κ D} - 1                           (C2)

(``ε_spread``: the change of an LPV kernel of eq. (1) when the neighbour height differences move by
up to ``D`` nm from the recorded scans the model uses; ``Z(ω)`` is a zonotope, C3). The per-layer
variation is drawn afresh every build, independent of the builds before: ``P_k - P̄`` has mean 0
and variance ``σ_b² ‖h0‖₂²`` (``σ_b² = σ² max Σ_l φ_l²``, ``σ²`` the identified per-layer variance
of a tap, relative). In expectation (C1) is ``m_{k+1} = m_k (1 - z̄/(k+1))``, ``x̄_{k+1} = (1 - z̄) m_k``
with ``m_k`` the mean of ``E x_1..E x_k``, so ``|E x_{k+1}| <= |1 - z̄/k| |E x_k|`` and, since
``z̄/k`` lies on the segment from 0 to ``z̄``, every build contracts if ``|1 - z̄| < 1``. For every
member of the interval set and in mean square over the per-layer draws::

    c(ω)² = max_{P̄ ∈ Z(ω)} |1 - S P̄|² + |S|² σ_b² ‖h0‖₂²  < 1                           (C4)

makes the error at bin ``ω`` fall monotonically from build to build, and at every bin where it
holds, the error map's 2-norm (Parseval). The maximum of the convex ``|1 - S P̄|²`` over the convex
``Z`` is attained at one of its vertices. The gain is chosen from (C4) with margin ``m``::

    β(ω) = 1 if c(ω) <= 1 - m,   else 0                                                  (C5)

(a frequency whose uncertainty the learner cannot certify keeps the last build's feed-forward: the
build-domain Q filter); ``c(ω)`` is the certified contraction factor of the bin (C6).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.kernels import kernel_offsets, kernel_transfer

__all__ = ["KernelInterval", "GainCertificate", "zonotope_vertices", "worst_factor", "certify_gain",
           "step_filter"]

@dataclass(frozen=True)
class KernelInterval:
    """The interval uncertainty of the build's kernels (C2), relative to each nominal tap.

    Attributes
    ----------
    repetitive : float
        ``ε_rep``: bound of the repetitive gain error of the whole kernel (relative, 0.1 = 10 %).
    taps : float
        ``ε_tap``: bound of a repetitive error of each tap on its own (relative to the tap).
    spreading : float
        ``ε_spread``: relative change of an LPV tap not seen by the model (from recorded scans).
    layer : float
        ``σ_b``: standard deviation of the per-layer variation averaged over the build (relative
        to each tap; not part of the interval, it enters (C4) as a variance).
    """

    repetitive: float
    taps: float
    spreading: float
    layer: float

    def __post_init__(self) -> None:
        for name in ("repetitive", "taps", "spreading", "layer"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"kernel interval {name} must be a finite number >= 0, got {value!r}")

    def radius(self, kernel: np.ndarray) -> np.ndarray:
        """``r_ab`` of (C2) (nm/µm, kernel shape)."""
        return (self.taps + self.spreading) * np.abs(np.asarray(kernel, dtype=float))

    def as_dict(self) -> dict:
        return {"repetitive": self.repetitive, "taps": self.taps, "spreading": self.spreading, "layer": self.layer}


def _phases(kernel_shape: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    """``e^{-iθ_ab(ω)}`` per tap and half-spectrum bin, as ``kernel_transfer`` defines ``H``."""
    import scipy.fft  # at first use: silc-cell imports the campaign loop but never certifies
    u = 2.0 * np.pi * scipy.fft.fftfreq(shape[0])[:, None]
    v = 2.0 * np.pi * scipy.fft.rfftfreq(shape[1])[None, :]
    return np.stack([np.exp(-1j * (u * a + v * b)) for a, b in kernel_offsets(np.zeros(kernel_shape))])


def zonotope_vertices(centre: np.ndarray, generators: np.ndarray) -> np.ndarray:
    """The vertices of ``centre + Σ_k δ_k g_k``, ``|δ_k| <= 1``, per bin (C3), in order around it.

    Parameters
    ----------
    centre : ndarray, complex, shape ``bins``
    generators : ndarray, complex, shape ``(K,) + bins``

    Returns
    -------
    ndarray, complex, shape ``(2K,) + bins``
        Every vertex of the zonotope (repeated where generators are parallel or zero). The generators
        are turned into the upper half plane and sorted by angle; from ``centre - Σ g`` the boundary is
        walked by adding ``2 g`` in that order, then back by subtracting them: the support points of
        the ``2K`` arcs of directions between the breakpoints ``arg g_k ± π/2``, found in ``O(K log K)``
        per bin (one ``argsort`` and two cumulative sums).
    """
    generators = np.asarray(generators, dtype=complex)
    flip = (generators.imag < 0) | ((generators.imag == 0) & (generators.real < 0))
    upper = np.where(flip, -generators, generators)
    order = np.argsort(np.angle(upper), axis=0, kind="stable")
    steps = 2.0 * np.cumsum(np.take_along_axis(upper, order, axis=0), axis=0)
    total = upper.sum(axis=0)
    return np.concatenate([centre - total + steps, centre + total - steps])


def worst_factor(step: np.ndarray, vertices: np.ndarray, gain: np.ndarray | float,
                 variance: float | np.ndarray = 0.0) -> np.ndarray:
    """``c_β(ω) = sqrt(max_v |1 - β S v|² + β² |S|² var)`` over the zonotope's vertices (C4), per bin
    (``β = 1``: (C4); a smaller constant ``β`` is the same step relaxed).

    ``var`` is the variance of the per-layer part of the operator, ``σ_b² ‖h0‖₂²`` (µm² per µm²).
    """
    gain = np.asarray(gain)
    worst = np.max(np.abs(1.0 - gain * step * vertices) ** 2, axis=0)
    return np.sqrt(worst + gain ** 2 * np.abs(step) ** 2 * variance)


def step_filter(transfer_um: np.ndarray, roughness_weight: float, input_weight: float) -> np.ndarray:
    """``S(ω) = q H0* / (q |H0|² + μ)``: the minimiser of (L4) on the nominal model, per bin.

    ``q = 1 + λ`` (the film's weight ``I + λ C_film`` away from the mean), ``q = 1`` at DC.
    """
    q = np.full(transfer_um.shape, 1.0 + roughness_weight)
    q[0, 0] = 1.0
    return q * np.conj(transfer_um) / (q * np.abs(transfer_um) ** 2 + input_weight)


@dataclass(frozen=True, eq=False)
class GainCertificate:
    """The chosen per-frequency gain (C5) and what (C4) certifies with it.

    Attributes
    ----------
    gain : ndarray
        ``β(ω) ∈ {0, 1}`` on the half spectrum (0: the bin is not learned).
    factor : ndarray
        ``c(ω)`` of (C4) with the chosen gain (1 where the gain is 0).
    unity_factor : ndarray
        ``c(ω)`` with ``β = 1`` everywhere (the gain without the certificate).
    interval : KernelInterval
    margin : float
    step : ndarray
        ``S(ω)`` (µm per µm of error).
    vertices : ndarray
        The vertices of ``Z(ω)`` (µm per µm), ``(2K,) + half spectrum``.
    variance : float
        ``σ_b² ‖h0‖₂²`` (µm² per µm²), the per-layer term of (C4).
    """

    gain: np.ndarray
    factor: np.ndarray
    unity_factor: np.ndarray
    interval: KernelInterval
    margin: float
    step: np.ndarray
    vertices: np.ndarray
    variance: float

    @property
    def learned_fraction(self) -> float:
        """Share of the half-spectrum bins with ``β > 0``."""
        return float(np.mean(self.gain > 0))

    @property
    def worst_learned_factor(self) -> float:
        """The largest ``c(ω)`` over the learned bins (<= 1 - margin)."""
        learned = self.gain > 0
        return float(self.factor[learned].max()) if learned.any() else 0.0

    def factor_of(self, gain: np.ndarray | float) -> np.ndarray:
        """``c_β(ω)`` of (C4) for another gain ``β`` (scalar or per bin)."""
        return worst_factor(self.step, self.vertices, np.broadcast_to(gain, self.step.shape), self.variance)

    def certifies(self, gain: np.ndarray | float) -> bool:
        """(C4) for another gain: ``c_β(ω) < 1`` at every bin where ``β > 0``."""
        learned = np.broadcast_to(gain, self.step.shape) > 0
        return bool(np.all(self.factor_of(gain)[learned] < 1.0))

    def as_dict(self) -> dict:
        return {"interval": self.interval.as_dict(), "margin": self.margin,
                "learned_fraction": self.learned_fraction, "worst_learned_factor": self.worst_learned_factor,
                "worst_unity_factor": float(self.unity_factor.max())}


def certify_gain(kernel: np.ndarray, shape: tuple[int, int], interval: KernelInterval, roughness_weight: float,
                 input_weight: float, margin: float) -> GainCertificate:
    """(C5): gain 1 at the bins whose certified factor (C4) is ``<= 1 - margin``, 0 elsewhere.

    Parameters
    ----------
    kernel : ndarray
        Nominal ``h0`` (nm/µm).
    shape : (int, int)
        The grid (even or odd columns).
    interval : KernelInterval
        (C2).
    roughness_weight, input_weight : float
        ``λ``, ``μ`` of (L4) (the step ``S``).
    margin : float
        ``m`` in ``[0, 1)``.
    """
    if not (np.isfinite(margin) and 0 <= margin < 1):
        raise ValueError(f"certificate margin must be in [0, 1), got {margin!r}")
    kernel = np.asarray(kernel, dtype=float)
    transfer = kernel_transfer(kernel, shape) / 1000.0
    step = step_filter(transfer, roughness_weight, input_weight)
    radius = interval.radius(kernel).ravel()[:, None, None] / 1000.0
    generators = np.concatenate([interval.repetitive * transfer[None], radius * _phases(kernel.shape, shape)])
    vertices = zonotope_vertices(transfer, generators)
    variance = (interval.layer * np.linalg.norm(kernel) / 1000.0) ** 2
    unity = worst_factor(step, vertices, 1.0, variance)
    certified = unity <= 1.0 - margin
    gain = certified.astype(float)
    return GainCertificate(gain, np.where(certified, unity, 1.0), unity, interval, float(margin), step, vertices,
                           float(variance))
