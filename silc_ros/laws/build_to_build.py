"""Build-to-build learning on top of any layer-to-layer law: two-dimensional SILC.

A print campaign prints the same part (same reference ``g_d``, same number of
layers ``L``) in builds ``k = 1, 2, ...`` on fresh substrates. Within a build the
layer-to-layer law (HO-SILC, SILC-MPC, constrained SILC-MPC; Afkhami et al. eq. 6b)
runs unchanged; across builds this module learns, for every layer ``l``, a
feed-forward input correction ``u_l`` (µm) that is added to the law's proposal
*before* the bounds are applied::

    f^k_l = Π_box( law(F^k_{l-1}, E^k_{l-1}, ΔE^k_{l-1}, R) + u^k_l )          (B1)

(layer 1: the pre-print input instead of the law). ``Π_box`` is the law's own
per-pixel box (printer limits, 0 in keep-out regions), so a bounded law keeps
its bounds and the correction never makes an input infeasible. Equations
(B1)-(B8) are derived with numbers in ``docs/build_to_build.md``.

Model (nominal ``h0`` with the layer-to-layer law in the loop). At every spatial
frequency, on the nominal LTI plant ``H0`` and without active bounds, a
correction sequence ``U = (U_1..U_L)`` changes the printed heights of the build
by ``G U`` where ``G`` is the lower-triangular Toeplitz (in the layer index)
closed-loop response of the law's filters ``(L_f, L_e, L_Δe)``::

    δF_1 = U_1,   δG_l = δG_{l-1} + H0 δF_l,
    δF_{l+1} = (L_f - L_Δe H0) δF_l - L_e δG_l + U_{l+1}                      (B2)

(the law sees ``δE_l = -δG_l`` and ``δΔE_l = -H0 δF_l``). Each build's measured
total errors ``e^k = g_d - s^k`` are then ``e^k = d - G U_eff^k + n^k``: a
repeatable error ``d`` (what the build prints without corrections: edge
spreading, the repetitive kernel error, the pre-print deficit), the effect of
the part of the correction that was really applied, and non-repeatable noise
``n^k`` (per-layer kernel noise, substrate, scan; drawn afresh every build).

Cost over the build index (norm-optimal in the build domain). The correction
of build ``k+1`` minimises the predicted errors of that build plus an input
penalty, with ``d`` estimated from every previous build by weighted least squares::

    d̂_k = argmin_d Σ_{j<=k} w_{k,j} ‖e^j + G U_eff^j - d‖²_Q                   (B3)
    U^{k+1} = argmin_U ‖d̂_k - G U‖²_Q + s_b ‖U‖²  = K d̂_k,
    K = (G^H Q G + s_b I)^{-1} G^H Q                                          (B4)

with ``Q = diag(q_1..q_L)`` over the layers (errors in µm, like the laws).
Recursively, with ``obs^k = e^k + G U_eff^k``::

    d̂_k = d̂_{k-1} + γ_k (obs^k - d̂_{k-1}),      U^{k+1} = U^k + K γ_k (obs^k - d̂_{k-1})     (B5)

``γ_k = 1/k`` (equal weights: the mean over builds, so the estimate of ``d``
converges and the non-repeatable part averages out instead of being chased)
or a constant ``γ`` (exponential forgetting). ``U_eff = Π_box(p + u) - Π_box(p)``
(``p`` the law's proposal) is the part of the correction the bounds let through
(B6): a correction pushing an input against a bound is not credited, so the
estimate does not wind up at clipped pixels.

Memory is independent of the number of builds: ``d̂`` and the next build's
correction spectra (``L`` half spectra each), the current build's corrections
and applied-correction spectra, and two counters (:meth:`BuildToBuildLearner.state`).
Every step happens between layers: O(L) products per frequency and one
inverse FFT per layer (:mod:`benchmarks.bench_b2b`).

The convergence of (B5) on an LTI plant is analysed in
:mod:`silc_ros.analysis.build_to_build`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.calibration import PulseCalibration
from ..model.kernels import SpectralGrid
from .constrained_mpc import ClippedSilcMpcLaw, ConstrainedSilcMpcLaw, input_bounds_um
from .protocols import StatefulLaw
from .spectral_law import SpectralLaw

#: Errors enter the build-domain cost in µm (as the laws' costs do): nm / 1000.
COST_UNIT_NM = 1000.0


@dataclass(frozen=True, kw_only=True)
class BuildToBuildOptions:
    """Weights of the build-domain cost (B3)-(B5).

    Attributes
    ----------
    input_weight : float
        ``s_b > 0`` of (B4), dimensionless (errors and inputs in µm): larger = smaller, more
        robust corrections.
    layer_weights : tuple of float, optional
        ``q_1..q_L >= 0`` of ``Q`` (default all 1: the mean square total error over the build).
    gain : float, optional
        Constant estimator gain ``γ > 0`` of (B5) (exponential forgetting; ``γ = 1`` uses only
        the last build). ``None`` (default): ``γ_k = 1/k``, the mean over all builds.
    """

    input_weight: float = 0.01
    layer_weights: tuple[float, ...] | None = None
    gain: float | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.input_weight) and self.input_weight > 0):
            raise ValueError(f"build-to-build input weight must be > 0, got {self.input_weight!r}")
        if self.layer_weights is not None:
            weights = tuple(float(v) for v in self.layer_weights)
            if not weights or not all(np.isfinite(v) and v >= 0 for v in weights) or not any(weights):
                raise ValueError("build-to-build layer weights must be >= 0, finite, not all zero")
            object.__setattr__(self, "layer_weights", weights)
        if self.gain is not None and not (np.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"build-to-build gain must be > 0 (or None for 1/k), got {self.gain!r}")

    def gain_at(self, builds_done: int) -> float:
        """``γ_k`` for the ``k = builds_done + 1``-th recorded build."""
        return 1.0 / (builds_done + 1) if self.gain is None else float(self.gain)

    def layer_weight_vector(self, layers: int) -> np.ndarray:
        if self.layer_weights is None:
            return np.ones(layers)
        if len(self.layer_weights) != layers:
            raise ValueError(f"{len(self.layer_weights)} build-to-build layer weights for {layers} layers")
        return np.asarray(self.layer_weights)

    def as_dict(self) -> dict:
        return {"input_weight": self.input_weight, "layer_weights": self.layer_weights,
                "gain": "1/k" if self.gain is None else self.gain}


def law_filters(law) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(L_f, L_e, L_Δe, L_r)`` of a law for nm errors: its linear part where no bound is active.

    Linear laws are their filters; the clipped law is its inner law; the
    constrained SILC-MPC equals the unconstrained law when no bound is active
    (first map of its unconstrained plan gains).
    """
    if isinstance(law, ClippedSilcMpcLaw):
        law = law.law
    if isinstance(law, SpectralLaw):
        return law.input_filter, law.total_error_filter, law.layer_error_filter, law.reference_filter
    if isinstance(law, ConstrainedSilcMpcLaw):
        scale = 1.0 / law.error_unit_nm
        g_f, g_e, g_d, g_r = (gain[0] for gain in law._gains)
        return g_f, scale * g_e, scale * g_d, scale * g_r
    raise TypeError(f"no linear filters known for law {type(law).__name__}")


