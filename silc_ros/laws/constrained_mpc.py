"""Input-constrained receding-horizon SILC-MPC (bounded, nonnegative pulse widths).

Afkhami et al.'s conclusion names non-negativity constraints on the input as future
work; Altın et al. Sec. III-D lists why additive manufacturing is a constrained
problem (material is only added, ``f ≥ 0``; the actuator saturates). The
unconstrained laws clip their output (Altın et al. eq. 8), which is optimal only
while nothing clips. Here the bounds are part of the SILC-MPC problem:

    minimise  J(f_{l+1}, ..., f_{l+N})          (cost (8), see :mod:`silc_ros.laws.silc_mpc`)
    subject to  lower ≤ f_{l+j} ≤ upper  elementwise, j = 1..N,

with ``lower = max(f_min, 0)`` and ``upper = f_max`` (µm) from the printer's
pulse-width limits (:attr:`PulseCalibration.input_limits_um`), optionally a
per-pixel ``upper`` map that is 0 in keep-out regions (``lower`` is lowered
to ``upper`` where ``upper < f_min``, so a keep-out pixel is fixed at 0).

The quadratic, posed via the unconstrained plan
------------------------------------------------
Cost (8) is quadratic in the horizon ``f = [f_1..f_N]`` with the BCCB Hessian
``X`` of eq. (9); its unconstrained minimiser is ``P = -X^{-1}(Z u_ILC + Y)``,
which :func:`silc_ros.laws.silc_mpc.silc_mpc_plan` computes per frequency. Up to a
constant (and the factor 2 of the printed cost),

    J(f) = ½ (f - P)ᵀ X (f - P),     ∇J(f) = X (f - P),                   (C1)

and per spatial frequency ``(u, v)`` the lifted ``X`` is the ``N x N`` real
symmetric ``X(u, v)`` of :func:`~silc_ros.laws.silc_mpc.horizon_matrices`. ``P`` is
linear in the layer data, ``P = G_f F_l + G_e E_l + G_Δe ΔE_l + G_r R``; the
four gain stacks ``G`` (shape ``(N,) + half spectrum``) are obtained once at
construction by calling ``silc_mpc_plan`` with unit spectra, so the cost
terms are not re-derived here.

ADMM with the per-frequency factorisation
-----------------------------------------
The box couples nothing in space, the Hessian couples nothing in frequency.
ADMM (Boyd et al. 2011, scaled form, over-relaxation ``α``) splits them:
minimise ``J(f) + I_box(z)`` subject to ``f = z``,

    f^{k+1} = argmin J(f) + ρ/2 |f - z^k + u^k|²
            = P + ρ (X + ρI)^{-1} (FFT(z^k - u^k) - P)      per frequency  (A1)
    f̂       = α f^{k+1} + (1 - α) z^k
    z^{k+1} = Π_box(f̂ + u^k)                                 elementwise   (A2)
    u^{k+1} = u^k + f̂ - z^{k+1}                                             (A3)

``(X(u, v) + ρI)^{-1}`` is computed once per design (``N x N`` per
frequency), so one iteration costs one forward and one inverse FFT of the
``N`` horizon maps, a batched ``N x N`` matrix-vector product and a clip.
The penalty defaults to ``ρ = sqrt(λ_min λ_max)`` of ``X`` over all
frequencies (the classical choice for a strongly convex quadratic) and
``α = 1.8`` (on the pad, ring, keep-out and staircase patterns of
``benchmarks/compare_constrained.py`` these took the fewest iterations among
``ρ`` × {0.7, 1, 1.4} and ``α`` ∈ {1.6, 1.8}). The returned input is ``z``, which satisfies the bounds exactly.

Stopping: the KKT tolerance
---------------------------
``z`` is optimal iff it is a fixed point of the projected-gradient map; the
documented optimality measure is the relative natural residual

    res(z) = ‖z - Π_box(z - ∇J(z) / L)‖₂ / max(‖z‖₂, 1e-12 √n),           (K1)

``L = max λ(X)`` (so ``∇J / L`` is in µm), ``∇J(z) = X (z - P)`` evaluated by
FFT. ``res = 0`` exactly at the KKT point (stationarity with multipliers of
the right sign on active bounds). (K1) needs ``∇J(z)``, two more FFTs, so
each iteration first screens it with the gradient ADMM already has: the
f-update (A1) is optimal, so ``∇J(f^{k+1}) = ρ(z^k - u^k - f^{k+1})`` exactly,
and

    screen = ‖z^{k+1} - Π_box(z^{k+1} - ∇J(f^{k+1}) / L)‖₂ / ‖z^{k+1}‖₂          (K2)

differs from (K1) by at most ``‖X(z - f)‖ / (L‖z‖) ≤ ‖z - f‖ / ‖z‖`` (in
practice (K2) ≈ (K1)). Only when (K2) passes is (K1) evaluated, and the
solver stops when ``res(z) ≤ tolerance`` (default ``1e-4``) or after
``max_iterations`` (default 200); the reported residual is always (K1). For a
strongly convex quadratic the distance to the minimiser is of order
``(L/μ) res(z) ‖z‖`` (``μ = min λ(X)``; ``L/μ ≈ 10`` for the Table 1 weights
in µm units), so tests that need 1e-6 agreement with a dense solve use
``tolerance=1e-11``.

Warm start: after layer ``l`` the horizon ``[z_1..z_N]`` and the scaled dual
``u`` are kept and shifted, ``[z_2..z_N, z_N]``, to start layer ``l + 1``
(the dual carries the active set). Without a previous layer ADMM starts from
``z = Π_box(P)``, ``u = 0``. If ``P`` is feasible it is the answer
(``∇J(P) = 0``): the solver returns it with 0 iterations and residual 0, so
with inactive bounds the law is the unconstrained fast solver exactly.

Spatial error weight (eq. W0-W7 of ``docs/constrained.md``)
-----------------------------------------------------------
With a per-pixel map ``W(x, y) >= 0`` every predicted error of cost (8) is
weighted as ``‖W^{1/2} e‖²`` (the effort terms are not). This is not diagonal
in frequency. Regrouped by the input sum each error depends on
(:func:`horizon_error_terms`),

    J_W(f) = ½ Σ_j ω_j ‖W^{1/2}(y_j - m_j)‖² + ½ fᵀ E f - bᵀ f,   y_j = H0 Σ_{n<=j} f_n,   (W1)

and :class:`WeightedHorizonSolver` splits the predictions out, ``y = A f``
(penalty ``κ ω_j``), beside ``z = f`` (penalty ``ρ``): the f-block is an
``N x N`` solve per frequency with ``(E + ρI + κ(X - E))^{-1}`` factorised
once per design (W2), the z-block the clip (W3), the y-block the elementwise
shrink ``y = (W m + κ a)/(W + κ)`` (W4). It stops on the natural residual
(W6) of ``J_W`` (gradient (W5) by FFT), evaluated only when the screen (W7)
passes: (K2) with the f-block's part of ``∇J_W(f^{k+1})``, ``ρ(z^k - u^k -
f^{k+1})`` (the split's part vanishes at the ADMM fixed point; no FFT).
``W = None`` or all ones keeps the unweighted solver above, bit for bit.
:func:`silc_ros.model.patterns.film_error_weights` builds ``W`` = 1 on the
film and a ``margin_weight`` off it. A roughness weight ``λ_ρ`` adds the film
variance of every predicted error, ``Q = diag(W) + λ_ρ C_film``
(:mod:`silc_ros.laws.error_norm`, eq. R1-R2); the y-block is then a
Sherman–Morrison solve, everything else is unchanged.

Units: the weights act on errors in the design unit of
:meth:`silc_ros.laws.presets.ControllerDesign.build_law` (today µm, the plant
entering as ``H0 / 1000``): the law is built on the scaled transfer and
:meth:`ConstrainedSilcMpcLaw.with_error_units` divides the error and
reference spectra by that unit before the plan, exactly like
:meth:`SpectralLaw.with_error_units` does with the filters. Inputs and bounds
are in µm.

Bounds as parameters: ``ControllerDesign("silc_mpc_constrained", weights)``
uses ``PulseCalibration()``'s limits (0 to 2 µm for 0 to 4000 µs).
:func:`constrained_design` (a :class:`ConstrainedDesign`) takes another
calibration, a per-pixel upper-bound map (keep-out) and ADMM settings, and
goes through :func:`silc_ros.loop.simulator.simulate` like any design.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from ..model.calibration import PulseCalibration
from ..model.kernels import SpectralGrid
from .error_norm import ErrorNorm, check_error_weight_map, check_roughness_weight
from .presets import ControllerDesign
from .silc_mpc import MpcWeights, horizon_gains, horizon_matrices, silc_mpc_plan

ALGORITHM = "silc_mpc_constrained"
DEFAULT_TOLERANCE = 1e-4
DEFAULT_MAX_ITERATIONS = 200
DEFAULT_RELAXATION = 1.8
DEFAULT_ERROR_PENALTY = 1.0


def default_error_penalty(weight_max: float, roughness_weight: float) -> float:
    """``κ`` of the error split: ``κ_0 sqrt(1 + λ_ρ / W_max)`` (exactly ``κ_0`` without a roughness weight).

    ``Q`` of eq. (R1) has eigenvalues up to ``W_max + λ_ρ``; with ``κ_0`` alone the iterations
    doubled at ``λ_ρ = 4`` (docs/constrained.md, "Penalties").
    """
    if roughness_weight == 0 or weight_max <= 0:
        return DEFAULT_ERROR_PENALTY
    return DEFAULT_ERROR_PENALTY * float(np.sqrt(1.0 + roughness_weight / weight_max))


@dataclass(frozen=True, eq=False)
class HorizonSolution:
    """What one constrained solve returns.

    Attributes
    ----------
    horizon_um : ndarray
        ``[f_{l+1}, ..., f_{l+N}]`` in µm, shape ``(N, M, N_cols)``, within the bounds.
    dual : ndarray
        Scaled ADMM dual ``u`` (same shape); ``ρ u`` is the bound multiplier.
    iterations : int
        ADMM iterations done.
    residual : float
        KKT residual (K1) of ``horizon_um``.
    converged : bool
        ``residual <= tolerance``.
    """

    horizon_um: np.ndarray
    dual: np.ndarray
    iterations: int
    residual: float
    converged: bool


def _norm(x: np.ndarray) -> float:
    """Euclidean norm without BLAS (``np.linalg.norm`` calls multi-threaded ``ddot``, whose idle
    threads spin on the cores the printer and the other nodes share)."""
    flat = x.reshape(-1)
    return float(np.sqrt(np.einsum("i,i->", flat, flat)))


def input_bounds_um(shape: tuple[int, int], input_limits_um: tuple[float, float] | None = None,
                    upper_bound_um: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel ``(lower, upper)`` input bounds (µm) on an ``M x N`` grid.

    Parameters
    ----------
    shape : tuple of int
        Grid ``(M, N)``.
    input_limits_um : (float, float), optional
        ``(f_min, f_max)``; default :attr:`PulseCalibration().input_limits_um`
        (0 µm and 2 µm for the default 0-4000 µs calibration).
    upper_bound_um : ndarray, optional
        Per-pixel upper bound map (0 in keep-out regions); combined with
        ``f_max`` by ``min``.

    Returns
    -------
    lower, upper : ndarray
        ``lower = min(max(f_min, 0), upper)`` (f ≥ 0 always; a pixel whose upper
        bound is below ``f_min`` is pinned to it), ``upper = min(f_max, map)``.
    """
    f_min, f_max = PulseCalibration().input_limits_um if input_limits_um is None else input_limits_um
    f_min, f_max = max(float(f_min), 0.0), float(f_max)
    if not (np.isfinite(f_max) and f_max > f_min):
        raise ValueError(f"input limits must satisfy 0 <= f_min < f_max < inf, got ({f_min}, {f_max}) µm")
    upper = np.full(shape, f_max)
    if upper_bound_um is not None:
        bound = np.asarray(upper_bound_um, dtype=float)
        if bound.shape != tuple(shape):
            raise ValueError(f"upper-bound map has shape {bound.shape}, the grid is {tuple(shape)}")
        if not np.all(np.isfinite(bound)) or np.any(bound < 0):
            raise ValueError("upper-bound map must be finite and nonnegative (0 marks keep-out pixels)")
        upper = np.minimum(upper, bound)
    return np.minimum(f_min, upper), upper


