"""Least squares of a layer's increment on its inputs over the kernel's known support.

On the periodic ``M x N`` grid a layer with one kernel ``h_l`` (taps ``h_k`` at offsets ``o_k``,
nm per µm of input) prints (Altın et al. Sec. II, Afkhami et al. 2022 eq. 1)

    Δg_l(x) = Σ_k h_k f_l(x - o_k) + w_l(x),                                    (I2)

``f_l = calibration(t_p)`` the inputs (µm) and ``w_l`` what the model leaves: the difference of two
scans' noise and the printer's spreading (the LPV part). The least-squares kernel solves the
``K x K`` normal equations

    G h = b,   G_jk = R_ff(o_j - o_k),   b_j = R_fg(o_j),                      (I3)

with the circular correlations ``R_ff(d) = Σ_x f(x) f(x + d)`` and ``R_fg(d) = Σ_x f(x) Δg(x + d)``
taken from one FFT each (no ``MN x K`` design matrix: 1024 x 1024 costs two transforms). The
residual sum of squares is ``RSS = ‖Δg‖² - bᵀh`` and the kernel's covariance under white ``w``
``Σ_h = σ_w² G⁻¹`` with ``σ_w² = RSS/(MN - K)``.

The exponent ``α`` of the calibration ``f = V_ref^{1/3} (t_p/t_ref)^{α/3}`` enters (I2)
nonlinearly; it is found by variable projection: ``h`` is eliminated by (I3) for every trial ``α``
and the profile ``RSS_l(α)`` is minimised (a layer's random pulse widths tie the response to the
small changes of ``f`` to the response to its mean, which one kernel of the known support must
explain together; a gain error cannot mimic a wrong exponent).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.optimize

from ..model.kernels import kernel_offsets
from .errors import IdentificationError

__all__ = ["LayerFit", "fit_layer_kernel", "fit_layer_exponent", "spreading_regressor", "input_um",
           "RANK_CONDITION_LIMIT"]

#: Normal equations with a condition number above this are rank-deficient (a uniform or too smooth map).
RANK_CONDITION_LIMIT = 1e8


def input_um(pulse_width_us: np.ndarray, reference_pulse_us: float, reference_volume_fl: float,
             exponent: float) -> np.ndarray:
    """``f = V_ref^{1/3} (t_p / t_ref)^{α/3}`` (µm), the calibration of :mod:`silc_ros.model.calibration`."""
    return np.cbrt(reference_volume_fl) * np.power(np.maximum(pulse_width_us, 0.0) / reference_pulse_us,
                                                   exponent / 3.0)


@dataclass(frozen=True, eq=False)
class LayerFit:
    """The least-squares kernel of one layer (I3).

    Attributes
    ----------
    kernel : ndarray
        ``ĥ_l`` (nm/µm), kernel shape.
    covariance : ndarray
        ``σ_w² G⁻¹`` ((nm/µm)², ``K x K``, taps in ``kernel.ravel()`` order).
    residual_rms_nm : float
        ``sqrt(RSS / MN)``.
    condition : float
        Condition number of ``G``.
    """

    kernel: np.ndarray
    covariance: np.ndarray
    residual_rms_nm: float
    condition: float


class _Correlator:
    """The lags of (I3) for one kernel support on one grid."""

    def __init__(self, kernel_shape: tuple[int, int], shape: tuple[int, int]) -> None:
        self.shape, self.kernel_shape = shape, kernel_shape
        offsets = np.array(kernel_offsets(np.zeros(kernel_shape)))
        self.lag_rows = offsets[:, 0]
        self.lag_cols = offsets[:, 1]
        diff = offsets[:, None, :] - offsets[None, :, :]
        self.gram_rows, self.gram_cols = diff[..., 0] % shape[0], diff[..., 1] % shape[1]

    def normal_equations(self, f_spectrum: np.ndarray, g_spectrum: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        both = scipy.fft.irfft2(np.conj(f_spectrum)[None] * np.stack([f_spectrum, g_spectrum]), s=self.shape,
                                axes=(-2, -1))
        gram = both[0][self.gram_rows, self.gram_cols]
        rhs = both[1][self.lag_rows % self.shape[0], self.lag_cols % self.shape[1]]
        return 0.5 * (gram + gram.T), rhs


def _solve(gram: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, float]:
    eig = np.linalg.eigvalsh(gram)
    condition = float(eig[-1] / eig[0]) if eig[0] > 0 else float("inf")
    if not condition < RANK_CONDITION_LIMIT:
        return np.full(rhs.shape, np.nan), condition
    return scipy.linalg.solve(gram, rhs, assume_a="pos"), condition


def fit_layer_kernel(increment_nm: np.ndarray, input_um_map: np.ndarray, kernel_shape: tuple[int, int],
                     correlator: _Correlator | None = None, regressor: np.ndarray | None = None
                     ) -> tuple[LayerFit, float]:
    """(I3) for one layer, with an optional extra regressor column ``z`` (the spreading term of (I12));
    returns the fit and the regressor's coefficient (0 without one).

    ``IdentificationError`` if the layer's map cannot identify the kernel (rank).
    """
    shape = increment_nm.shape
    correlator = correlator or _Correlator(kernel_shape, shape)
    f_spec = scipy.fft.rfft2(input_um_map)
    gram, rhs = correlator.normal_equations(f_spec, scipy.fft.rfft2(increment_nm))
    scale = 1.0
    if regressor is not None:
        energy = float(np.vdot(regressor, regressor))
        scale = float(np.sqrt(float(np.vdot(input_um_map, input_um_map)) / energy)) if energy > 0 else 1.0
        regressor = regressor * scale                 # a column of the size of the others (conditioning)
        cross = scipy.fft.irfft2(np.conj(f_spec) * scipy.fft.rfft2(regressor), s=shape)
        cross = cross[correlator.lag_rows % shape[0], correlator.lag_cols % shape[1]]
        gram = np.block([[gram, cross[:, None]], [cross[None, :], np.array([[np.vdot(regressor, regressor)]])]])
        rhs = np.append(rhs, np.vdot(regressor, increment_nm))
    taps, condition = _solve(gram, rhs)
    if not np.all(np.isfinite(taps)):
        raise IdentificationError(f"rank-deficient layer: its inputs cannot identify a {kernel_shape[0]}x"
                                  f"{kernel_shape[1]} kernel (condition number {condition:.3g}; a uniform or "
                                  "too smooth map)")
    pixels = increment_nm.size
    rss = max(float(np.vdot(increment_nm, increment_nm)) - float(rhs @ taps), 0.0)
    variance = rss / max(pixels - taps.size, 1)
    size = kernel_shape[0] * kernel_shape[1]
    covariance = (variance * np.linalg.inv(gram))[:size, :size]
    fit = LayerFit(taps[:size].reshape(kernel_shape), 0.5 * (covariance + covariance.T),
                   float(np.sqrt(rss / pixels)), condition)
    return fit, float(taps[size] * scale) if regressor is not None else 0.0


def spreading_regressor(kernel: np.ndarray, input_um_map: np.ndarray, topography_nm: np.ndarray) -> np.ndarray:
    """``z`` of (I12): the first-order change of the increment per unit spreading coefficient (nm per nm⁻¹).

    A droplet at ``p`` spreading toward lower neighbours deposits ``h(o)[1 - κ(d_p(o) - d̄_p)]`` at ``p + o``,
    ``d_p(o) = g(p + o) - g(p)`` and ``d̄_p = Σ_o h(o) d_p(o) / Σ h`` (volume conserved), so

        Δg = h ⊛ f + κ z,   z = -[g · (h ⊛ f) - h ⊛ (f g) - h ⊛ (f d̄)],

    with ``g`` the film before the layer; every term is one FFT convolution.
    """
    from ..model.kernels import embed_kernel
    shape = input_um_map.shape
    spectrum = scipy.fft.rfft2(embed_kernel(kernel, shape))

    def conv(x: np.ndarray) -> np.ndarray:
        return scipy.fft.irfft2(spectrum * scipy.fft.rfft2(x), s=shape)

    g = topography_nm
    # d̄(p) = Σ_o h(o) g(p + o) / Σh - g(p): a correlation, the convolution with the flipped kernel
    flipped = scipy.fft.rfft2(embed_kernel(kernel[::-1, ::-1], shape))
    mean_rise = scipy.fft.irfft2(flipped * scipy.fft.rfft2(g), s=shape) / kernel.sum() - g
    return -(g * conv(input_um_map) - conv(input_um_map * g) - conv(input_um_map * mean_rise))


def fit_layer_exponent(increment_nm: np.ndarray, pulse_width_us: np.ndarray, kernel_shape: tuple[int, int],
                       reference_pulse_us: float, reference_volume_fl: float,
                       bounds: tuple[float, float] = (0.05, 12.0), tolerance: float = 1e-4) -> float:
    """The exponent ``α`` minimising the layer's profile ``RSS(α)`` (variable projection of I2-I3)."""
    shape = increment_nm.shape
    correlator = _Correlator(kernel_shape, shape)
    g_spec = scipy.fft.rfft2(increment_nm)
    energy = float(np.vdot(increment_nm, increment_nm))
    ratio = np.maximum(pulse_width_us, 0.0) / reference_pulse_us
    with np.errstate(divide="ignore"):
        log_ratio = np.where(ratio > 0, np.log(np.where(ratio > 0, ratio, 1.0)), -np.inf)
    scale = np.cbrt(reference_volume_fl)

    def profile(alpha: float) -> float:
        f = scale * np.exp(log_ratio * (alpha / 3.0))
        gram, rhs = correlator.normal_equations(scipy.fft.rfft2(f), g_spec)
        try:                                  # the rank is checked once, by fit_layer_kernel at the optimum
            taps = scipy.linalg.cho_solve(scipy.linalg.cho_factor(gram, check_finite=False), rhs, check_finite=False)
        except np.linalg.LinAlgError:
            return energy
        return energy - float(rhs @ taps)

    result = scipy.optimize.minimize_scalar(profile, bounds=bounds, method="bounded",
                                            options={"xatol": tolerance})
    return float(result.x)