def law_bounds(law, shape: tuple[int, int], calibration: PulseCalibration) -> tuple[np.ndarray, np.ndarray]:
    """The per-pixel box ``Π_box`` of (B1): the law's own bounds, else the printer's limits."""
    if isinstance(law, ConstrainedSilcMpcLaw):
        return law.bounds(SpectralGrid(shape))
    if isinstance(law, ClippedSilcMpcLaw):
        return input_bounds_um(shape, law.input_limits_um or calibration.input_limits_um, law.upper_bound_um)
    return input_bounds_um(shape, calibration.input_limits_um)


def closed_loop_response(plant: np.ndarray, filters, layers: int) -> np.ndarray:
    """Impulse response (B2): height (nm) after layers ``1..L`` per µm of correction at layer 1.

    Parameters
    ----------
    plant : ndarray
        Transfer (nm/µm, half spectrum) the loop is closed on: the nominal ``H0`` for the learner's
        model, the true plant for the analysis.
    filters : tuple
        ``(L_f, L_e, L_Δe, L_r)`` for nm errors (:func:`law_filters`).
    layers : int
        ``L``.

    Returns
    -------
    ndarray, shape ``(L,) + plant.shape``
        ``p_j``: the closed-loop response ``j`` layers after the correction; ``G_{l,j} = p_{l-j}``.
    """
    h = np.asarray(plant)
    l_f, l_e, l_d, _ = filters
    out = np.empty((layers,) + h.shape, dtype=complex)
    delta_input = np.ones(h.shape, dtype=complex)
    height = h * delta_input
    out[0] = height
    carry = l_f - l_d * h
    for j in range(1, layers):
        delta_input = carry * delta_input - l_e * height
        height = height + h * delta_input
        out[j] = height
    return out


