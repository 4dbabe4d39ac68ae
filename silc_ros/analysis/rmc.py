"""Robust monotonic convergence (RMC) of first-order SILC on an interval plant, Altın et al. Sec. III-VI.

Interval plant (Altın et al. Sec. III-A). Every droplet's kernel lies, tap by tap,
in spatially invariant bounds ``h̲(a, b) ≤ h(a, b) ≤ h̄(a, b)`` (nm of height
per µm of input ``f``); lifted, ``H̲ ≼ H ≼ H̄`` with ``H̲, H̄`` BCCB. The design
plant is the centre ``H_o = (H̲ + H̄)/2`` and the uncertainty the radius
``H_r = (H̄ - H̲)/2``. Altın et al. Sec. VII-A takes ``h̲, h̄ = h0 ∓ aσ`` with one
per-tap standard deviation ``σ`` and ``a = 1, 2, 3``.

Uncertainty size (Prop. 3): ``r_int = ‖H_r‖₁ = ‖H_r‖₂ = ‖H_r‖∞`` = the l1 norm
of the tap radii ``Σ (h̄ - h̲)/2``.

For BCCB ``L_f, L_e`` (first-order law ``F_{j+1} = L_f F_j + L_e E_j``, eq. 4),
everything reduces to the DFT (Altın et al. Sec. II-C, property 2: the induced
2-norm of a BCCB matrix is the max modulus of its DFT):

- ``T_o = L_f - L_e H_o``; nominal monotonic convergence iff ``‖T_o‖∞ < 1``;
- stability-radius estimate (eq. 11) ``r_max = (1 - ‖T_o‖∞) / ‖L_e‖∞``;
- Theorem 1: RMC for every ``H ∈ H^I`` (spatially and iteration varying)
  if ``r_int ≤ r_max``, with rate ``γ ≤ ‖T_o‖∞ + r_int ‖L_e‖∞``;
- Sec. V: steady-state variation measure ``φ = (r_max - r_int)⁻¹``;
- Sec. VI: sensitivity ``S = (1 - L_f)/(1 - T_o)``, precompensator (VI-C)
  ``K_o = L_e H_o / (1 - T_o)``;
- eq. (10): the Lyapunov equation ``T_o* P T_o - P = -I`` is solved by
  ``P(u, v) = 1 / (1 - |T_o(u, v)|²)``.

Units and normalisation. The functions here take the filters exactly as the
controller applies them (:meth:`~silc_ros.laws.presets.ControllerDesign.build_law`:
``L_e`` in µm of input per nm of error) and the plant in nm/µm, so ``T_o``,
``S``, ``K_o``, ``P`` and ``γ`` are dimensionless and ``r_int``, ``r_max`` are
in nm/µm, whatever unit the design costs are posed in. The verdict is the same
in any consistent normalisation. Tables also give them relative to the DC gain
``H_o(0, 0)`` (the height a flat film of ``f = 1 µm`` gets).

Spectra are stored on the ``rfft2`` half spectrum. Real kernels and filters
that are real rational functions of ``H`` and ``H*`` are Hermitian, so the max
over the half spectrum equals the max over the full one; means over the full
spectrum use :func:`half_spectrum_weights`.

Beyond Altın et al., :func:`bccb_stability_radius` gives the exact radius for
*spatially invariant* (BCCB) complex perturbations, ``min (1 - |T_o|)/|L_e|``
(frequency by frequency), which shows how much of eq. (11)'s conservatism comes
from taking the two maxima at different frequencies, and
:func:`iid_interval_mean_square_gain` gives the mean-square gain of the
simulator's interval noise (independent uniform taps per droplet and iteration).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..laws.presets import COST_UNIT_NM, ControllerDesign, no_silc_design
from ..model.kernels import kernel_transfer, validate_kernel

#: Default per-tap standard deviation σ of the identified kernel, nm per µm of input.
#: For the default 5x5 kernel (taps sum to 150 nm/µm, peak 45.5 nm/µm) this is 2.2 % of the
#: peak tap; r_int = 25·aσ = 25, 50, 75 nm/µm (1/6, 1/3, 1/2 of the DC gain) for a = 1, 2, 3,
#: and, as in Altın et al. Fig. 3d, the lower bound h0 - aσ is negative only on the kernel's outer
#: ring (taps below 1.3 nm/µm), the 3x3 core stays positive up to 3σ.
DEFAULT_TAP_SIGMA_NM_PER_UM = 1.0

#: The bound levels a of Altın et al. Sec. VII-A (68.2 %, 95.4 %, 99.6 % of identified responses).
SIGMA_LEVELS = (1, 2, 3)


def half_spectrum_weights(shape: tuple[int, int]) -> np.ndarray:
    """Multiplicity of each ``rfft2`` bin in the full ``M x N`` spectrum (1 or 2).

    ``Σ_half w X = Σ_full X`` for Hermitian spectra; ``w.sum() == M N``.
    """
    rows, cols = shape
    weights = np.full((rows, cols // 2 + 1), 2.0)
    weights[:, 0] = 1.0
    if cols % 2 == 0:
        weights[:, -1] = 1.0
    return weights


def spectral_norm_of_map(spectrum: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """l2 norm of the real map(s) whose half spectra are given (Parseval), over the last two axes."""
    weights = half_spectrum_weights(shape)
    return np.sqrt(np.sum(weights * np.abs(spectrum) ** 2, axis=(-2, -1)) / (shape[0] * shape[1]))


# -- the interval plant ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class IntervalKernel:
    """Spatially invariant tap bounds ``h̲ ≤ h ≤ h̄`` of the droplet kernel (nm/µm), Altın et al. Sec. III-A.

    Attributes
    ----------
    lower, upper : ndarray
        ``h̲`` and ``h̄``, odd 2-D shape, ``lower ≤ upper`` elementwise. The lower
        bound may be negative (Altın et al. Fig. 3d, 3σ): the bounds are a statistical
        statement, the printer itself never deposits negative material.
    label : str
        Where the bounds come from, e.g. ``"h0 ± 2σ, σ = 1 nm/µm"``.
    """

    lower: np.ndarray
    upper: np.ndarray
    label: str = ""

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=float)
        upper = np.asarray(self.upper, dtype=float)
        if lower.shape != upper.shape or lower.ndim != 2 or lower.shape[0] % 2 == 0 or lower.shape[1] % 2 == 0:
            raise ValueError(f"bounds must be two 2-D arrays of one odd shape, got {lower.shape} and {upper.shape}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ValueError("bounds must be finite")
        if np.any(lower > upper):
            raise ValueError("lower bound exceeds upper bound at some tap")
        if (lower + upper).sum() <= 0:
            raise ValueError("the centre kernel must have a positive DC gain")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @classmethod
    def from_sigma(cls, kernel: np.ndarray, sigma: float = DEFAULT_TAP_SIGMA_NM_PER_UM, level: float = 1.0
                   ) -> "IntervalKernel":
        """``h̲, h̄ = h0 ∓ aσ`` on every tap (Altın et al. Sec. VII-A), ``a = level``."""
        kernel = validate_kernel(kernel, "nominal kernel h0")
        if not (np.isfinite(sigma) and sigma >= 0 and np.isfinite(level) and level >= 0):
            raise ValueError(f"sigma and level must be finite and nonnegative, got {sigma!r}, {level!r}")
        half = level * sigma
        return cls(kernel - half, kernel + half, f"h0 ± {level:g}σ, σ = {sigma:g} nm/µm")

    @classmethod
    def from_file(cls, path: str | Path) -> "IntervalKernel":
        """Read bounds from ``.json`` (``{"lower": [[...]], "upper": [[...]]}``) or ``.npz`` (``lower``, ``upper``)."""
        path = Path(path)
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as data:
                lower, upper = data["lower"], data["upper"]
        else:
            data = json.loads(path.read_text())
            lower, upper = data["lower"], data["upper"]
        return cls(np.asarray(lower, dtype=float), np.asarray(upper, dtype=float), f"bounds from {path.name}")

    @property
    def centre(self) -> np.ndarray:
        """``h_o = (h̲ + h̄)/2``, the nominal kernel the law is designed on."""
        return 0.5 * (self.lower + self.upper)

    @property
    def radius(self) -> np.ndarray:
        """``h_r = (h̄ - h̲)/2`` (nonnegative)."""
        return 0.5 * (self.upper - self.lower)

    @property
    def r_int(self) -> float:
        """``r_int = ‖H_r‖₁ = Σ h_r`` in nm/µm (Altın et al. Prop. 3)."""
        return float(self.radius.sum())

    @property
    def dc_gain(self) -> float:
        """``H_o(0, 0) = Σ h_o`` in nm/µm."""
        return float(self.centre.sum())

    def vertex(self, signs: np.ndarray) -> np.ndarray:
        """Spatially invariant vertex kernel ``h_o + signs ∘ h_r`` (``signs`` in {-1, +1}, kernel shape)."""
        signs = np.asarray(signs, dtype=float)
        if signs.shape != self.lower.shape or not np.all(np.abs(signs) == 1):
            raise ValueError("signs must be ±1 with the kernel's shape")
        return self.centre + signs * self.radius

    def as_dict(self) -> dict:
        return {"label": self.label, "lower_nm_per_um": self.lower.tolist(), "upper_nm_per_um": self.upper.tolist(),
                "r_int_nm_per_um": self.r_int, "dc_gain_nm_per_um": self.dc_gain}


def radius_matrix_norms(radius: np.ndarray, shape: tuple[int, int]) -> dict[str, float]:
    """Induced 1-, 2- and ∞-norms of the BCCB radius matrix ``H_r`` on an ``M x N`` grid (Prop. 3).

    Computed without lifting: every column and row of a BCCB matrix holds the
    taps once, so ``‖H_r‖₁ = ‖H_r‖∞ = Σ |h_r|``; ``‖H_r‖₂ = max |H_r(u, v)|``
    (Altın et al. Sec. II-C, property 2). For ``h_r ≥ 0`` all three equal ``r_int``.
    """
    radius = np.asarray(radius, dtype=float)
    column_sum = float(np.abs(radius).sum())
    return {"1": column_sum, "inf": column_sum, "2": float(np.abs(kernel_transfer(radius, shape)).max())}


# -- RMC figures of one law --------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RmcAnalysis:
    """RMC figures of one first-order law on one interval plant (Altın et al. Theorem 1, Sec. IV-VI).

    Array attributes are on the half spectrum; scalars as documented in the module.
    """

    closed_loop: np.ndarray          # T_o = L_f - L_e H_o (dimensionless)
    error_filter: np.ndarray         # L_e (µm/nm)
    sensitivity: np.ndarray          # S = (1 - L_f)/(1 - T_o)
    precompensator: np.ndarray       # K_o = L_e H_o/(1 - T_o)
    lyapunov: np.ndarray             # P = 1/(1 - |T_o|²), eq. (10)
    norm_closed_loop: float          # ‖T_o‖∞
    norm_error_filter: float         # ‖L_e‖∞ (µm/nm)
    r_int: float                     # nm/µm
    r_max: float                     # nm/µm, eq. (11)
    dc_gain: float                   # H_o(0,0), nm/µm
    bccb_radius: float               # min_k (1 - |T_o(k)|)/|L_e(k)|, nm/µm

    @property
    def rmc(self) -> bool:
        """Theorem 1 verdict ``r_int ≤ r_max`` (and ``‖T_o‖∞ < 1``)."""
        return bool(self.norm_closed_loop < 1 and self.r_int <= self.r_max)

    @property
    def rate_bound(self) -> float:
        """Worst-case contraction rate bound ``γ ≤ ‖T_o‖∞ + r_int ‖L_e‖∞`` (Theorem 1; < 1 iff RMC)."""
        return float(self.norm_closed_loop + self.r_int * self.norm_error_filter)

    @property
    def phi(self) -> float:
        """``φ = (r_max - r_int)⁻¹`` (Sec. V), µm/nm; ``inf`` outside the RMC region."""
        margin = self.r_max - self.r_int
        return float(1.0 / margin) if margin > 0 else float("inf")

    @property
    def norm_sensitivity(self) -> float:
        """``‖S‖∞`` (Sec. VI)."""
        return float(np.abs(self.sensitivity).max())

    @property
    def norm_precompensator(self) -> float:
        return float(np.abs(self.precompensator).max())

    @property
    def lyapunov_norm(self) -> float:
        """``‖P‖∞ = (1 - ‖T_o‖∞²)⁻¹`` (eq. 10 and Sec. IV-C)."""
        return float(np.max(self.lyapunov))

    def summary(self) -> dict:
        """Every scalar figure, with ``r`` values also relative to the DC gain."""
        return {
            "norm_T_o": self.norm_closed_loop, "norm_L_e_um_per_nm": self.norm_error_filter,
            "norm_L_e_relative": self.norm_error_filter * self.dc_gain,
            "r_int_nm_per_um": self.r_int, "r_int_relative": self.r_int / self.dc_gain,
            "r_max_nm_per_um": self.r_max, "r_max_relative": self.r_max / self.dc_gain,
            "rmc": self.rmc, "rate_bound": self.rate_bound,
            "phi_um_per_nm": self.phi, "phi_relative": self.phi * self.dc_gain if np.isfinite(self.phi) else self.phi,
            "norm_S": self.norm_sensitivity, "S_dc": float(np.real(self.sensitivity.ravel()[0])),
            "norm_K_o": self.norm_precompensator, "K_o_dc": float(np.real(self.precompensator.ravel()[0])),
            "norm_P": self.lyapunov_norm, "bccb_radius_nm_per_um": self.bccb_radius,
            "dc_gain_nm_per_um": self.dc_gain,
        }


def rmc_analysis(input_filter: np.ndarray, error_filter: np.ndarray, centre_transfer: np.ndarray,
                 r_int: float) -> RmcAnalysis:
    """RMC figures of ``F_{j+1} = L_f F_j + L_e E_j`` on the interval plant with centre ``H_o`` and size ``r_int``.

    Parameters
    ----------
    input_filter, error_filter : ndarray
        ``L_f`` and ``L_e`` (µm per nm of error), half spectrum.
    centre_transfer : ndarray
        ``H_o(u, v)`` in nm/µm, same shape (``kernel_transfer(interval.centre, shape)``).
    r_int : float
        ``‖H_r‖₁`` in nm/µm (:attr:`IntervalKernel.r_int`).
    """
    lf = np.asarray(input_filter, dtype=complex)
    le = np.asarray(error_filter, dtype=complex)
    ho = np.asarray(centre_transfer, dtype=complex)
    if not (lf.shape == le.shape == ho.shape):
        raise ValueError(f"filter and plant spectra differ in shape: {lf.shape}, {le.shape}, {ho.shape}")
    t_o = lf - le * ho
    norm_t = float(np.abs(t_o).max())
    norm_le = float(np.abs(le).max())
    with np.errstate(divide="ignore", invalid="ignore"):
        sensitivity = (1.0 - lf) / (1.0 - t_o)
        precompensator = le * ho / (1.0 - t_o)
        modulus = np.abs(t_o) ** 2
        lyapunov = np.where(modulus < 1, 1.0 / (1.0 - modulus), np.inf)
        r_max = (1.0 - norm_t) / norm_le if norm_le > 0 else (np.inf if norm_t < 1 else 0.0)
    return RmcAnalysis(t_o, le, sensitivity, precompensator, lyapunov, norm_t, norm_le, float(r_int),
                       float(r_max), float(np.real(ho.ravel()[0])), bccb_stability_radius(t_o, le))


def bccb_stability_radius(closed_loop: np.ndarray, error_filter: np.ndarray) -> float:
    """Exact 2-norm monotonic-convergence radius for spatially invariant complex perturbations.

    For a BCCB ``H_δ``, ``‖T_o - L_e H_δ‖₂ = max_k |T_o(k) - L_e(k) H_δ(k)|`` and
    ``|H_δ(k)| ≤ ‖H_δ‖₂``; the smallest ``|H_δ(k)|`` reaching 1 at bin ``k`` is
    ``(1 - |T_o(k)|)/|L_e(k)|``. Minimised over ``k`` this is ``≥ r_max`` of
    eq. (11), which pairs ``max |T_o|`` and ``max |L_e|`` even when they sit at
    different frequencies. (Not a bound for spatially varying perturbations.)
    """
    t = np.abs(np.asarray(closed_loop))
    le = np.abs(np.asarray(error_filter))
    if np.any(t >= 1):
        return 0.0
    with np.errstate(divide="ignore"):
        return float(np.min(np.where(le > 0, (1.0 - t) / le, np.inf)))


def iid_interval_mean_square_gain(closed_loop: np.ndarray, error_filter: np.ndarray, shape: tuple[int, int],
                                  halfwidth: float, taps: int) -> float:
    """Mean-square loop gain of the simulator's interval noise (beyond Altın et al.).

    With every droplet's taps drawn independently and uniformly in
    ``h0 ± halfwidth`` at every iteration (``PrinterConfig(noise_mode="interval")``),
    the plant error ``Δ_j`` is zero-mean, independent of ``f_j`` and white:
    ``E|DFT(Δ_j v)(k)|² = K σ_u² ‖v‖²`` with ``σ_u² = halfwidth²/3``. The input
    deviation ``δf`` of the unsaturated loop then has the second-moment recursion
    ``P_{j+1}(k) = |T_o(k)|² P_j(k) + |L_e(k)|² K σ_u² (‖f*‖² + ‖δf_j‖²)``, whose
    steady state exists iff

        G = K σ_u² · mean_k |L_e(k)|² / (1 - |T_o(k)|²) < 1,

    and then ``‖δf‖² = G/(1 - G) ‖f*‖²``. ``G ≥ 1``: mean-square divergence until
    the input saturates. ``inf`` when ``‖T_o‖∞ ≥ 1``.
    """
    t2 = np.abs(np.asarray(closed_loop)) ** 2
    if np.any(t2 >= 1):
        return float("inf")
    weights = half_spectrum_weights(shape)
    mean = np.sum(weights * np.abs(np.asarray(error_filter)) ** 2 / (1.0 - t2)) / weights.sum()
    return float(taps * halfwidth ** 2 / 3.0 * mean)


def design_rmc(design: ControllerDesign, interval: IntervalKernel, shape: tuple[int, int]) -> RmcAnalysis:
    """RMC figures of a first-order design on the interval plant, with the filters the controller runs.

    The law is built by :meth:`ControllerDesign.build_law` on the centre kernel
    (Altın et al. designs on ``H_o``), so the design-cost normalisation is the
    simulator's. Only first-order laws on the layer error (NO-SILC) are covered by
    Theorem 1; higher-order laws are analysed by :mod:`silc_ros.analysis.layer_stability`.
    """
    transfer = kernel_transfer(interval.centre, shape)
    law = design.build_law(transfer)
    if np.any(law.total_error_filter != 0) or np.any(law.reference_filter != 0):
        raise ValueError(f"{design.algorithm} is not a first-order law F+ = L_f F + L_e E; "
                         "use silc_ros.analysis.layer_stability for higher-order laws")
    return rmc_analysis(law.input_filter, law.layer_error_filter, transfer, interval.r_int)


def no_silc_rmc(interval: IntervalKernel, q: float, s: float, r: float, shape: tuple[int, int]) -> RmcAnalysis:
    """:func:`design_rmc` for NO-SILC with weights ``q, s, r`` (Altın et al. Sec. VII-B)."""
    return design_rmc(no_silc_design(q, s, r), interval, shape)


# -- the design-space map of Altın et al. Fig. 4a ------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RmcMap:
    """NO-SILC RMC figures over an ``r x s`` grid of weights (Altın et al. Fig. 4a), ``q`` fixed.

    ``norm_closed_loop``, ``norm_error_filter`` (µm/nm) and ``r_max`` (nm/µm) have
    shape ``(len(r_values), len(s_values))``.
    """

    r_values: np.ndarray
    s_values: np.ndarray
    q: float
    norm_closed_loop: np.ndarray
    norm_error_filter: np.ndarray
    r_max: np.ndarray
    dc_gain: float

    def verdict(self, r_int: float) -> np.ndarray:
        """Boolean map of Theorem 1, ``r_int ≤ r_max``."""
        return (self.r_max >= r_int) & (self.norm_closed_loop < 1)


def _distinct_moduli(centre_transfer: np.ndarray, unit_nm: float) -> np.ndarray:
    """Sorted distinct ``|H_o(u, v)| / unit`` (the NO-SILC figures depend on ``H_o`` only through them)."""
    return np.unique(np.abs(np.asarray(centre_transfer)).ravel() / unit_nm)


def rmc_map(interval: IntervalKernel, shape: tuple[int, int], r_values: np.ndarray, s_values: np.ndarray,
            q: float = 1.0) -> RmcMap:
    """Exact NO-SILC RMC map, reduced analytically to the distinct ``|H_o|`` values.

    On the cost-normalised plant ``x = |H_o(k)|/unit`` (``unit`` from
    :data:`~silc_ros.laws.presets.COST_UNIT_NM`) NO-SILC gives ``T_o(k) = r/(q x² + s + r)``,
    real and decreasing in ``x``, so ``‖T_o‖∞ = r/(q x_min² + s + r)``; and
    ``|L_e(k)| = q x/(q x² + s + r)`` is unimodal in ``x`` with its peak at
    ``x* = √((s + r)/q)``, so its max over the discrete set of moduli is at one
    of the two moduli next to ``x*`` (binary search). The cost is
    ``O(len(r)·len(s)·log K)`` for ``K`` distinct moduli, independent of the grid
    after one FFT. ``1 - ‖T_o‖∞`` is computed as ``(q x_min² + s)/(q x_min² + s + r)``
    so that it keeps its precision when ``r ≫ s``.
    """
    if not (np.isfinite(q) and q > 0):
        raise ValueError("the map needs q > 0 (with q = 0 nothing is learned)")
    r_grid, s_grid = _weight_grid(r_values, s_values)
    transfer = kernel_transfer(interval.centre, shape)
    unit = COST_UNIT_NM
    moduli = _distinct_moduli(transfer, unit)
    c = s_grid + r_grid
    x_min = moduli[0]
    base = q * x_min ** 2 + s_grid
    norm_t = r_grid / (base + r_grid)
    one_minus_t = base / (base + r_grid)
    peak = np.sqrt(c / q)
    right = np.clip(np.searchsorted(moduli, peak), 0, moduli.size - 1)
    left = np.clip(right - 1, 0, moduli.size - 1)
    candidates = np.stack([moduli[left], moduli[right]])
    norm_le_cost = np.max(q * candidates / (q * candidates ** 2 + c), axis=0)
    norm_le = norm_le_cost / unit
    return RmcMap(np.asarray(r_values, float), np.asarray(s_values, float), float(q), norm_t, norm_le,
                  one_minus_t / norm_le, interval.dc_gain)


def rmc_map_broadcast(interval: IntervalKernel, shape: tuple[int, int], r_values: np.ndarray,
                      s_values: np.ndarray, q: float = 1.0, chunk: int = 2 ** 22) -> RmcMap:
    """Reference for :func:`rmc_map`: the NO-SILC filter formulas (Altın et al. Sec. VII-B) evaluated for
    every design at every distinct modulus by broadcasting, without the closed-form reduction of
    :func:`rmc_map`, in chunks of about ``chunk`` design-frequency pairs.
    """
    r_grid, s_grid = _weight_grid(r_values, s_values)
    transfer = kernel_transfer(interval.centre, shape)
    unit = COST_UNIT_NM
    moduli = _distinct_moduli(transfer, unit)
    flat_r, flat_s = r_grid.ravel(), s_grid.ravel()
    norm_t = np.empty(flat_r.size)
    norm_le = np.empty(flat_r.size)
    step = max(1, chunk // moduli.size)
    for start in range(0, flat_r.size, step):
        part = slice(start, start + step)
        rr, ss = flat_r[part, None], flat_s[part, None]
        power = moduli[None, :] ** 2
        denominator = q * power + ss + rr
        lf, le = (rr + q * power) / denominator, q * moduli[None, :] / denominator
        norm_t[part] = np.abs(lf - le * moduli[None, :]).max(axis=1)
        norm_le[part] = np.abs(le).max(axis=1) / unit
    norm_t = norm_t.reshape(r_grid.shape)
    norm_le = norm_le.reshape(r_grid.shape)
    return RmcMap(np.asarray(r_values, float), np.asarray(s_values, float), float(q), norm_t, norm_le,
                  (1.0 - norm_t) / norm_le, interval.dc_gain)


def _weight_grid(r_values: np.ndarray, s_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r_values = np.asarray(r_values, dtype=float)
    s_values = np.asarray(s_values, dtype=float)
    if r_values.ndim != 1 or s_values.ndim != 1 or np.any(r_values < 0) or np.any(s_values < 0):
        raise ValueError("r and s values must be 1-D arrays of nonnegative weights")
    if np.any(r_values[:, None] + s_values[None, :] <= 0):
        raise ValueError("every design needs s + r > 0")
    return np.meshgrid(r_values, s_values, indexing="ij")


def log_weight_grid(points: int = 201, low: float = 1e-10, high: float = 1e10) -> np.ndarray:
    """``points`` log-spaced weights in ``[low, high]`` (Altın et al. Sec. VII-B sweeps 1e-10 … 1e10)."""
    if points < 2 or not (0 < low < high):
        raise ValueError("need points >= 2 and 0 < low < high")
    return np.logspace(np.log10(low), np.log10(high), points)


def plot_rmc_map(maps: dict[float, tuple[RmcMap, float]], path: str | Path,
                 designs: dict[str, tuple[float, float]] | None = None, title: str = "",
                 window: tuple[float, float] = (1e-5, 1e5)) -> Path:
    """Altın et al. Fig. 4a: where Theorem 1 holds in the ``(s, r)`` plane, one boundary per bound level.

    Parameters
    ----------
    maps : dict
        ``{a: (map, r_int)}`` for the levels ``a`` (σ, 2σ, 3σ) to draw.
    designs : dict, optional
        ``{label: (s, r)}`` designs overlaid as crosses.
    window : (float, float)
        Axis range of both weights (Altın et al. shows 1e-5 … 1e5).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(10, 6), constrained_layout=True)
    colours = ["tab:blue", "tab:orange", "tab:red", "tab:purple", "tab:green"]
    levels = sorted(maps)
    for colour, level in zip(colours, levels):
        rmc, r_int = maps[level]
        log_s, log_r = np.log10(rmc.s_values), np.log10(rmc.r_values)
        satisfied = rmc.verdict(r_int).astype(float)
        if level == levels[0]:
            ax.contourf(log_s, log_r, satisfied, levels=[0.5, 1.5], colors=[colour], alpha=0.12)
        ax.contour(log_s, log_r, np.log10(rmc.r_max / r_int), levels=[0.0], colors=[colour], linewidths=2)
        ax.plot([], [], color=colour, lw=2, label=f"RMC boundary {level:g}σ (r_int = {r_int:.3g} nm/µm)")
    for number, (label, (s, r)) in enumerate((designs or {}).items(), start=1):
        ax.plot(np.log10(s), np.log10(r), "kx", ms=9, mew=2)
        ax.annotate(str(number), (np.log10(s), np.log10(r)), textcoords="offset points", xytext=(4, 4), fontsize=8)
        ax.plot([], [], " ", label=f"×{number}: {label}")
    lo, hi = np.log10(window[0]), np.log10(window[1])
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("log10 s (input weight)")
    ax.set_ylabel("log10 r (input-change weight)")
    ax.set_title(title or f"NO-SILC designs satisfying Theorem 1 (q = {maps[levels[0]][0].q:g}); "
                          "shaded: satisfied for the tightest bounds", fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