def natural_residual(horizon_um: np.ndarray, gradient: np.ndarray, lipschitz: float, lower: np.ndarray,
                     upper: np.ndarray) -> float:
    """Relative natural (projected-gradient) residual (K1/W3) of a feasible horizon, given ``∇J`` there."""
    gap = horizon_um - np.clip(horizon_um - gradient / lipschitz, lower, upper)
    return float(_norm(gap) / max(_norm(horizon_um), 1e-12 * np.sqrt(gap.size)))


def _kernels():
    """:mod:`silc_ros.laws.admm_kernels`, imported on first use: numba costs about 0.4 s and 65 MB of
    resident memory in a process, and most processes that import this module (every controller node,
    through the design builder) never solve a constrained problem."""
    from . import admm_kernels
    return admm_kernels


def _rows(maps: np.ndarray) -> np.ndarray:
    """A C-contiguous stack of maps (or spectra) as a ``(maps, pixels)`` view for the compiled loops."""
    if not maps.flags.c_contiguous:
        raise ValueError("the compiled ADMM loops work on C-contiguous stacks")   # an internal layout slip
    return maps.reshape((maps.shape[0], int(np.prod(maps.shape[1:]))))


def _flat_bounds(lower, upper, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Bounds as contiguous ``(M·N,)`` maps for the compiled loops (scalars are broadcast)."""
    return tuple(np.array(np.broadcast_to(np.asarray(b, dtype=float), shape)).ravel() for b in (lower, upper))


def _check_admm_settings(relaxation: float, tolerance: float, max_iterations: int) -> None:
    if not (0.0 < relaxation < 2.0):
        raise ValueError(f"ADMM relaxation must lie in (0, 2), got {relaxation}")
    if not (tolerance > 0) or max_iterations < 1:
        raise ValueError("tolerance must be positive and max_iterations at least 1")


class HorizonBoxSolver:
    """ADMM solver of ``min ½ (f - P)ᵀ X (f - P)`` s.t. ``lower ≤ f ≤ upper`` (eq. A1-A3, K1).

    Parameters
    ----------
    hessians : ndarray
        Per-frequency ``X(u, v)``, shape ``half_spectrum + (N, N)`` (from
        :func:`~silc_ros.laws.silc_mpc.horizon_matrices`).
    grid : SpectralGrid
        Spatial grid of the input maps.
    penalty : float, optional
        ADMM ``ρ``; default ``sqrt(λ_min λ_max)`` over all frequencies.
    relaxation : float
        Over-relaxation ``α`` in ``(0, 2)``.
    tolerance : float
        KKT tolerance on (K1).
    max_iterations : int
        Iteration cap.
    """

    def __init__(self, hessians: np.ndarray, grid: SpectralGrid, penalty: float | None = None,
                 relaxation: float = DEFAULT_RELAXATION, tolerance: float = DEFAULT_TOLERANCE,
                 max_iterations: int = DEFAULT_MAX_ITERATIONS) -> None:
        _check_admm_settings(relaxation, tolerance, max_iterations)
        self.grid = grid
        self.horizon = hessians.shape[-1]
        eigenvalues = np.linalg.eigvalsh(hessians)
        smallest, self.lipschitz = float(eigenvalues.min()), float(eigenvalues.max())
        if smallest <= 0:
            raise ValueError("the SILC-MPC Hessian is singular at some frequency (add s or r weight)")
        self.penalty = float(np.sqrt(smallest * self.lipschitz)) if penalty is None else float(penalty)
        if not self.penalty > 0:
            raise ValueError(f"ADMM penalty must be positive, got {penalty}")
        self.relaxation = float(relaxation)
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        eye = np.eye(self.horizon)
        # X and ρ (X + ρI)^{-1}: real symmetric per frequency, frequency-major (F, N, N) for
        # admm_kernels.frequency_matvec (a real times a complex entry: half the work of complex products)
        self._hessian = np.ascontiguousarray(hessians, dtype=float).reshape(-1, self.horizon, self.horizon)
        self._scaled_inverse = (self.penalty * np.linalg.inv(hessians + self.penalty * eye)).reshape(
            -1, self.horizon, self.horizon)

    def gradient(self, horizon_um: np.ndarray, plan_spectrum: np.ndarray) -> np.ndarray:
        """``∇J(f) = X (f - P)`` (C1) as spatial maps, shape ``(N, M, N_cols)``."""
        spectra = np.ascontiguousarray(self.grid.forward(horizon_um) - plan_spectrum)
        out = np.empty_like(spectra)
        _kernels().frequency_matvec(self._hessian, _rows(spectra), np.zeros_like(_rows(spectra)), _rows(out))
        return self.grid.inverse(out)

    def kkt_residual(self, horizon_um: np.ndarray, plan_spectrum: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray) -> float:
        """Relative natural residual (K1) of a feasible horizon."""
        return natural_residual(horizon_um, self.gradient(horizon_um, plan_spectrum), self.lipschitz, lower, upper)

    def solve(self, plan_spectrum: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              start_um: np.ndarray | None = None, dual: np.ndarray | None = None) -> HorizonSolution:
        """Minimise (C1) over the box from an optional warm start.

        Parameters
        ----------
        plan_spectrum : ndarray
            Unconstrained plan ``P`` (spectra of the ``N`` horizon maps).
        lower, upper : ndarray
            Bounds, broadcastable to one map ``(M, N_cols)``; the same for every layer of the horizon.
        start_um, dual : ndarray, optional
            Warm start ``z`` and scaled dual ``u``, shape ``(N, M, N_cols)``.
        """
        shape = (self.horizon,) + tuple(self.grid.shape)
        rho, alpha, tol = self.penalty, self.relaxation, self.tolerance
        unconstrained = self.grid.inverse(plan_spectrum)
        if np.all((unconstrained >= lower) & (unconstrained <= upper)):
            # P is feasible: it is the minimiser (∇J(P) = 0), no iteration needed
            return HorizonSolution(unconstrained, np.zeros(shape), 0, 0.0, True)
        if start_um is None:
            z = np.clip(unconstrained, lower, upper)
        else:
            z = np.clip(np.asarray(start_um, dtype=float).reshape(shape), lower, upper)
        u = np.zeros(shape) if dual is None else np.array(dual, dtype=float).reshape(shape)
        floor = 1e-12 * np.sqrt(z.size)
        n = self.horizon
        low, high = _flat_bounds(lower, upper, self.grid.shape)
        # (A1) as F = B + ρ(X + ρI)^{-1} FFT(z - u) with B = P - ρ(X + ρI)^{-1} P fixed for this layer
        plan_spectrum = np.ascontiguousarray(plan_spectrum)
        base = np.empty_like(plan_spectrum)
        _kernels().frequency_matvec(self._scaled_inverse, _rows(-plan_spectrum), _rows(plan_spectrum), _rows(base))
        target = z - u
        spectra = np.empty_like(plan_spectrum)
        residual = np.inf
        iterations = 0
        for iterations in range(1, self.max_iterations + 1):  # noqa: B007 - the count is returned
            _kernels().frequency_matvec(self._scaled_inverse, _rows(self.grid.forward(target)), _rows(base),
                                          _rows(spectra))
            f = self.grid.inverse(spectra)
            # (A2)-(A3); screen (K2): ∇J(f) = ρ(z - u - f) by the optimality of (A1), in place of ∇J(z)
            gap2, z2 = _kernels().box_update(f.reshape(n, -1), z.reshape(n, -1), u.reshape(n, -1),
                                               target.reshape(n, -1), low, high, alpha, rho, self.lipschitz)
            if np.sqrt(gap2) <= tol * max(np.sqrt(z2), floor):
                residual = self.kkt_residual(z, plan_spectrum, lower, upper)
                if residual <= tol:
                    break
        else:
            residual = self.kkt_residual(z, plan_spectrum, lower, upper)
        return HorizonSolution(z, u, iterations, residual, residual <= tol)


def horizon_error_terms(weights: MpcWeights) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cost (8) regrouped as one error term per horizon layer (eq. W1), from the gains of eq. (9)-(12).

    Every predicted error of cost (8) is ``c - H Σ_{n<=j} f_n`` for some ``j``
    (eq. 5: ``Δe_{l+1}``, ``e_{l+1}`` with ``j = 1``; eq. 13: ``e_{l+j}``; the
    terminal ``e_{l+N}``). Grouped by ``j``,
    ``Σ_k w_k |c_k - y_j|² = ω_j |y_j - m_j|² + const`` with
    ``ω_j m_j = a_j d + b_j e_l + c_j r`` (``d = Δe_l + H0 f_l``).

    Returns
    -------
    omega, gain_d, gain_e, gain_r : ndarray
        ``ω_j``, ``a_j``, ``b_j``, ``c_j`` for ``j = 1..N``: the differences
        of :func:`~silc_ros.laws.silc_mpc.horizon_gains` over ``j`` (tail, total,
        reference), plus ``q_Δe + q_1`` on ``ω_1`` and ``a_1``, so that
        ``Σ_{j>=max(i,k)} ω_j`` is the error weight of ``X_ik`` exactly.
    """
    q = np.asarray(weights.q)
    tail, total, reference = (np.append(g, 0.0) for g in horizon_gains(weights))
    omega = tail[:-1] - tail[1:]
    omega[0] += q[0] + q[1]
    gain_d = np.zeros(weights.horizon)
    gain_d[0] = q[0] + q[1]
    return omega, gain_d, total[:-1] - total[1:], reference[:-1] - reference[1:]


@dataclass(frozen=True, eq=False)
class WeightedLayerData:
    """One layer's data for :class:`WeightedHorizonSolver` (design units).

    Attributes
    ----------
    targets : ndarray
        ``m_j`` of eq. (W1) as spatial maps, one per active horizon layer, shape ``(n_active, M, N_cols)``.
    linear_spectrum : ndarray
        ``b`` of eq. (W1): ``r_1 F_l`` in row 1, zeros below, shape ``(N,) + half spectrum``.
    """

    targets: np.ndarray
    linear_spectrum: np.ndarray


class WeightedHorizonSolver:
    """ADMM for cost (8) with a spatial error weight ``W`` under the box (eq. W1-W7).

    Minimises, in the code's convention (half the printed cost (8)),

        J_W(f) = ½ Σ_j ω_j ‖W^{1/2} (H Σ_{n<=j} f_n - m_j)‖² + ½ fᵀ E f - bᵀ f      (W1)

    subject to ``lower ≤ f ≤ upper``; ``E`` is the input part of the Hessian
    (``s``, ``r``), ``ω_j, m_j`` come from :func:`horizon_error_terms`. The
    predicted errors are split off as ``y_j = H Σ_{n<=j} f_n`` (see
    ``docs/constrained.md``); the f-block is an ``N x N`` solve per frequency
    with ``(E + ρI + κ (X - E))^{-1}`` factorised once per design, the z-block
    is the clip and the y-block the shrink ``y = (Q + κI)^{-1} (Q m + κ a)``,
    elementwise for ``Q = diag(W)`` and by Sherman–Morrison with a roughness
    weight (eq. R2).

    Parameters
    ----------
    transfer : ndarray
        ``H0(u, v)`` (half spectrum) in the units the weights see.
    weights : MpcWeights
        ``q, s, r, P_N`` of Afkhami et al. eq. (8).
    error_weight_map : ndarray
        ``W(x, y) >= 0`` on the grid.
    grid : SpectralGrid
        Spatial grid.
    roughness_weight : float
        ``λ_ρ >= 0`` of eq. (R1): every predicted error is measured in
        ``‖e‖²_Q = ‖W^{1/2} e‖² + λ_ρ n_film var_film(e)`` (:mod:`silc_ros.laws.error_norm`).
    film_mask : ndarray, optional
        Boolean film map; needed when ``λ_ρ > 0``.
    penalty : float, optional
        Box penalty ``ρ``; default ``sqrt(λ_min λ_max)`` of the Hessian of (W1) bounds (see the docs).
    error_penalty : float, optional
        Dimensionless ``κ`` of the error split (its penalty is ``κ ω_j``); default :data:`DEFAULT_ERROR_PENALTY`.
    relaxation, tolerance, max_iterations :
        As :class:`HorizonBoxSolver`; the stopping rule is (W6), screened by (W7).
    """

    def __init__(self, transfer: np.ndarray, weights: MpcWeights, error_weight_map: np.ndarray, grid: SpectralGrid,
                 roughness_weight: float = 0.0, film_mask: np.ndarray | None = None,
                 penalty: float | None = None, error_penalty: float | None = None,
                 relaxation: float = DEFAULT_RELAXATION, tolerance: float = DEFAULT_TOLERANCE,
                 max_iterations: int = DEFAULT_MAX_ITERATIONS) -> None:
        _check_admm_settings(relaxation, tolerance, max_iterations)
        self.grid = grid
        self.norm = ErrorNorm(check_error_weight_map(error_weight_map, grid.shape), roughness_weight, film_mask)
        self.weight = self.norm.weight
        self.horizon = n = weights.horizon
        transfer = np.asarray(transfer, dtype=complex)
        power = np.abs(transfer) ** 2
        effort = horizon_matrices(np.zeros(1), weights)[0]                 # E: s and r terms only
        error_part = horizon_matrices(power, weights) - effort             # X - E = |H|² Σ_{j>=max(i,k)} ω_j
        w_min, w_max = self.norm.eigenvalue_bounds                         # W_min I ⪯ Q ⪯ (W_max + λ_ρ) I
        self.lipschitz = float(np.linalg.eigvalsh(effort + w_max * error_part).max())
        smallest = float(np.linalg.eigvalsh(effort + w_min * error_part).min())
        if smallest <= 0:
            raise ValueError("weighted cost is not strongly convex: where W = 0 every layer needs s_j or r_j weight")
        self.penalty = float(np.sqrt(smallest * self.lipschitz)) if penalty is None else float(penalty)
        self.error_penalty = (default_error_penalty(float(self.weight.max()), self.norm.roughness_weight)
                              if error_penalty is None else float(error_penalty))
        if not (self.penalty > 0 and self.error_penalty > 0):
            raise ValueError(f"ADMM penalties must be positive, got {penalty}, {error_penalty}")
        self.relaxation, self.tolerance, self.max_iterations = float(relaxation), float(tolerance), int(max_iterations)
        omega, self._gain_d, self._gain_e, self._gain_r = horizon_error_terms(weights)
        self.active = np.flatnonzero(omega > 0)
        self.omega = omega[self.active]
        self._transfer = transfer
        self._effort_diagonal = np.diag(effort).copy()
        self._effort_off = np.diag(effort, 1).copy()                      # E is tridiagonal (r couples j, j+1)
        self._r_first = float(weights.r[0])
        matrix = effort + self.penalty * np.eye(n) + self.error_penalty * error_part
        self._f_inverse = np.ascontiguousarray(np.linalg.inv(matrix).reshape(-1, n, n))   # real, (F, N, N)
        # the same operators flattened for the compiled loops (admm_kernels)
        self._omega_row = np.zeros(n)
        self._omega_row[self.active] = self.omega
        self._active_of_row = np.full(n, -1, dtype=np.int64)
        self._active_of_row[self.active] = np.arange(self.active.size)
        self._shrink = self.norm.shrink_operator(self.error_penalty)
        film = self.norm.film_weights
        self._film_flat = (self.weight if film is None else film).ravel()        # unread when λ_ρ = 0

    def layer_data(self, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
                   layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> WeightedLayerData:
        """``m_j`` and ``b`` of (W1) from ``F_l, E_l, ΔE_l, R`` (errors already in design units)."""
        disturbance = layer_error_spectrum + self._transfer * input_spectrum          # d = Δe_l + H0 f_l (eq. 5)
        j = self.active
        sums = (self._gain_d[j, None, None] * disturbance + self._gain_e[j, None, None] * total_error_spectrum
                + self._gain_r[j, None, None] * reference_spectrum)
        targets = self.grid.inverse(sums) / self.omega[:, None, None]
        linear = np.zeros((self.horizon,) + input_spectrum.shape, dtype=complex)
        linear[0] = self._r_first * input_spectrum
        return WeightedLayerData(targets, linear)

    # cumulative sums instead of matrix products: no BLAS (its idle threads spin on the shared cores)
    def _predict(self, spectra: np.ndarray) -> np.ndarray:
        """``y_a = H Σ_{n<=j_a} F_n`` as spatial maps (the predicted cumulative heights)."""
        return self.grid.inverse(self._transfer * np.cumsum(spectra, axis=0)[self.active])

    def gradient(self, horizon_um: np.ndarray, data: WeightedLayerData) -> np.ndarray:
        """``∇J_W(f) = E f - b + Σ_j ω_j A_jᴴ Q (A_j f - m_j)`` (W5) as spatial maps, shape ``(N, M, N_cols)``."""
        spectra = self.grid.forward(horizon_um)
        errors = self.grid.forward(self.norm.apply(self._predict(spectra) - data.targets))
        out = np.empty_like(spectra)
        _kernels().weighted_gradient_spectrum(
            _rows(spectra), _rows(errors), self._transfer.ravel(), self._omega_row, self._active_of_row,
            self._effort_diagonal, self._effort_off, _rows(data.linear_spectrum), _rows(out))
        return self.grid.inverse(out)

    def kkt_residual(self, horizon_um: np.ndarray, data: WeightedLayerData, lower: np.ndarray,
                     upper: np.ndarray) -> float:
        """Relative natural residual (W6) of a feasible horizon."""
        return natural_residual(horizon_um, self.gradient(horizon_um, data), self.lipschitz, lower, upper)

    def solve(self, data: WeightedLayerData, lower: np.ndarray, upper: np.ndarray, start_um: np.ndarray,
              dual: np.ndarray | None = None) -> HorizonSolution:
        """Minimise (W1) over the box from ``start_um`` (and the box dual ``dual``).

        The split variables start consistent with the start: ``y = A z``,
        ``v = Q (y - m) / κ`` (the y-block's optimality), so a warm start only
        needs ``z`` and ``u``, as for :class:`HorizonBoxSolver`.
        """
        shape = (self.horizon,) + tuple(self.grid.shape)
        rho, kappa, alpha, tol = self.penalty, self.error_penalty, self.relaxation, self.tolerance
        norm, targets, n, active = self.norm, data.targets, self.horizon, self.active
        z = np.clip(np.asarray(start_um, dtype=float).reshape(shape), lower, upper)
        u = np.zeros(shape) if dual is None else np.array(dual, dtype=float).reshape(shape)
        y = self._predict(self.grid.forward(z))
        v = norm.apply(y - targets) / kappa
        floor = 1e-12 * np.sqrt(z.size)
        weighted_targets = norm.apply(targets)
        low, high = _flat_bounds(lower, upper, self.grid.shape)
        forward_in = np.concatenate([z - u, y - v])                              # [z - u, y - v]: one FFT call
        spectra = np.empty((n + active.size,) + data.linear_spectrum.shape[1:], dtype=complex)
        transfer, linear = self._transfer.ravel(), _rows(data.linear_spectrum)
        shrink, film_scaled, rank_one, denominator = self._shrink
        residual = np.inf
        iterations = 0
        for iterations in range(1, self.max_iterations + 1):  # noqa: B007 - the count is returned
            # (W2) f-block per frequency, with the predictions A f of the split
            _kernels().weighted_f_update(self._f_inverse, _rows(self.grid.forward(forward_in)), transfer,
                                           self._omega_row, self._active_of_row, rho, kappa, linear, _rows(spectra))
            spatial = self.grid.inverse(spectra)                                 # [f, A f]
            # (W3) z-block: clip; (W4) y-block: shrink (R2); scaled duals; the screen (W7)
            gap2, z2 = _kernels().weighted_update(
                _rows(spatial), _rows(z), _rows(u), _rows(y), _rows(v), low, high, alpha, kappa, rho, self.lipschitz,
                self._film_flat, norm.roughness_weight, shrink.ravel(), film_scaled.ravel(), rank_one, denominator,
                _rows(weighted_targets), _rows(forward_in))
            if np.sqrt(gap2) <= tol * max(np.sqrt(z2), floor):
                residual = self.kkt_residual(z, data, lower, upper)
                if residual <= tol:
                    break
        else:
            residual = self.kkt_residual(z, data, lower, upper)
        return HorizonSolution(z, u, iterations, residual, residual <= tol)


class ConstrainedSilcMpcLaw:
    """Receding-horizon SILC-MPC with input bounds, warm-started layer to layer.

    Implements the :class:`~silc_ros.laws.spectral_law.SpectralLaw` interface that
    :class:`~silc_ros.loop.controller.LayerController` calls,
    ``next_input(grid, F_l, E_l, ΔE_l, R) -> f_{l+1}``, and exposes
    ``input_filter`` (the unconstrained ``L_f``, for the controller's shape
    check), ``name``, ``parameters``, ``last_iterations`` and
    ``last_residual`` (diagnostics of the last update), and
    ``iteration_history`` / ``residual_history`` (one entry per update).

    Parameters
    ----------
    transfer : ndarray
        Nominal ``H0(u, v)`` on the half spectrum, as the weights see it
        (scaled to the design unit when built through :mod:`silc_ros.laws.presets`).
    weights : MpcWeights
        ``q, s, r, P_N`` of Afkhami et al. eq. (8).
    input_limits_um : (float, float), optional
        ``(f_min, f_max)``; default from ``PulseCalibration()``.
    upper_bound_um : ndarray, optional
        Per-pixel upper bound (0 in keep-out regions).
    tolerance, max_iterations, penalty, relaxation :
        ADMM settings, see :class:`HorizonBoxSolver` (and :class:`WeightedHorizonSolver`).
    warm_start : bool
        Start each layer from the shifted previous horizon and dual.
    error_weight_map : ndarray, optional
        Spatial error weight ``W(x, y) >= 0`` (eq. W1) on every predicted
        error of cost (8); ``None`` or all ones is today's cost, solved by
        :class:`HorizonBoxSolver` bit for bit. Otherwise
        :class:`WeightedHorizonSolver` solves the weighted problem.
    error_penalty : float, optional
        ``κ`` of :class:`WeightedHorizonSolver` (weighted path only).
    roughness_weight : float
        ``λ_ρ >= 0`` of eq. (R1), dimensionless: adds ``λ_ρ`` times the film
        variance (``n_film`` × squared film roughness) of every predicted
        error to cost (8). ``0`` (default) adds nothing; ``> 0`` takes the
        weighted solver (with ``W ≡ 1`` if no map is given).
    film_mask : ndarray, optional
        Boolean film map of the pattern; needed when ``roughness_weight > 0``.
    bound_horizon : bool
        ``True``: the bounds are constraints of the horizon problem. ``False``:
        the horizon is the unconstrained minimiser of the same (weighted)
        cost and only ``f_{l+1}`` is clipped to the bounds (the baseline
        "clip the optimum of the same cost").
    """

    name = ALGORITHM

    def __init__(self, transfer: np.ndarray, weights: MpcWeights,
                 input_limits_um: tuple[float, float] | None = None, upper_bound_um: np.ndarray | None = None,
                 tolerance: float = DEFAULT_TOLERANCE, max_iterations: int = DEFAULT_MAX_ITERATIONS,
                 penalty: float | None = None, relaxation: float = DEFAULT_RELAXATION,
                 warm_start: bool = True, error_weight_map: np.ndarray | None = None,
                 error_penalty: float | None = None, bound_horizon: bool = True,
                 roughness_weight: float = 0.0, film_mask: np.ndarray | None = None) -> None:
        transfer = np.asarray(transfer)
        self.weights = weights
        self.transfer = transfer
        if error_weight_map is not None:
            error_weight_map = check_error_weight_map(error_weight_map)
            if np.all(error_weight_map == 1.0):
                error_weight_map = None                 # W ≡ 1 is cost (8) itself: the unweighted solver
        self.roughness_weight, self.film_mask = check_roughness_weight(roughness_weight, film_mask)
        if self.roughness_weight > 0 and error_weight_map is None:
            error_weight_map = np.ones(self.film_mask.shape)
        self.error_weight_map = error_weight_map
        self.error_penalty = error_penalty
        self.bound_horizon = bool(bound_horizon)
        self.input_limits_um = tuple(float(v) for v in (
            PulseCalibration().input_limits_um if input_limits_um is None else input_limits_um))
        self.upper_bound_um = None if upper_bound_um is None else np.asarray(upper_bound_um, dtype=float)
        self.warm_start = bool(warm_start)
        self.error_unit_nm = 1.0
        unit, zero = np.ones_like(transfer, dtype=complex), np.zeros_like(transfer, dtype=complex)
        # plan gains G_f, G_e, G_Δe, G_r: the unconstrained plan of unit spectra (linear in the data)
        self._gains = tuple(np.ascontiguousarray(silc_mpc_plan(transfer, weights,
                                                               *(unit if k == j else zero for k in range(4))))
                            for j in range(4))
        self.input_filter = self._gains[0][0]
        self._hessians = horizon_matrices(np.abs(transfer) ** 2, weights)
        _kernels().warm_up()
        self._solver_settings = {"penalty": penalty, "relaxation": relaxation, "tolerance": tolerance,
                                 "max_iterations": max_iterations}
        HorizonBoxSolver(self._hessians, SpectralGrid((1, 1)), **self._solver_settings)  # validate settings early
        self._solver: HorizonBoxSolver | None = None
        self._weighted: WeightedHorizonSolver | None = None
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None
        self.reset()

    @property
    def parameters(self) -> dict:
        return {**self.weights.as_dict(), "input_limits_um": list(self.input_limits_um),
                "upper_bound_map": self.upper_bound_um is not None, "error_unit_nm": self.error_unit_nm,
                "warm_start": self.warm_start,
                # only what differs from cost (8) with the bounds in the horizon (older records stay comparable)
                **({} if self.error_weight_map is None else {"error_weight_map": True}),
                **({} if self.roughness_weight == 0 else {"roughness_weight": self.roughness_weight}),
                **({} if self.bound_horizon else {"bound_horizon": False}),
                **({} if self.error_penalty is None else {"error_penalty": self.error_penalty}),
                **{k: v for k, v in self._solver_settings.items() if v is not None}}

    def reset(self) -> None:
        """Forget the warm start and the diagnostics (a new job)."""
        self._previous: HorizonSolution | None = None
        self.last_iterations = 0
        self.last_residual = float("nan")
        self.iteration_history: list[int] = []
        self.residual_history: list[float] = []

    def warm_start_state(self) -> dict | None:
        """The warm start (last horizon and scaled dual) for a checkpoint; ``None`` before the first update.

        A controller restored from a checkpoint without it still gives a
        solution within the KKT tolerance, but not bit-identical to an
        uninterrupted run (ADMM stops at a different iterate).
        """
        if self._previous is None:
            return None
        return {"horizon_um": self._previous.horizon_um.copy(), "dual": self._previous.dual.copy()}

    def restore_warm_start(self, state: dict | None) -> None:
        """Continue from :meth:`warm_start_state` (``None`` forgets the warm start)."""
        if state is None:
            self._previous = None
            return
        horizon = np.asarray(state["horizon_um"], dtype=float)
        dual = np.asarray(state["dual"], dtype=float)
        if horizon.shape != dual.shape or horizon.ndim != 3 or horizon.shape[0] != self.weights.horizon:
            raise ValueError(f"warm-start state must be two (N_mpc={self.weights.horizon}, M, N) maps")
        self._previous = HorizonSolution(horizon.copy(), dual.copy(), 0, float("nan"), False)

    def with_error_units(self, error_unit_nm: float) -> "ConstrainedSilcMpcLaw":
        """The same law fed with errors in nm when its weights act on errors in units of ``error_unit_nm``."""
        law = copy.copy(self)
        law.error_unit_nm = float(error_unit_nm)
        law.reset()
        return law

    def solver(self, grid: SpectralGrid) -> HorizonBoxSolver:
        """The ADMM solver of ``grid`` (built on first use: the factorisation needs the spatial shape)."""
        if self._solver is None or tuple(self._solver.grid.shape) != tuple(grid.shape):
            expected = (grid.shape[0], grid.shape[1] // 2 + 1)
            if self.input_filter.shape != expected:
                raise ValueError(f"law spectra {self.input_filter.shape} do not match the grid {grid.shape}")
            self._solver = HorizonBoxSolver(self._hessians, grid, **self._solver_settings)
            self._bounds = input_bounds_um(grid.shape, self.input_limits_um, self.upper_bound_um)
            self._weighted = None if self.error_weight_map is None else WeightedHorizonSolver(
                self.transfer, self.weights, self.error_weight_map, grid, roughness_weight=self.roughness_weight,
                film_mask=self.film_mask, error_penalty=self.error_penalty, **self._solver_settings)
        return self._solver

    def weighted_solver(self, grid: SpectralGrid) -> WeightedHorizonSolver | None:
        """The weighted-cost ADMM solver of ``grid`` (``None`` on the unweighted path)."""
        self.solver(grid)
        return self._weighted

    def bounds(self, grid: SpectralGrid) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel ``(lower, upper)`` (µm) on ``grid``."""
        self.solver(grid)
        return self._bounds

    def unconstrained_plan(self, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
                           layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> np.ndarray:
        """Spectrum of the unconstrained horizon ``P`` (what ``silc_mpc_plan`` returns), errors in nm."""
        g_f, g_e, g_d, g_r = self._gains
        scale = 1.0 / self.error_unit_nm
        return g_f * input_spectrum + scale * (g_e * total_error_spectrum + g_d * layer_error_spectrum
                                               + g_r * reference_spectrum)

    def plan(self, grid: SpectralGrid, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
             layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> HorizonSolution:
        """Constrained horizon for this layer's data (updates the warm start and diagnostics).

        With ``bound_horizon=False`` the horizon is unconstrained (not clipped).
        """
        solver = self.solver(grid)
        lower, upper = self._bounds if self.bound_horizon else (-np.inf, np.inf)
        spectra = (input_spectrum, total_error_spectrum, layer_error_spectrum, reference_spectrum)
        start = dual = None
        if self.warm_start and self._previous is not None:
            start = np.concatenate([self._previous.horizon_um[1:], self._previous.horizon_um[-1:]])
            dual = np.concatenate([self._previous.dual[1:], self._previous.dual[-1:]])
        if self._weighted is None:
            solution = solver.solve(self.unconstrained_plan(*spectra), lower, upper, start, dual)
        else:
            scale = 1.0 / self.error_unit_nm
            data = self._weighted.layer_data(input_spectrum, scale * total_error_spectrum,
                                             scale * layer_error_spectrum, scale * reference_spectrum)
            # cold start: the unweighted optimum, clipped (A2)
            start = np.clip(grid.inverse(self.unconstrained_plan(*spectra)), lower, upper) if start is None else start
            solution = self._weighted.solve(data, lower, upper, start, dual)
        self._previous = solution
        self.last_iterations, self.last_residual = solution.iterations, solution.residual
        self.iteration_history.append(solution.iterations)
        self.residual_history.append(solution.residual)
        return solution

    def next_input(self, grid: SpectralGrid, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
                   layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> np.ndarray:
        """``f_{l+1}`` (µm): the first map of the constrained horizon (receding horizon)."""
        first = self.plan(grid, input_spectrum, total_error_spectrum, layer_error_spectrum,
                          reference_spectrum).horizon_um[0]
        return first.copy() if self.bound_horizon else np.clip(first, *self._bounds)


@dataclass(frozen=True, eq=False)
class ConstrainedDesign(ControllerDesign):
    """``silc_mpc_constrained`` design with explicit bounds and solver settings.

    ``ControllerDesign("silc_mpc_constrained", weights)`` uses the defaults
    (bounds of ``PulseCalibration()``); this subclass carries the printer's
    limits, a per-pixel upper-bound map (keep-out regions), a spatial error
    weight map (eq. W1), a roughness weight with its film mask (eq. R1) and
    ADMM settings through
    :func:`~silc_ros.loop.simulator.simulate` and ``build_law``.
    """

    algorithm: str = ALGORITHM
    weights: MpcWeights = None
    label: str = ""
    input_limits_um: tuple[float, float] | None = None
    upper_bound_um: np.ndarray | None = None
    solver_options: dict = field(default_factory=dict)
    error_weight_map: np.ndarray | None = None
    roughness_weight: float = 0.0
    film_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.algorithm != ALGORITHM or not isinstance(self.weights, MpcWeights):
            raise ValueError(f"ConstrainedDesign is the {ALGORITHM!r} algorithm with MpcWeights")
        super().__post_init__()
        check_roughness_weight(self.roughness_weight, self.film_mask)

    def build_normalised_law(self, transfer: np.ndarray) -> ConstrainedSilcMpcLaw:
        return ConstrainedSilcMpcLaw(transfer, self.weights, input_limits_um=self.input_limits_um,
                                     upper_bound_um=self.upper_bound_um, error_weight_map=self.error_weight_map,
                                     roughness_weight=self.roughness_weight, film_mask=self.film_mask,
                                     **self.solver_options)

    def as_dict(self) -> dict:
        weight = self.error_weight_map
        return {**super().as_dict(), "input_limits_um": self.input_limits_um,
                "upper_bound_map": self.upper_bound_um is not None, **self.solver_options,
                **({} if weight is None else {"error_weight_range": [float(weight.min()), float(weight.max())]}),
                **({} if not self.roughness_weight else {"roughness_weight": float(self.roughness_weight)})}


def constrained_design(weights: MpcWeights, calibration: PulseCalibration | None = None,
                       upper_bound_um: np.ndarray | None = None, label: str = "",
                       error_weight_map: np.ndarray | None = None, margin_weight: float | None = None,
                       reference=None, roughness_weight: float = 0.0, **solver_options) -> ConstrainedDesign:
    """Constrained SILC-MPC design: bounds from ``calibration`` and a map, optional spatial error weight.

    Parameters
    ----------
    weights : MpcWeights
        ``q, s, r, P_N`` of Afkhami et al. eq. (8).
    calibration : PulseCalibration, optional
        Source of ``(f_min, f_max)`` (default ``PulseCalibration()``).
    upper_bound_um : ndarray, optional
        Per-pixel upper bound (0 in keep-out regions).
    label : str
        Name in tables.
    error_weight_map : ndarray, optional
        Explicit ``W(x, y) >= 0`` of eq. (W1).
    margin_weight : float, optional
        Build ``W`` from ``reference`` instead: 1 on the film, ``margin_weight``
        (in [0, 1]) off it (margin and keep-out); see
        :func:`silc_ros.model.patterns.film_error_weights`. ``None`` = uniform (cost (8)).
    reference : Reference, optional
        Needed with ``margin_weight`` and ``roughness_weight`` (its film mask).
    roughness_weight : float
        ``λ_ρ >= 0`` of eq. (R1): the film variance of every predicted error
        joins cost (8) with this weight (the film is ``reference.film_mask``).
    **solver_options
        ``tolerance``, ``max_iterations``, ``penalty``, ``relaxation``,
        ``warm_start``, ``error_penalty``, ``bound_horizon`` of :class:`ConstrainedSilcMpcLaw`.
    """
    if margin_weight is not None:
        if error_weight_map is not None or reference is None:
            raise ValueError("margin_weight builds the weight map from a reference: give reference, not a map")
        from ..model.patterns import film_error_weights
        error_weight_map = film_error_weights(reference, margin_weight)
    film_mask = None
    if roughness_weight:
        if reference is None:
            raise ValueError("roughness_weight weighs the film's roughness: give the reference (its film mask)")
        film_mask = np.asarray(reference.film_mask, dtype=bool)
    limits = (calibration or PulseCalibration()).input_limits_um
    return ConstrainedDesign(weights=weights, label=label or f"constrained SILC-MPC N={weights.horizon}",
                             input_limits_um=limits, upper_bound_um=upper_bound_um, solver_options=solver_options,
                             error_weight_map=error_weight_map, roughness_weight=float(roughness_weight),
                             film_mask=film_mask)


class ClippedSilcMpcLaw:
    """Baseline: the unconstrained receding-horizon law with its output clipped to the same bounds.

    ``f_{l+1} = Π_box(L_f F_l + L_e E_l + L_Δe ΔE_l + L_r R)``: the first map of
    the unconstrained plan, projected elementwise. With the scalar bounds of
    the calibration it is what :class:`~silc_ros.loop.controller.LayerController`
    does to ``silc_mpc`` anyway (pulse-width saturation); with a keep-out map
    it also zeroes the keep-out pixels, so comparisons on keep-out patterns
    give both laws the same hard restrictions.
    """

    name = "silc_mpc_clipped"

    def __init__(self, law, input_limits_um: tuple[float, float] | None = None,
                 upper_bound_um: np.ndarray | None = None) -> None:
        self.law = law
        self.input_filter = law.input_filter
        self.input_limits_um = input_limits_um
        self.upper_bound_um = upper_bound_um
        self.parameters = {**law.parameters, "clipped_to_bounds": True,
                           "upper_bound_map": upper_bound_um is not None}
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None

    def with_error_units(self, error_unit_nm: float) -> "ClippedSilcMpcLaw":
        return ClippedSilcMpcLaw(self.law.with_error_units(error_unit_nm), self.input_limits_um, self.upper_bound_um)

    def next_input(self, grid: SpectralGrid, *spectra: np.ndarray) -> np.ndarray:
        if self._bounds is None:
            self._bounds = input_bounds_um(grid.shape, self.input_limits_um, self.upper_bound_um)
        return np.clip(self.law.next_input(grid, *spectra), *self._bounds)


@dataclass(frozen=True, eq=False)
class ClippedDesign(ControllerDesign):
    """``silc_mpc`` whose output is clipped to per-pixel bounds (the baseline of the comparisons)."""

    algorithm: str = "silc_mpc"
    weights: MpcWeights = None
    label: str = ""
    input_limits_um: tuple[float, float] | None = None
    upper_bound_um: np.ndarray | None = None

    def build_normalised_law(self, transfer: np.ndarray) -> ClippedSilcMpcLaw:
        return ClippedSilcMpcLaw(super().build_normalised_law(transfer), self.input_limits_um, self.upper_bound_um)

    def as_dict(self) -> dict:
        return {**super().as_dict(), "clipped_to_bounds": True, "upper_bound_map": self.upper_bound_um is not None}
