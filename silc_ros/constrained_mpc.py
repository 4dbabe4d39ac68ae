"""Input-constrained receding-horizon SILC-MPC (bounded, nonnegative pulse widths).

Seed A's conclusion names non-negativity constraints on the input as future
work; seed B Sec. III-D lists why additive manufacturing is a constrained
problem (material is only added, ``f ≥ 0``; the actuator saturates). The
unconstrained laws clip their output (seed B eq. 8), which is optimal only
while nothing clips. Here the bounds are part of the SILC-MPC problem:

    minimise  J(f_{l+1}, ..., f_{l+N})          (cost (8), see :mod:`silc_ros.silc_mpc`)
    subject to  lower ≤ f_{l+j} ≤ upper  elementwise, j = 1..N,

with ``lower = max(f_min, 0)`` and ``upper = f_max`` (µm) from the printer's
pulse-width limits (:attr:`PulseCalibration.input_limits_um`), optionally a
per-pixel ``upper`` map that is 0 in keep-out regions (``lower`` is lowered
to ``upper`` where ``upper < f_min``, so a keep-out pixel is fixed at 0).

The quadratic, posed via the unconstrained plan
------------------------------------------------
Cost (8) is quadratic in the horizon ``f = [f_1..f_N]`` with the BCCB Hessian
``X`` of eq. (9); its unconstrained minimiser is ``P = -X^{-1}(Z u_ILC + Y)``,
which :func:`silc_ros.silc_mpc.silc_mpc_plan` computes per frequency. Up to a
constant (and the factor 2 of the printed cost),

    J(f) = ½ (f - P)ᵀ X (f - P),     ∇J(f) = X (f - P),                   (C1)

and per spatial frequency ``(u, v)`` the lifted ``X`` is the ``N x N`` real
symmetric ``X(u, v)`` of :func:`~silc_ros.silc_mpc.horizon_matrices`. ``P`` is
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

Units: the weights act on errors in the design unit of
:meth:`silc_ros.presets.ControllerDesign.build_law` (today µm, the plant
entering as ``H0 / 1000``): the law is built on the scaled transfer and
:meth:`ConstrainedSilcMpcLaw.with_error_units` divides the error and
reference spectra by that unit before the plan, exactly like
:meth:`SpectralLaw.with_error_units` does with the filters. Inputs and bounds
are in µm.

Bounds as parameters: ``ControllerDesign("silc_mpc_constrained", weights)``
uses ``PulseCalibration()``'s limits (0 to 2 µm for 0 to 4000 µs).
:func:`constrained_design` (a :class:`ConstrainedDesign`) takes another
calibration, a per-pixel upper-bound map (keep-out) and ADMM settings, and
goes through :func:`silc_ros.simulator.simulate` like any design.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from .calibration import PulseCalibration
from .kernels import SpectralGrid
from .presets import ControllerDesign
from .silc_mpc import MpcWeights, horizon_matrices, silc_mpc_plan

ALGORITHM = "silc_mpc_constrained"
DEFAULT_TOLERANCE = 1e-4
DEFAULT_MAX_ITERATIONS = 200
DEFAULT_RELAXATION = 1.8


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


class HorizonBoxSolver:
    """ADMM solver of ``min ½ (f - P)ᵀ X (f - P)`` s.t. ``lower ≤ f ≤ upper`` (eq. A1-A3, K1).

    Parameters
    ----------
    hessians : ndarray
        Per-frequency ``X(u, v)``, shape ``half_spectrum + (N, N)`` (from
        :func:`~silc_ros.silc_mpc.horizon_matrices`).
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
        if not (0.0 < relaxation < 2.0):
            raise ValueError(f"ADMM relaxation must lie in (0, 2), got {relaxation}")
        if not (tolerance > 0) or max_iterations < 1:
            raise ValueError("tolerance must be positive and max_iterations at least 1")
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
        # entries [i][k] as half-spectrum maps, for the batched N x N products
        self._hessian = np.ascontiguousarray(np.moveaxis(hessians, (-2, -1), (0, 1))).astype(complex)
        # ρ (X + ρI)^{-1}, complex so that the products with spectra need no casts
        self._scaled_inverse = np.ascontiguousarray(
            np.moveaxis(self.penalty * np.linalg.inv(hessians + self.penalty * eye), (-2, -1), (0, 1))).astype(complex)

    @staticmethod
    def _multiply(matrices: np.ndarray, spectra: np.ndarray) -> np.ndarray:
        """``out[i] = Σ_k matrices[i, k] * spectra[k]`` at every frequency."""
        out = np.empty(spectra.shape, dtype=complex)
        term = np.empty(spectra.shape[1:], dtype=complex)
        for i in range(matrices.shape[0]):
            np.multiply(matrices[i, 0], spectra[0], out=out[i])
            for k in range(1, matrices.shape[1]):
                out[i] += np.multiply(matrices[i, k], spectra[k], out=term)
        return out

    def gradient(self, horizon_um: np.ndarray, plan_spectrum: np.ndarray) -> np.ndarray:
        """``∇J(f) = X (f - P)`` (C1) as spatial maps, shape ``(N, M, N_cols)``."""
        spectra = self.grid.forward(horizon_um) - plan_spectrum
        return self.grid.inverse(self._multiply(self._hessian, spectra))

    def kkt_residual(self, horizon_um: np.ndarray, plan_spectrum: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray) -> float:
        """Relative natural residual (K1) of a feasible horizon."""
        step = horizon_um - self.gradient(horizon_um, plan_spectrum) / self.lipschitz
        gap = horizon_um - np.clip(step, lower, upper)
        return float(_norm(gap) / max(_norm(horizon_um), 1e-12 * np.sqrt(gap.size)))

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
        # (A1) as F = B + ρ(X + ρI)^{-1} FFT(z - u) with B = P - ρ(X + ρI)^{-1} P fixed for this layer
        base = plan_spectrum - self._multiply(self._scaled_inverse, plan_spectrum)
        residual = np.inf
        iterations = 0
        for iterations in range(1, self.max_iterations + 1):
            target = z - u
            f = self.grid.inverse(base + self._multiply(self._scaled_inverse, self.grid.forward(target)))
            relaxed = z + alpha * (f - z)
            z = np.clip(relaxed + u, lower, upper)
            u += relaxed - z
            # screen (K2): ∇J(f) = ρ(z - u - f) by the optimality of (A1), used in place of ∇J(z)
            gradient = rho * (target - f)
            screen = _norm(z - np.clip(z - gradient / self.lipschitz, lower, upper))
            if screen <= tol * max(_norm(z), floor):
                residual = self.kkt_residual(z, plan_spectrum, lower, upper)
                if residual <= tol:
                    break
        else:
            residual = self.kkt_residual(z, plan_spectrum, lower, upper)
        return HorizonSolution(z, u, iterations, residual, residual <= tol)


