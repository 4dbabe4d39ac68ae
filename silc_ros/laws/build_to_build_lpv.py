"""Build-to-build learning with a model that sees the edge: the nominal LPV kernels of the recorded scans.

Equations (L1)-(L11) are derived with numbers in ``docs/build_to_build.md``; this is
the default learner of a campaign (:class:`~silc_ros.loop.campaign.CampaignLaw`).
The ``h0`` learner of :mod:`silc_ros.laws.build_to_build` (B1-B8) stays available.

Structure (two-dimensional ILC). From build 2 on, the input of layer ``l`` is a
learned feed-forward plus the within-build law acting on the *deviation* from the
trajectory the feed-forward is expected to produce::

    f_l = Π_box( v_l + w_l ),    v_l = φ_l ⊙ F,    φ_l = Δg_d(l) / g_d(L)         (L1)

``F`` (µm, one map) is the build's total feed-forward input; ``φ_l`` spreads it over
the layers as the reference grows (``1/L`` for a constant increment; pixels whose
final target is 0 also get ``1/L``). ``w_l`` is (L7). Build 1 is the layer-to-layer
law alone, exactly as a lone job.

Model (what the learner knows: nominal ``h0``, the spreading ``κ`` and ``ρ`` as
identified, the scans). Layer ``l`` deposits through the per-droplet kernels
``H_l = h(s_{l-1})`` of eq. (1) at the *recorded* topography (the scan), nominal
``h0``, no noise or repetitive error. A constant-in-shape feed-forward ``v_l = φ_l F``
gives the final height::

    g_L(F) ≈ s̄_0 + r̂ + (1 + θ̂) H̃ F,      H̃ = Σ_l φ_l H_l                          (L2)

with ``r̂`` and ``θ̂`` the repeatable part of what the model does not explain,
estimated from every recorded build ``k`` (``a^k = Σ_l H_l f^k_l`` the model's
deposit of the applied inputs, ``s_0`` the substrate scan, ``γ_k = 1/k``)::

    r^k = s^k_L - s^k_0 - a^k,   θ^k = ⟨r^k, a^k⟩ / ⟨a^k, a^k⟩                         (L3)
    θ̂ ← θ̂ + γ_k (θ^k - θ̂),      r̂ ← r̂ + γ_k ((r^k - θ^k a^k) - r̂)

(a gain the scans identify, as the pre-prints do, and the rest). ``s̄_0`` is the
substrate's mean plane: a fresh substrate every build is not repeatable.

Cost over the build index: the next build's final total error with the film-roughness
term of eq. (R1) and an input penalty (µm, as the laws' costs)::

    F^{k+1} = argmin_{0 <= F <= F_max}  ½‖e(F)‖² + ½ λ ‖C_film e(F)‖² + ½ μ ‖F - F^k‖²,
    e(F) = g_d(L) - g_L(F)                                                             (L4)

solved by projected Nesterov gradient (FISTA) with the frozen operator ``A = (1+θ̂)H̃``
and its adjoint (L5); ``F_max = upper / max_l φ_l`` keeps every ``v_l`` in the box.
The predicted final ``ĝ_L = g_L(F^{k+1})`` and the expected trajectory
``ĝ_l = s̄_0 + Φ_l (ĝ_L - s̄_0)``, ``Φ_l = g_d(l)/g_d(L)`` (L6), define the deviation
the within-build law acts on, through its linear part ``(L_f, L_e, L_Δe)``, on the
pixels where the feed-forward is inside its box::

    w_{l+1} = M_{l+1} ⊙ IFFT( L_f FFT(f_l - Π_box v_l) + L_e FFT(ĝ_l - s_l)
                              + L_Δe FFT((ĝ_l - ĝ_{l-1}) - (s_l - s_{l-1})) )          (L7)

``M_{l+1} = 1`` where ``lower < v_{l+1} < upper`` (a bound the cost chose stays
chosen). The stopping residual of (L5) is the natural residual (L8) of
``docs/build_to_build.md``.

Only the repeatable part can be learned, and the printer is translation-invariant in
distribution (periodic BCCB grid, stationary substrate and noise, the same repetitive
kernel error at every pixel). So the repeatable part of ``F`` and ``ĝ_L`` is invariant
under every grid translation ``T`` that leaves the part unchanged (``φ``, ``g_d(L)``,
the film and the bounds), and the learner keeps only that part::

    F^{k+1} ← mean_T T F^{k+1},   ĝ_L ← mean_T T ĝ_L                                 (L9)

A flat film is invariant under every translation: it learns its mean only. A staircase
is invariant along its steps; a pad, a ring or a keep-out under none (unchanged).

The step from build to build keeps only the frequencies a robust monotonic-convergence
certificate allows (:mod:`silc_ros.laws.build_to_build_certificate`, eq. C1-C6, in the
spirit of Altın et al.'s interval criterion through the DFT)::

    F^{k+1} = Π_[0, F_max]( F^k + IFFT( β(ω) FFT(F_opt - F^k) ) ),   β(ω) ∈ {0, 1}        (L10)

and the translation-invariant part of ``r̂`` (a flat film: its mean, mostly a non-repeatable
offset) is shrunk where it is not significant over the builds (L11, positive-part James–Stein).

Work per layer (right after the layer's scan): one kernel map ``H_l``, one
convolution for ``a``, the running sum ``H̃``, and (L7) (three forward FFTs, one
inverse). After the last layer of a build: (L3), the iterations of (L5), (L10) and (L11).
Memory is independent of the number of builds (:meth:`LpvBuildToBuildLearner.state`).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..model.kernels import SpectralGrid, kernel_offsets
from ..model.plant import EjetPrinter, PrinterConfig
from ..model.references import Reference
from .build_to_build import COST_UNIT_NM, InnerLawDelegate, law_filters
from .build_to_build_certificate import GainCertificate, KernelInterval, certify_gain

#: Where the model's kernels come from: every layer's scan, or the build's final scan.
KERNEL_SOURCES = ("layers", "final")
#: The step from build to build: the certified per-frequency gain (C5, default), or the gain 1 at every
#: frequency (what (C4) rejects: the learner before the certificate, bit for bit).
STEPS = ("certified", "unity")


@dataclass(frozen=True, kw_only=True)
class LpvBuildToBuildOptions:
    """Weights and solver settings of (L3)-(L5).

    Attributes
    ----------
    roughness_weight : float
        ``λ >= 0`` of (L4), dimensionless: weight of ``n_film`` × the squared film roughness against
        the squared total error (eq. R1's term). Larger = smoother film, more total error.
    input_weight : float
        ``μ > 0`` of (L4) (errors and inputs in µm): damping of the step from ``F^k``.
    gain : float, optional
        Constant estimator gain ``γ`` of (L3) in ``(0, 1]``; ``None`` (default) is ``γ_k = 1/k``,
        the mean over builds (the non-repeatable part averages out).
    iterations : int
        Iterations of (L5) after each build (warm-started from ``F^k``).
    kernels : str
        Where (L2) takes the kernels: ``"layers"`` (default), ``H_l = h(s_{l-1})`` of every layer's
        scan (one kernel map per layer); ``"final"``, ``H_l = h(s_L)`` for every layer, the kernels of
        the build's final scan (one kernel map per build, as (S2) of ``benchmarks/edge_tradeoff.py``).
    symmetric : bool
        (L9): average the next feed-forward and predicted final over the grid translations that
        leave the part (reference, film, bounds) unchanged (default ``True``; a flat film learns
        its mean only). ``False`` keeps every pixel as (L5) left it.
    step : str
        The build-to-build step (L10): ``"certified"`` (default), ``F^{k+1} = F^k + β ⊛ (F_opt - F^k)``
        with ``F_opt`` the minimiser (L5) and ``β(ω) ∈ {0, 1}`` the gain the certificate (C4)-(C5)
        chooses (a frequency it cannot certify keeps the last build's feed-forward); ``"unity"``,
        ``β = 1`` at every frequency (``F^{k+1} = F_opt``, what the certificate rejects).
    repetitive_bound : float
        ``ε_rep`` of (C2): bound of the repetitive kernel error ``δ h0``, a gain error (0.1 = 10 %).
    tap_bound : float
        ``ε_tap`` of (C2): bound of a repetitive error of each tap on its own, relative to that tap
        (Altın et al.'s interval kernel; default 0).
    spreading_nm : float
        ``D`` of (C2) (nm): how far the neighbour height differences of the next build may move
        from the recorded scans the model's LPV kernels use (``ε_spread = e^{2κD} - 1``).
    layer_sigmas : float
        Scale of the per-layer variation in (C4): its variance ``noise_variance`` (relative to each
        tap, as identified), averaged over the build, enters as ``(a σ_b)²`` (1 = as identified).
    margin : float
        ``m`` of (C5): a frequency is learned only where its certified factor is ``<= 1 - m``.
    shrink : bool
        (L11): shrink the translation-invariant part of the residual (a flat film: its mean) where it
        is not significant over the builds so far (default ``True``; parts with no invariant axis are
        unchanged).
    """

    roughness_weight: float = 11.0
    input_weight: float = 1e-3
    gain: float | None = None
    iterations: int = 40
    kernels: str = "layers"
    symmetric: bool = True
    step: str = "certified"
    repetitive_bound: float = 0.1
    tap_bound: float = 0.0
    spreading_nm: float = 5.0
    layer_sigmas: float = 1.0
    margin: float = 0.1
    shrink: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.roughness_weight) and self.roughness_weight >= 0):
            raise ValueError(f"build-to-build roughness weight must be >= 0, got {self.roughness_weight!r}")
        if not (np.isfinite(self.input_weight) and self.input_weight > 0):
            raise ValueError(f"build-to-build input weight must be > 0, got {self.input_weight!r}")
        if self.gain is not None and not (np.isfinite(self.gain) and 0 < self.gain <= 1):
            raise ValueError(f"build-to-build gain of the LPV learner must be in (0, 1] (or None for 1/k), "
                             f"got {self.gain!r}")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, (int, np.integer)) \
                or self.iterations < 1:
            raise ValueError(f"build-to-build solver iterations must be an integer >= 1, got {self.iterations!r}")
        if self.kernels not in KERNEL_SOURCES:
            raise ValueError(f"build-to-build kernels must be one of {', '.join(KERNEL_SOURCES)}, got {self.kernels!r}")
        if not isinstance(self.symmetric, (bool, np.bool_)):
            raise ValueError(f"build-to-build symmetric must be True or False, got {self.symmetric!r}")
        if self.step not in STEPS:
            raise ValueError(f"build-to-build step must be one of {', '.join(STEPS)}, got {self.step!r}")
        for name in ("repetitive_bound", "tap_bound", "spreading_nm", "layer_sigmas"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"build-to-build {name.replace('_', ' ')} must be >= 0, got {value!r}")
        if not isinstance(self.shrink, (bool, np.bool_)):
            raise ValueError(f"build-to-build shrink must be True or False, got {self.shrink!r}")
        if not (np.isfinite(self.margin) and 0 <= self.margin < 1):
            raise ValueError(f"build-to-build certificate margin must be in [0, 1), got {self.margin!r}")

    model = "lpv"

    def gain_at(self, builds_done: int) -> float:
        """``γ_k`` for the ``k = builds_done + 1``-th recorded build."""
        return 1.0 / (builds_done + 1) if self.gain is None else float(self.gain)

    def as_dict(self) -> dict:
        return {"model": self.model, "roughness_weight": self.roughness_weight, "input_weight": self.input_weight,
                "gain": "1/k" if self.gain is None else self.gain, "iterations": int(self.iterations),
                "kernels": self.kernels, "symmetric": bool(self.symmetric), "step": self.step,
                "repetitive_bound": self.repetitive_bound, "tap_bound": self.tap_bound,
                "spreading_nm": self.spreading_nm, "layer_sigmas": self.layer_sigmas, "margin": self.margin,
                "shrink": bool(self.shrink)}

    def kernel_interval(self, config: PrinterConfig, share: np.ndarray) -> KernelInterval:
        """(C2) for a printer's identified ``κ`` and noise variance and the layer shares ``φ_l``."""
        layer_sigma = np.sqrt(config.noise_variance * float(np.max(np.sum(np.asarray(share) ** 2, axis=0))))
        return KernelInterval(repetitive=float(self.repetitive_bound), taps=float(self.tap_bound),
                              spreading=float(np.expm1(2.0 * config.spreading_per_nm * self.spreading_nm)),
                              layer=float(self.layer_sigmas * layer_sigma))


class DropletKernels:
    """The nominal LPV deposition of eq. (1): per-droplet kernels ``h(g)`` and their linear operator.

    The kernels come from the printer model's own formula (:meth:`EjetPrinter.lpv_kernels`) on a
    printer with the nominal ``h0``, the identified ``κ`` and ``ρ``, and nothing else (no noise,
    repetitive error or kernel offset).
    """

    def __init__(self, config: PrinterConfig) -> None:
        nominal = PrinterConfig(rows=config.rows, cols=config.cols, kernel=config.kernel,
                                spreading_per_nm=config.spreading_per_nm,
                                spreading_saturation_nm=config.spreading_saturation_nm,
                                noise_variance=0.0, repetitive_error=0.0, substrate_roughness_nm=0.0,
                                scan_noise_nm=0.0, calibration=config.calibration)
        self._printer = EjetPrinter(nominal)
        self.offsets = kernel_offsets(np.asarray(config.kernel))
        self.reach = max(max(abs(a), abs(b)) for a, b in self.offsets)

    def at(self, topography_nm: np.ndarray) -> np.ndarray:
        """``h(g)`` (nm per µm), shape ``(K, M, N)``: tap ``k`` of the droplet at each pixel."""
        return self._printer.lpv_kernels(np.asarray(topography_nm, dtype=float))

    def forward(self, kernels: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``Σ_(m,n) h^(m,n)(· - (m,n)) x(m,n)``: the heights of inputs ``x`` printed through ``kernels``.

        Accumulated on a wrap-padded grid and folded back (periodic), as the printer's ``np.roll`` sum.
        """
        rows, cols = x.shape
        reach = self.reach
        padded = np.zeros((rows + 2 * reach, cols + 2 * reach))
        product = np.empty(x.shape)
        for (a, b), tap in zip(self.offsets, kernels):
            np.multiply(tap, x, out=product)
            padded[reach + a:reach + a + rows, reach + b:reach + b + cols] += product
        padded[rows:rows + reach] += padded[:reach]
        padded[reach:2 * reach] += padded[rows + reach:]
        padded[:, cols:cols + reach] += padded[:, :reach]
        padded[:, reach:2 * reach] += padded[:, cols + reach:]
        return padded[reach:reach + rows, reach:reach + cols].copy()

    def adjoint(self, kernels: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The adjoint of :meth:`forward`: ``Σ_k h_k(m, n) y(m + a_k, n + b_k)``."""
        rows, cols = y.shape
        reach = self.reach
        padded = np.pad(y, reach, mode="wrap")
        out = np.zeros(y.shape)
        for (a, b), tap in zip(self.offsets, kernels):
            out += tap * padded[reach + a:reach + a + rows, reach + b:reach + b + cols]
        return out


@dataclass(frozen=True)
class FeedForwardSolution:
    """Result of (L5): the total feed-forward ``F`` (µm), the cost (L4) and the natural residual (L8)."""

    total_input_um: np.ndarray
    cost: float
    residual: float
    iterations: int


def solve_feed_forward(model: DropletKernels, operator_kernels: np.ndarray, base_um: np.ndarray,
                       target_um: np.ndarray, film: np.ndarray, start_um: np.ndarray, upper_um: np.ndarray,
                       options: LpvBuildToBuildOptions, iterations: int | None = None) -> FeedForwardSolution:
    """(L4) by projected FISTA (L5), warm-started at ``start_um`` (also the anchor ``F^k`` of ``μ``).

    Parameters
    ----------
    model : DropletKernels
        The operator's implementation.
    operator_kernels : ndarray
        ``A = (1 + θ̂) H̃`` in µm per µm, shape ``(K, M, N)``.
    base_um, target_um : ndarray
        ``s̄_0 + r̂`` and ``g_d(L)`` (µm): ``e(F) = target - base - A F``.
    film : ndarray of bool
        The film of ``C_film``.
    start_um, upper_um : ndarray
        ``F^k`` and ``F_max`` (µm); the lower bound is 0.
    options : LpvBuildToBuildOptions
        ``λ``, ``μ`` and the iterations.
    iterations : int, optional
        Override ``options.iterations`` (tests run to convergence).
    """
    lam, mu = options.roughness_weight, options.input_weight
    film = np.asarray(film, dtype=bool)
    rhs = target_um - base_um

    def weigh(r):                                   # Q r = r + λ C_film r  (eq. R1)
        out = r.copy()
        out[film] += lam * (r[film] - r[film].mean())
        return out

    def gradient(f):
        residual = rhs - model.forward(operator_kernels, f)
        return -model.adjoint(operator_kernels, weigh(residual)) + mu * (f - start_um), residual

    ones = np.ones(rhs.shape)
    lipschitz = (1 + lam) * model.forward(operator_kernels, ones).max() \
        * model.adjoint(operator_kernels, ones).max() + mu        # ‖A‖₂² ≤ ‖A‖₁‖A‖_∞ (A ≥ 0), Q ⪯ (1+λ)I
    lower = np.zeros(rhs.shape)
    upper = np.maximum(upper_um, lower)
    f = np.clip(start_um, lower, upper)
    y, step_t = f.copy(), 1.0
    count = options.iterations if iterations is None else int(iterations)
    for _ in range(count):
        grad, _ = gradient(y)
        f_next = np.clip(y - grad / lipschitz, lower, upper)
        if np.sum((y - f_next) * (f_next - f)) > 0:      # adaptive restart (gradient scheme)
            step_t = 1.0
        t_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * step_t * step_t))
        y = f_next + ((step_t - 1.0) / t_next) * (f_next - f)
        f, step_t = f_next, t_next
    grad, residual = gradient(f)
    weighted = weigh(residual)
    cost = 0.5 * float(np.sum(residual * weighted)) + 0.5 * mu * float(np.sum((f - start_um) ** 2))
    natural = np.linalg.norm(f - np.clip(f - grad / lipschitz, lower, upper)) / max(np.linalg.norm(f), 1e-300)
    return FeedForwardSolution(f, cost, float(natural), count)


@functools.lru_cache(maxsize=8)
def cached_certificate(kernel_bytes: bytes, kernel_shape: tuple[int, int], shape: tuple[int, int],
                       interval: KernelInterval, roughness_weight: float, input_weight: float,
                       margin: float) -> GainCertificate:
    """:func:`~silc_ros.laws.build_to_build_certificate.certify_gain`, once per process for the same inputs."""
    kernel = np.frombuffer(kernel_bytes, dtype=float).reshape(kernel_shape)
    return certify_gain(kernel, shape, interval, roughness_weight, input_weight, margin)


def invariant_axes(*maps: np.ndarray) -> tuple[int, ...]:
    """The grid axes along which every one of ``maps`` (``(..., M, N)``) is invariant under a one-pixel shift.

    Invariance under the periodic shift by one pixel along an axis is invariance under every shift
    along it (they generate that translation group of the periodic grid).
    """
    return tuple(axis for axis in (-2, -1)
                 if all(np.array_equal(np.roll(m, 1, axis=axis), m) for m in maps))


def symmetrize(x: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """(L9): the mean of ``x`` over the translations along ``axes`` (the Reynolds average of that group)."""
    if not axes:
        return x
    return np.broadcast_to(x.mean(axis=axes, keepdims=True), x.shape).copy()


def _layer_shares(reference: Reference, layers: int) -> tuple[np.ndarray, np.ndarray]:
    """``φ_l`` and ``Φ_l = Σ_{j<=l} φ_j`` of (L1), (L6), shape ``(L, M, N)``."""
    final = np.asarray(reference.total_nm(layers), dtype=float)
    grows = final > 0
    share = np.stack([np.where(grows, np.asarray(reference.increment_at(layer), float) / np.where(grows, final, 1.0),
                               1.0 / layers) for layer in range(1, layers + 1)])
    return share, np.cumsum(share, axis=0)


class LpvBuildToBuildLearner:
    """The build-to-build memory and update (L1)-(L8) for one part, reference and law.

    Parameters
    ----------
    law : UpdateLaw
        The layer-to-layer law (nm errors): build 1 runs it alone; later builds use its linear part (L7).
    config : PrinterConfig
        Grid, nominal ``h0``, ``κ``, ``ρ`` (the model's only knowledge of the printer).
    reference : Reference
        The part.
    layers : int
        ``L``.
    bounds : (ndarray, ndarray)
        ``Π_box`` (µm): the law's own per-pixel box.
    options : LpvBuildToBuildOptions
        Weights of (L4).

    Notes
    -----
    :meth:`begin_build` then, after each layer's scan, :meth:`next_input`; after layer ``L``
    the build is closed and the next build's feed-forward is solved. :meth:`state` /
    :meth:`restore` checkpoint it at any layer (plain arrays, independent of the number of builds).
    """

    def __init__(self, law, config: PrinterConfig, reference: Reference, layers: int,
                 bounds: tuple[np.ndarray, np.ndarray], options: LpvBuildToBuildOptions | None = None) -> None:
        if layers < 1:
            raise ValueError("a build needs at least one layer")
        if reference.shape != config.shape:
            raise ValueError(f"reference {reference.shape} does not match the grid {config.shape}")
        self.options = options or LpvBuildToBuildOptions()
        self.law = law
        self.filters = law_filters(law)
        self.layers = int(layers)
        self.reference = reference
        self.grid = SpectralGrid(config.shape)
        self.model = DropletKernels(config)
        self.lower, self.upper = (np.asarray(b, dtype=float) for b in bounds)
        self.share, self.cumulative_share = _layer_shares(reference, self.layers)
        self.total_upper_um = np.where(self.upper > 0, self.upper / self.share.max(axis=0), 0.0)
        self.target_um = np.asarray(reference.total_nm(self.layers), dtype=float) / COST_UNIT_NM
        self.film = np.asarray(reference.film_mask, dtype=bool)
        self.symmetric_axes = invariant_axes(self.share, self.target_um, self.film, self.lower, self.upper) \
            if self.options.symmetric else ()
        self._certificate_inputs = (np.asarray(config.kernel, dtype=float), config.shape,
                                    self.options.kernel_interval(config, self.share))
        self._certificate: GainCertificate | None = None      # computed at the first close (a restart
        #                                                         publishes its next map without waiting for it)
        shape = config.shape
        taps = len(self.model.offsets)
        self.builds_done = 0
        self.layer = 0
        self.learning = False                        # the build in progress uses a learned feed-forward
        self.feed_forward = np.zeros(shape)          # F of the build in progress (µm)
        self.predicted_final = np.zeros(shape)       # ĝ_L of the build in progress (nm)
        self.next_feed_forward = np.zeros(shape)     # F^{k+1}
        self.next_predicted_final = np.zeros(shape)
        self.residual = np.zeros(shape)              # r̂ (nm), (L3)
        self.residual_square = np.zeros(shape)       # mean over builds of (T r^k)², T the (L9) average (L11)
        self.gain_correction = 0.0                   # θ̂
        self.substrate = np.zeros(shape)             # s_0 of the build in progress (nm)
        self.previous_scan = np.zeros(shape)         # s_{l-1}
        self.model_deposit = np.zeros(shape)         # a = Σ H_l f_l (nm)
        self.applied_total = np.zeros(shape)         # Σ f_l (µm)
        self.combined_kernels = np.zeros((taps,) + shape)   # H̃ = Σ φ_l H_l (nm per µm)
        self.last_solution: FeedForwardSolution | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.grid.shape

    @property
    def certificate(self) -> GainCertificate:
        """(C4)-(C5) for this learner's interval (C2): computed when first needed (the first build's close in
        this process) and cached per process for the same inputs."""
        if self._certificate is None:
            kernel, shape, interval = self._certificate_inputs
            self._certificate = cached_certificate(kernel.tobytes(), kernel.shape, shape, interval,
                                                   self.options.roughness_weight, self.options.input_weight,
                                                   self.options.margin)
        return self._certificate

    @property
    def step_gain(self) -> np.ndarray:
        """``β(ω)`` of (L10) on the half spectrum: the certificate's (C5), or 1 everywhere for ``step="unity"``."""
        if self.options.step == "certified":
            return self.certificate.gain
        return np.ones((self.shape[0], self.shape[1] // 2 + 1))

    # -- the build ----------------------------------------------------------------------------------
    def begin_build(self) -> None:
        """Start a build with what the builds so far taught."""
        self.layer = 0
        self.learning = self.builds_done > 0
        self.feed_forward = self.next_feed_forward.copy()
        self.predicted_final = self.next_predicted_final.copy()
        self.model_deposit[:] = 0
        self.applied_total[:] = 0
        self.combined_kernels[:] = 0

    def feed_forward_input(self, layer: int) -> np.ndarray:
        """``v_layer = φ_layer F`` (µm) of the build in progress (L1)."""
        return self.share[layer - 1] * self.feed_forward

    def first_input(self, preprint_um: np.ndarray) -> np.ndarray:
        """Layer 1's input: the pre-print (build 1), else ``Π_box(v_1)``."""
        self.begin_build()
        first = np.asarray(preprint_um, dtype=float) if not self.learning else self.feed_forward_input(1)
        return np.clip(first, self.lower, self.upper)

    def expected_height(self, layer: int) -> np.ndarray:
        """``ĝ_layer`` (nm) of (L6); ``layer = 0`` is the substrate's mean plane."""
        base = float(self.substrate.mean())
        if layer == 0:
            return np.full(self.shape, base)
        return base + self.cumulative_share[layer - 1] * (self.predicted_final - base)

    def next_input(self, grid, input_spectrum, total_error_spectrum, layer_error_spectrum, reference_spectrum):
        """Record layer ``l`` (its scan is in the spectra) and return ``f_{l+1}`` (µm), (L1) and (L7)."""
        layer = self.layer + 1
        if layer > self.layers:
            raise ValueError(f"build-to-build input after layer {self.layers} of a {self.layers}-layer build")
        scan = np.asarray(self.reference.total_nm(layer), float) - grid.inverse(total_error_spectrum)
        applied = grid.inverse(input_spectrum)
        if layer == 1:     # s_0 = s_1 - Δg_d(1) + Δe_1
            self.substrate = scan - np.asarray(self.reference.increment_at(1), float) \
                + grid.inverse(layer_error_spectrum)
            self.previous_scan = self.substrate
        if self.options.kernels == "layers":
            kernels = self.model.at(self.previous_scan)                # H_l = h(s_{l-1})
            self.model_deposit += self.model.forward(kernels, applied)
            kernels *= self.share[layer - 1]
            self.combined_kernels += kernels
        self.applied_total += applied
        if layer == self.layers:
            proposal = self.feed_forward_input(layer) if self.learning else self.law.next_input(
                grid, input_spectrum, total_error_spectrum, layer_error_spectrum, reference_spectrum)
            self._close_build(scan)
            return np.clip(proposal, self.lower, self.upper)
        if not self.learning:
            proposal = self.law.next_input(grid, input_spectrum, total_error_spectrum, layer_error_spectrum,
                                           reference_spectrum)
        else:
            proposal = self._deviation_input(grid, layer, scan, applied)
        self.previous_scan = scan
        self.layer = layer
        return np.clip(proposal, self.lower, self.upper)

    def _deviation_input(self, grid, layer: int, scan: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """``v_{l+1} + w_{l+1}`` of (L1) and (L7)."""
        expected, expected_before = self.expected_height(layer), self.expected_height(layer - 1)
        planned = np.clip(self.feed_forward_input(layer), self.lower, self.upper)
        stack = grid.forward(np.stack([applied - planned, expected - scan,
                                       (expected - expected_before) - (scan - self.previous_scan)]))
        l_f, l_e, l_d, _ = self.filters
        correction = grid.inverse(l_f * stack[0] + l_e * stack[1] + l_d * stack[2])
        ahead = self.feed_forward_input(layer + 1)
        free = (ahead > self.lower) & (ahead < self.upper)
        return ahead + np.where(free, correction, 0.0)

    def _close_build(self, final_scan: np.ndarray) -> None:
        """(L3) and (L5) after the last layer: the next build's feed-forward and predicted final."""
        gain = self.options.gain_at(self.builds_done)
        if self.options.kernels == "final":                            # H_l = h(s_L): H̃ = h(s_L), Σ φ_l = 1
            self.combined_kernels = self.model.at(final_scan)
            self.model_deposit = self.model.forward(self.combined_kernels, self.applied_total)
        deposit = self.model_deposit
        unexplained = final_scan - self.substrate - deposit
        theta = float(np.sum(unexplained * deposit) / max(float(np.sum(deposit * deposit)), 1e-300))
        self.gain_correction += gain * (theta - self.gain_correction)
        last = unexplained - theta * deposit
        self.residual += gain * (last - self.residual)
        if self.symmetric_axes:
            self.residual_square += gain * (symmetrize(last, self.symmetric_axes) ** 2 - self.residual_square)
        residual = self.shrunk_residual()
        start = self.feed_forward if self.learning else self.applied_total
        operator = (1.0 + self.gain_correction) * self.combined_kernels / COST_UNIT_NM
        base = residual / COST_UNIT_NM               # s̄_0 = 0: heights are above the substrate's mean plane
        solution = solve_feed_forward(self.model, operator, base, self.target_um, self.film, start,
                                      self.total_upper_um, self.options)
        total = solution.total_input_um
        if self.options.step == "certified":         # (L10): only the certified frequencies move
            step = self.grid.inverse(self.step_gain * self.grid.forward(total - start))
            total = np.clip(start + step, 0.0, np.maximum(self.total_upper_um, 0.0))
        self.last_solution = solution
        predicted = residual + COST_UNIT_NM * self.model.forward(operator, total)
        self.next_feed_forward = symmetrize(total, self.symmetric_axes)      # (L9)
        self.next_predicted_final = symmetrize(predicted, self.symmetric_axes)
        self.layer = self.layers
        self.builds_done += 1

    def shrunk_residual(self) -> np.ndarray:
        """(L11): ``r̂`` with its translation-invariant part shrunk where it is not significant.

        With ``T`` the (L9) average and ``k`` the builds recorded, the invariant part ``m = T r̂`` (the mean
        of the ``T r^j``) has the standard error ``se² = (mean (T r^j)² - m²) / (k - 1)``, and it is kept
        by the positive-part James–Stein factor ``max(0, 1 - se²/m²)`` (0 with one build: nothing is
        significant yet). A part with no invariant axis (a pad, a ring) is unchanged; a flat film's is its
        mean, mostly the non-repeatable mean offset of each build. Only for ``γ_k = 1/k`` (the mean).
        """
        if not self.symmetric_axes or not self.options.shrink or self.options.gain is not None:
            return self.residual
        builds = self.builds_done + 1
        invariant = symmetrize(self.residual, self.symmetric_axes)
        if builds < 2:
            return self.residual - invariant
        se2 = np.maximum(self.residual_square - invariant ** 2, 0.0) / (builds - 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            keep = np.where(invariant ** 2 > 0, np.clip(1.0 - se2 / invariant ** 2, 0.0, 1.0), 0.0)
        return self.residual - invariant + keep * invariant

    # -- durable state ------------------------------------------------------------------------------
    _ARRAYS = ("feed_forward", "predicted_final", "next_feed_forward", "next_predicted_final", "residual",
               "residual_square",
               "substrate", "previous_scan", "model_deposit", "applied_total", "combined_kernels")

    def state(self) -> dict[str, np.ndarray]:
        """Plain arrays for a checkpoint (the same size after 1 or 1000 builds)."""
        out = {f"b2b_{name}": getattr(self, name).copy() for name in self._ARRAYS}
        out.update(b2b_builds_done=np.asarray(self.builds_done), b2b_layer=np.asarray(self.layer),
                   b2b_learning=np.asarray(self.learning), b2b_gain_correction=np.asarray(self.gain_correction))
        return out

    def restore(self, state: dict) -> None:
        """Continue from :meth:`state` (bit for bit)."""
        arrays = {}
        for name in self._ARRAYS:
            value = np.asarray(state[f"b2b_{name}"], dtype=float)
            if value.shape != getattr(self, name).shape:
                raise ValueError(f"build-to-build state b2b_{name} has shape {value.shape}, "
                                 f"expected {getattr(self, name).shape}")
            arrays[name] = value.copy()
        for name, value in arrays.items():
            setattr(self, name, value)
        self.builds_done = int(state["b2b_builds_done"])
        self.layer = int(state["b2b_layer"])
        self.learning = bool(state["b2b_learning"])
        self.gain_correction = float(state["b2b_gain_correction"])

    @property
    def memory_bytes(self) -> int:
        """Bytes of the state (independent of the number of builds)."""
        return sum(v.nbytes for v in self.state().values())


class FeedForwardLaw(InnerLawDelegate):
    """The :class:`~silc_ros.laws.protocols.UpdateLaw` a campaign's controller calls: (L1) and (L7).

    Build 1 is the layer-to-layer law alone; from build 2 on the learned feed-forward
    with the law's linear part on the deviation. Solver diagnostics and warm start
    are the inner law's (it runs in build 1).
    """

    def __init__(self, learner: LpvBuildToBuildLearner) -> None:
        self.learner = learner
        self.law = learner.law
        self.name = f"{self.law.name}+b2b-lpv"
        self.input_filter = self.law.input_filter
        self.parameters = {**self.law.parameters, "build_to_build": learner.options.as_dict()}

    def with_error_units(self, error_unit_nm: float) -> "FeedForwardLaw":
        raise TypeError("build the inner law for nm errors first (design.build_law), then wrap it")

    def first_input(self, preprint_um: np.ndarray) -> np.ndarray:
        """Begin a build: layer 1's input (µm); the inner law starts afresh."""
        self.reset()
        return self.learner.first_input(preprint_um)

    def next_input(self, grid, input_spectrum, total_error_spectrum, layer_error_spectrum, reference_spectrum):
        return self.learner.next_input(grid, input_spectrum, total_error_spectrum, layer_error_spectrum,
                                       reference_spectrum)
