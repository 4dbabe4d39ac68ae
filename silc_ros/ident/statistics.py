"""From per-layer kernels to the repeatable kernel, its confidence bound, the per-layer variation
and the interval bounds of the robust-convergence analysis.

With ``R`` layers of random pulse widths and their least-squares kernels ``ĥ_l`` (:mod:`.kernel_fit`),
each ``ĥ_l = h̄ + δ_l + e_l``: the repeatable kernel ``h̄`` (nominal plus repetitive error, the part
a controller can learn), the layer's own variation ``δ_l`` (mean 0, per-tap variance ``σ_k²``) and the
estimation error ``e_l`` (covariance ``Σ_l`` of (I3)). Then

    ĥ = (1/R) Σ_l ĥ_l,     Cov ĥ = S / R,                                      (I4)
    σ_k² = s_k² - ē_k²,    ē_k² = max((1/R) Σ_l (Σ_l)_kk, median_{k∈small} s_k²),      (I5)

the second term of ``ē_k²`` a floor read on the ``K/6`` smallest taps of ``ĥ`` (the support's corners,
where the droplet deposits almost nothing): the covariance of (I3) assumes a white residual, which the
spreading left in it is not (I5a).

``S`` the sample covariance of the ``ĥ_l`` and ``s_k²`` its diagonal. The per-layer variation is
summarised by one relative variance ``v`` (``σ_k² = v h̄_k²``, the printer model of Afkhami et al.
2022 Sec. 2), pooled over taps with weights ``w_k ∝ (v h̄_k² + ē_k²)^-2 h̄_k⁴`` so that taps whose
estimate is mostly estimation noise count little:

    v̂ = Σ_k w_k σ_k²/(h̄_k² J_k) / Σ_k w_k,   h̄_k² ≈ ĥ_k² - s_k²/R,            (I6)

``J_k = 1 + 4 (σ_k² + ē_k²)/(R h̄_k²)`` taking out the second-order bias of dividing by an estimated
square (I6a).

95 % confidence bound of the repeatable kernel: with the per-tap variances of the pooled model
``c_k = v̂ h̄_k² + ē_k²``, ``R ‖ĥ - h̄‖_F²`` is distributed as ``Σ_k c_k z_k²`` (``z_k`` standard
normal) over the estimate's scatter ``χ²_{ν_v}/ν_v`` (``ν_v`` the degrees of freedom of ``v̂``); β is its
95 % quantile (fixed pseudo-random draws),

    β = sqrt(q_0.95(Σ_k c_k z_k² / (χ²_{ν_v}/ν_v)) / R),                          (I7)

which shrinks as ``1/sqrt(R)``. Interval bounds per tap covering a fraction ``p`` of the per-layer
kernels (prediction intervals of a new layer, Altın et al. Sec. III-A ``h̲ ≤ h ≤ h̄``):

    ĥ_k ± z_{(1+p)/2} sqrt((v̂ h̄_k² + ē_k²)(1 + 1/R)).                           (I8)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats

__all__ = ["KernelStatistics", "kernel_statistics", "confidence_bound", "pooled_relative_variance"]


@dataclass(frozen=True, eq=False)
class KernelStatistics:
    """(I4)-(I8) of one set of per-layer kernels (nm/µm; variances (nm/µm)²)."""

    kernel: np.ndarray                  # ĥ
    covariance: np.ndarray              # S / R, K x K
    confidence_bound: float             # β of (I7), nm/µm (Frobenius)
    tap_variance: np.ndarray            # σ_k² of (I5), kernel shape
    estimation_variance: np.ndarray     # ē_k², kernel shape
    relative_variance: float            # v̂ of (I6)
    relative_variance_interval: tuple[float, float]
    lower: np.ndarray                   # (I8)
    upper: np.ndarray
    layers: int


def confidence_bound(covariance: np.ndarray, layers: int, level: float = 0.95,
                     second_dof: float | None = None, draws: int = 40000) -> float:
    """β of (I7): ``‖ĥ - h̄‖_F ≤ β`` with probability ``level``.

    ``covariance`` is the per-layer covariance of the kernels (the pooled model's diagonal in
    :func:`kernel_statistics`), ``second_dof`` the degrees of freedom of its estimate (default
    ``(R - 1) ν``). The quantile of ``Σ_k c_k z_k² / (χ²_ν_v / ν_v)`` is taken from ``draws`` fixed
    pseudo-random draws (the weighted sum's tail is heavier than Satterthwaite's ``F(ν, ν_v)`` when one
    tap dominates, as the centre of a droplet kernel does).
    """
    diag = np.clip(np.diag(covariance), 0.0, None)
    total = float(diag.sum())
    if total <= 0 or layers < 2:
        return 0.0 if total <= 0 else float("inf")
    dof = total ** 2 / float(np.sum(diag ** 2))
    dof_v = (layers - 1) * dof if second_dof is None else second_dof
    rng = np.random.default_rng(0)
    weighted = (rng.standard_normal((draws, diag.size)) ** 2) @ diag
    scale = rng.chisquare(dof_v, draws) / dof_v
    return float(np.sqrt(np.quantile(weighted / scale, level) / layers))


def pooled_relative_variance(tap_variance: np.ndarray, estimation_variance: np.ndarray, centre_squared: np.ndarray,
                             layers: int, level: float = 0.95) -> tuple[float, tuple[float, float], float]:
    """v̂ of (I6), its ``level`` confidence interval and the degrees of freedom behind it (chi-square with
    the weights' effective number of taps times ``R - 1``)."""
    sigma2 = np.ravel(tap_variance)
    noise = np.ravel(estimation_variance)
    centre2 = np.maximum(np.ravel(centre_squared), 0.0)
    usable = centre2 > 0
    if not usable.any():
        return 0.0, (0.0, 0.0), 1.0
    # 1/ĥ² overestimates 1/h̄² by its relative variance 4 Var(ĥ_k)/h̄_k² (second order): taken out (I6a)
    jensen = 1.0 + 4.0 * (sigma2 + noise) / layers / np.where(usable, centre2, 1.0)
    ratio = np.where(usable, sigma2 / np.where(usable, centre2, 1.0) / jensen, 0.0)
    weights = usable * centre2 ** 2 / np.maximum(centre2 * np.median(ratio[usable]) + noise, 1e-300) ** 2
    v = float(np.sum(weights * ratio) / np.sum(weights))
    for _ in range(3):                       # re-weight with the pooled value itself
        weights = usable * centre2 ** 2 / np.maximum(centre2 * max(v, 1e-12) + noise, 1e-300) ** 2
        v = float(np.sum(weights * ratio) / np.sum(weights))
    v = max(v, 0.0)
    effective_taps = float(np.sum(weights) ** 2 / np.sum(weights ** 2))
    dof = max((layers - 1) * effective_taps, 1.0)
    tail = (1.0 - level) / 2.0
    interval = (v * dof / float(scipy.stats.chi2.ppf(1 - tail, dof)), v * dof / float(scipy.stats.chi2.ppf(tail, dof)))
    return v, interval, dof


def kernel_statistics(layer_kernels: np.ndarray, layer_covariances: np.ndarray, coverage: float = 0.99,
                      level: float = 0.95) -> KernelStatistics:
    """(I4)-(I8) of ``R`` per-layer kernels ``(R, kr, kc)`` and their ``(R, K, K)`` estimation covariances."""
    kernels = np.asarray(layer_kernels, dtype=float)
    count, shape = kernels.shape[0], kernels.shape[1:]
    flat = kernels.reshape(count, -1)
    mean = flat.mean(axis=0)
    sample = np.cov(flat, rowvar=False, ddof=1) if count > 1 else np.zeros((flat.shape[1],) * 2)
    s2 = np.diag(sample).copy()
    e2 = np.mean(np.diagonal(np.asarray(layer_covariances), axis1=1, axis2=2), axis=0)
    # (I5a) the least-squares covariance assumes a white residual; the spreading the fit leaves is not, so the
    # floor of the estimation noise is read where the kernel has (almost) nothing: the smallest taps
    smallest = np.argsort(np.abs(mean))[:max(1, mean.size // 6)]
    e2 = np.maximum(e2, float(np.median(s2[smallest])) if count > 1 else 0.0)
    sigma2 = np.maximum(s2 - e2, 0.0)
    centre2 = np.maximum(mean ** 2 - s2 / count, 0.0)
    v, interval, dof = pooled_relative_variance(sigma2, e2, centre2, count, level)
    z = float(scipy.stats.norm.ppf(0.5 + coverage / 2.0))
    half = z * np.sqrt((v * centre2 + e2) * (1.0 + 1.0 / count))
    model_variance = v * centre2 + e2                  # per tap: the pooled model (I6) plus estimation noise
    bound = confidence_bound(np.diag(model_variance), count, level, second_dof=dof)
    return KernelStatistics(mean.reshape(shape), sample / count, bound,
                            sigma2.reshape(shape), e2.reshape(shape), v, interval,
                            (mean - half).reshape(shape), (mean + half).reshape(shape), count)