class ConstrainedSilcMpcLaw:
    """Receding-horizon SILC-MPC with input bounds, warm-started layer to layer.

    Implements the :class:`~silc_ros.spectral_law.SpectralLaw` interface that
    :class:`~silc_ros.controller.LayerController` calls,
    ``next_input(grid, F_l, E_l, ΔE_l, R) -> f_{l+1}``, and exposes
    ``input_filter`` (the unconstrained ``L_f``, for the controller's shape
    check), ``name``, ``parameters``, ``last_iterations`` and
    ``last_residual`` (diagnostics of the last update), and
    ``iteration_history`` / ``residual_history`` (one entry per update).

    Parameters
    ----------
    transfer : ndarray
        Nominal ``H0(u, v)`` on the half spectrum, as the weights see it
        (scaled to the design unit when built through :mod:`silc_ros.presets`).
    weights : MpcWeights
        ``q, s, r, P_N`` of seed A eq. (8).
    input_limits_um : (float, float), optional
        ``(f_min, f_max)``; default from ``PulseCalibration()``.
    upper_bound_um : ndarray, optional
        Per-pixel upper bound (0 in keep-out regions).
    tolerance, max_iterations, penalty, relaxation :
        ADMM settings, see :class:`HorizonBoxSolver`.
    warm_start : bool
        Start each layer from the shifted previous horizon and dual.
    """

    name = ALGORITHM

    def __init__(self, transfer: np.ndarray, weights: MpcWeights,
                 input_limits_um: tuple[float, float] | None = None, upper_bound_um: np.ndarray | None = None,
                 tolerance: float = DEFAULT_TOLERANCE, max_iterations: int = DEFAULT_MAX_ITERATIONS,
                 penalty: float | None = None, relaxation: float = DEFAULT_RELAXATION,
                 warm_start: bool = True) -> None:
        transfer = np.asarray(transfer)
        self.weights = weights
        self.input_limits_um = tuple(float(v) for v in (
            PulseCalibration().input_limits_um if input_limits_um is None else input_limits_um))
        self.upper_bound_um = None if upper_bound_um is None else np.asarray(upper_bound_um, dtype=float)
        self.warm_start = bool(warm_start)
        self.error_unit_nm = 1.0
        unit, zero = np.ones_like(transfer, dtype=complex), np.zeros_like(transfer, dtype=complex)
        # plan gains G_f, G_e, G_Δe, G_r: the unconstrained plan of unit spectra (linear in the data)
        self._gains = tuple(silc_mpc_plan(transfer, weights, *(unit if k == j else zero for k in range(4)))
                            for j in range(4))
        self.input_filter = self._gains[0][0]
        self._hessians = horizon_matrices(np.abs(transfer) ** 2, weights)
        self._solver_settings = {"penalty": penalty, "relaxation": relaxation, "tolerance": tolerance,
                                 "max_iterations": max_iterations}
        HorizonBoxSolver(self._hessians, SpectralGrid((1, 1)), **self._solver_settings)  # validate settings early
        self._solver: HorizonBoxSolver | None = None
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None
        self.reset()

    @property
    def parameters(self) -> dict:
        return {**self.weights.as_dict(), "input_limits_um": list(self.input_limits_um),
                "upper_bound_map": self.upper_bound_um is not None, "error_unit_nm": self.error_unit_nm,
                "warm_start": self.warm_start,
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
        return self._solver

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
        """Constrained horizon for this layer's data (updates the warm start and diagnostics)."""
        solver = self.solver(grid)
        lower, upper = self._bounds
        plan = self.unconstrained_plan(input_spectrum, total_error_spectrum, layer_error_spectrum,
                                       reference_spectrum)
        start = dual = None
        if self.warm_start and self._previous is not None:
            start = np.concatenate([self._previous.horizon_um[1:], self._previous.horizon_um[-1:]])
            dual = np.concatenate([self._previous.dual[1:], self._previous.dual[-1:]])
        solution = solver.solve(plan, lower, upper, start, dual)
        self._previous = solution
        self.last_iterations, self.last_residual = solution.iterations, solution.residual
        self.iteration_history.append(solution.iterations)
        self.residual_history.append(solution.residual)
        return solution

    def next_input(self, grid: SpectralGrid, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
                   layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> np.ndarray:
        """``f_{l+1}`` (µm): the first map of the constrained horizon (receding horizon)."""
        return self.plan(grid, input_spectrum, total_error_spectrum, layer_error_spectrum,
                         reference_spectrum).horizon_um[0].copy()


def constrained_silc_mpc_law(transfer: np.ndarray, weights: MpcWeights, **options) -> ConstrainedSilcMpcLaw:
    """Constrained SILC-MPC law on ``transfer`` as given; ``options`` go to :class:`ConstrainedSilcMpcLaw`."""
    return ConstrainedSilcMpcLaw(transfer, weights, **options)


@dataclass(frozen=True, eq=False)
class ConstrainedDesign(ControllerDesign):
    """``silc_mpc_constrained`` design with explicit bounds and solver settings.

    ``ControllerDesign("silc_mpc_constrained", weights)`` uses the defaults
    (bounds of ``PulseCalibration()``); this subclass carries the printer's
    limits, a per-pixel upper-bound map (keep-out regions) and ADMM settings
    through :func:`~silc_ros.simulator.simulate` and ``build_law``.
    """

    algorithm: str = ALGORITHM
    weights: MpcWeights = None
    label: str = ""
    input_limits_um: tuple[float, float] | None = None
    upper_bound_um: np.ndarray | None = None
    solver_options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algorithm != ALGORITHM or not isinstance(self.weights, MpcWeights):
            raise ValueError(f"ConstrainedDesign is the {ALGORITHM!r} algorithm with MpcWeights")
        super().__post_init__()

    def build_normalised_law(self, transfer: np.ndarray) -> ConstrainedSilcMpcLaw:
        return ConstrainedSilcMpcLaw(transfer, self.weights, input_limits_um=self.input_limits_um,
                                     upper_bound_um=self.upper_bound_um, **self.solver_options)

    def as_dict(self) -> dict:
        return {**super().as_dict(), "input_limits_um": self.input_limits_um,
                "upper_bound_map": self.upper_bound_um is not None, **self.solver_options}


def constrained_design(weights: MpcWeights, calibration: PulseCalibration | None = None,
                       upper_bound_um: np.ndarray | None = None, label: str = "", **solver_options
                       ) -> ConstrainedDesign:
    """Design whose bounds come from ``calibration`` (default ``PulseCalibration()``) and an optional map."""
    limits = (calibration or PulseCalibration()).input_limits_um
    return ConstrainedDesign(weights=weights, label=label or f"constrained SILC-MPC N={weights.horizon}",
                             input_limits_um=limits, upper_bound_um=upper_bound_um, solver_options=solver_options)


class ClippedSilcMpcLaw:
    """Baseline: the unconstrained receding-horizon law with its output clipped to the same bounds.

    ``f_{l+1} = Π_box(L_f F_l + L_e E_l + L_Δe ΔE_l + L_r R)``: the first map of
    the unconstrained plan, projected elementwise. With the scalar bounds of
    the calibration it is what :class:`~silc_ros.controller.LayerController`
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