def toeplitz_lower(response: np.ndarray) -> np.ndarray:
    """``G`` of (B2) per frequency from ``p``: shape ``spectrum + (L, L)``, ``G[..., l, j] = p_{l-j}``."""
    layers = response.shape[0]
    lifted = np.zeros(response.shape[1:] + (layers, layers), dtype=complex)
    for lag in range(layers):
        index = np.arange(lag, layers)
        lifted[..., index, index - lag] = response[lag][..., None]
    return lifted


def learning_matrix(lifted_um: np.ndarray, options: BuildToBuildOptions) -> np.ndarray:
    """``K = (G^H Q G + s_b I)^{-1} G^H Q`` of (B4) per frequency (``G`` in µm per µm)."""
    layers = lifted_um.shape[-1]
    q = options.layer_weight_vector(layers)
    adjoint = np.conj(np.swapaxes(lifted_um, -1, -2)) * q
    normal = adjoint @ lifted_um + options.input_weight * np.eye(layers)
    return np.linalg.solve(normal, adjoint)


class BuildToBuildLearner:
    """The build-to-build memory and update (B3)-(B6) for one part, reference and law.

    Parameters
    ----------
    law : UpdateLaw
        The layer-to-layer law (nm errors) the corrections ride on; its linear part gives ``G``.
    transfer : ndarray
        Nominal ``H0`` (nm/µm) on the half spectrum.
    shape : (int, int)
        Grid.
    layers : int
        Layers of every build ``L``.
    options : BuildToBuildOptions
        Weights of the build-domain cost.

    Notes
    -----
    Per build: :meth:`begin_build` returns nothing and freezes the corrections
    of this build; :meth:`correction` gives ``u_l``; :meth:`record` takes the
    applied correction of layer ``l`` and the total-error spectrum measured
    after it; after layer ``L`` the build is closed and the next build's
    corrections are ready. :meth:`state` / :meth:`restore` checkpoint it at any
    layer (plain arrays, independent of the number of builds).
    """

    def __init__(self, law, transfer: np.ndarray, shape: tuple[int, int], layers: int,
                 options: BuildToBuildOptions | None = None) -> None:
        if layers < 1:
            raise ValueError("a build needs at least one layer")
        self.options = options or BuildToBuildOptions()
        self.layers = int(layers)
        self.grid = SpectralGrid(tuple(shape))
        transfer = np.asarray(transfer)
        expected = (shape[0], shape[1] // 2 + 1)
        if transfer.shape != expected:
            raise ValueError(f"transfer {transfer.shape} does not match the grid {tuple(shape)}")
        self.response_um = closed_loop_response(transfer, law_filters(law), self.layers) / COST_UNIT_NM
        gain = learning_matrix(toeplitz_lower(self.response_um), self.options)
        self._gain_by_column = np.ascontiguousarray(np.moveaxis(gain, (-2, -1), (0, 1)))   # (L_i, L_j, M, Nh)
        spectra = (self.layers,) + expected
        self.builds_done = 0
        self.layer = 0
        self.estimate = np.zeros(spectra, dtype=complex)        # d̂ (µm), (B3)
        self.next_correction = np.zeros(spectra, dtype=complex)  # U^{k+1} = K d̂ (µm)
        self.correction_spectra = np.zeros(spectra, dtype=complex)  # U^k of the build in progress
        self.applied_spectra = np.zeros(spectra, dtype=complex)     # U_eff^k of the build in progress
        self.pending = np.zeros(tuple(shape))                       # U_eff of the layer printed next (µm)

    @property
    def shape(self) -> tuple[int, int]:
        return self.grid.shape

    def begin_build(self) -> None:
        """Start a build: its corrections are the ones learned from the builds done so far."""
        self.correction_spectra = self.next_correction.copy()
        self.applied_spectra[:] = 0
        self.layer = 0

    def correction(self, layer: int) -> np.ndarray:
        """``u_layer`` (µm map) of the build in progress."""
        if not 1 <= layer <= self.layers:
            raise ValueError(f"layer {layer} outside 1..{self.layers}")
        if self.builds_done == 0:
            return np.zeros(self.shape)
        return self.grid.inverse(self.correction_spectra[layer - 1])

    def corrected_input(self, layer: int, proposal_um: np.ndarray, bounds: tuple[np.ndarray, np.ndarray]
                        ) -> np.ndarray:
        """(B1): ``Π_box(p + u_l)`` for the next layer; keeps (B6) ``Π_box(p + u_l) - Π_box(p)`` for :meth:`record`."""
        lower, upper = bounds
        if layer != self.layer + 1:
            raise ValueError(f"build-to-build input of layer {layer}, expected layer {self.layer + 1}")
        proposal_um = np.asarray(proposal_um, dtype=float)
        applied = np.clip(proposal_um + self.correction(layer), lower, upper)
        self.pending = applied - np.clip(proposal_um, lower, upper)
        return applied

    def record(self, layer: int, total_error_spectrum_nm: np.ndarray) -> None:
        """Take the total-error spectrum (nm) measured after layer ``layer`` (B5).

        Updates ``d̂_l`` and the next build's corrections in place; closes the build after layer ``L``.
        """
        if layer != self.layer + 1:
            raise ValueError(f"build-to-build record of layer {layer}, expected layer {self.layer + 1}")
        index = layer - 1
        self.applied_spectra[index] = self.grid.forward(self.pending)
        # obs_l = e_l + Σ_{j<=l} p_{l-j} U_eff_j  (the error without the applied corrections)
        lags = self.response_um[index::-1]
        observed = np.asarray(total_error_spectrum_nm) / COST_UNIT_NM + np.einsum(
            "jmn,jmn->mn", lags, self.applied_spectra[:layer])
        step = self.options.gain_at(self.builds_done) * (observed - self.estimate[index])
        self.estimate[index] += step
        self.next_correction += self._gain_by_column[:, index] * step
        self.layer = layer
        if layer == self.layers:
            self.builds_done += 1

    # -- durable state ---------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """Plain arrays for a checkpoint (the same size after 1 or 1000 builds)."""
        return {"b2b_builds_done": np.asarray(self.builds_done), "b2b_layer": np.asarray(self.layer),
                "b2b_estimate": self.estimate.copy(), "b2b_next_correction": self.next_correction.copy(),
                "b2b_correction": self.correction_spectra.copy(), "b2b_applied": self.applied_spectra.copy(),
                "b2b_pending": self.pending.copy()}

    def restore(self, state: dict) -> None:
        """Continue from :meth:`state` (bit for bit)."""
        arrays = {k: np.asarray(state[k]) for k in ("b2b_estimate", "b2b_next_correction", "b2b_correction",
                                                    "b2b_applied")}
        for name, value in arrays.items():
            if value.shape != self.estimate.shape:
                raise ValueError(f"build-to-build state {name} has shape {value.shape}, expected {self.estimate.shape}")
        self.builds_done = int(state["b2b_builds_done"])
        self.layer = int(state["b2b_layer"])
        self.estimate = arrays["b2b_estimate"].astype(complex)
        self.next_correction = arrays["b2b_next_correction"].astype(complex)
        self.correction_spectra = arrays["b2b_correction"].astype(complex)
        self.applied_spectra = arrays["b2b_applied"].astype(complex)
        pending = np.asarray(state["b2b_pending"], dtype=float)
        if pending.shape != self.shape:
            raise ValueError(f"build-to-build state b2b_pending has shape {pending.shape}, expected {self.shape}")
        self.pending = pending.copy()

    @property
    def memory_bytes(self) -> int:
        """Bytes of the state (independent of the number of builds)."""
        return sum(v.nbytes for v in self.state().values())


class InnerLawDelegate:
    """The inner law's state and diagnostics (constrained SILC-MPC) for the controller and checkpoints.

    A wrapper with an inner ``law`` attribute gets :class:`~silc_ros.laws.protocols.StatefulLaw`'s
    members from it (``None`` diagnostics for a linear inner law).
    """

    law: object

    @property
    def last_iterations(self) -> int | None:
        return self.law.last_iterations if isinstance(self.law, StatefulLaw) else None

    @property
    def last_residual(self) -> float | None:
        return self.law.last_residual if isinstance(self.law, StatefulLaw) else None

    def reset(self) -> None:
        if isinstance(self.law, StatefulLaw):
            self.law.reset()

    def warm_start_state(self) -> dict | None:
        return self.law.warm_start_state() if isinstance(self.law, StatefulLaw) else None

    def restore_warm_start(self, state: dict | None) -> None:
        if isinstance(self.law, StatefulLaw):
            self.law.restore_warm_start(state)


class CorrectedLaw(InnerLawDelegate):
    """A layer-to-layer law with the build-to-build correction added before its bounds (B1).

    Implements the :class:`~silc_ros.laws.protocols.UpdateLaw` interface the
    controller calls. Each call (after layer ``l``'s scan) records layer ``l``
    in the learner from the total-error spectrum the controller passes, then
    returns ``Π_box(law(...) + u_{l+1})``; after layer ``L`` it returns the
    law's proposal (the controller's last map is never printed). Solver
    diagnostics and warm start are the inner law's.
    """

    def __init__(self, law, learner: BuildToBuildLearner, bounds: tuple[np.ndarray, np.ndarray]) -> None:
        self.law = law
        self.learner = learner
        self.bounds = bounds
        self.name = f"{law.name}+b2b"
        self.input_filter = law.input_filter
        self.parameters = {**law.parameters, "build_to_build": learner.options.as_dict()}

    def with_error_units(self, error_unit_nm: float) -> "CorrectedLaw":
        raise TypeError("build the inner law for nm errors first (design.build_law), then wrap it")

    def first_input(self, preprint_um: np.ndarray) -> np.ndarray:
        """Begin a build: layer 1's input ``Π_box(f_pre + u_1)`` (µm); the inner law starts afresh."""
        self.learner.begin_build()
        self.reset()
        return self.learner.corrected_input(1, preprint_um, self.bounds)

    def next_input(self, grid, input_spectrum, total_error_spectrum, layer_error_spectrum, reference_spectrum):
        layer = self.learner.layer + 1
        self.learner.record(layer, total_error_spectrum)
        proposal = self.law.next_input(grid, input_spectrum, total_error_spectrum, layer_error_spectrum,
                                       reference_spectrum)
        if layer >= self.learner.layers:
            return proposal
        return self.learner.corrected_input(layer + 1, proposal, self.bounds)
