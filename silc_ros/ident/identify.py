"""From calibration layers to an :class:`~silc_ros.ident.model_file.IdentifiedModel`.

Steps (docs/identification.md gives the equations):

1. the layers with random pulse widths identify the kernel, the uniform ones only the gain: a set
   without at least two random layers is refused (too few layers for the unknowns, or uniform maps only);
2. the calibration exponent by variable projection per random layer, pooled (I9);
3. each random layer's kernel by least squares over the known support (I2-I3), at that exponent;
4. repeatable kernel, its covariance and confidence bound, per-layer variation, interval bounds (I4-I8);
5. the scan noise from the residuals of consecutive layers (I11): layer ``l``'s after-scan is layer
   ``l + 1``'s before-scan, so their residuals share its noise with opposite signs,
   ``σ_scan² = -mean(w_l w_{l+1})``;
6. the spreading bias (I12): the residual beyond scan noise, ``ρ_w² = mean w² - 2 σ_scan²``, is what
   one kernel per layer cannot explain (the LPV spreading toward lower neighbours), and how the
   per-layer fit moves when the layers are split by the roughness of the film they were printed on;
7. the uniform layers' calibration (I10) as a check of the power law.

Nothing here knows the printer's configuration: the inputs are maps and scans.
"""
from __future__ import annotations

import numpy as np
import scipy.fft

from .calibration_fit import exponent_from_layers, uniform_calibration
from .errors import IdentificationError
from .kernel_fit import _Correlator, fit_layer_exponent, fit_layer_kernel, input_um, spreading_regressor
from .layers import CalibrationLayer, check_layers, is_uniform
from .model_file import IdentifiedModel
from .statistics import kernel_statistics

__all__ = ["identify", "MIN_RANDOM_LAYERS"]

#: Random-pulse layers needed: one for the kernel, a second for its variation and the intervals.
MIN_RANDOM_LAYERS = 2


def _residual(increment: np.ndarray, f: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    from ..model.kernels import embed_kernel
    transfer = scipy.fft.rfft2(embed_kernel(kernel, increment.shape))
    return increment - scipy.fft.irfft2(transfer * scipy.fft.rfft2(f), s=increment.shape)


def identify(layers: list[CalibrationLayer], *, kernel_shape: tuple[int, int] = (5, 5),
             reference_pulse_us: float = 1000.0, reference_volume_fl: float = 1.0,
             min_pulse_us: float = 0.0, max_pulse_us: float = 4000.0, coverage: float = 0.99,
             level: float = 0.95, spreading: bool = True, provenance: dict | None = None) -> IdentifiedModel:
    """Identify the droplet model from calibration layers.

    Parameters
    ----------
    layers : list of CalibrationLayer
        Random-pulse and uniform layers, in print order (consecutive layers of one job share a scan).
    kernel_shape : (int, int)
        The kernel's known support (odd sides).
    reference_pulse_us, reference_volume_fl : float
        The calibration's conventions (see :mod:`.calibration_fit`).
    min_pulse_us, max_pulse_us : float
        The printer's pulse limits, copied into the model's calibration.
    coverage : float
        Fraction of per-layer kernels the interval bounds (I8) are meant to cover.
    level : float
        Confidence level of the bounds and intervals (I7, I9, I10).
    spreading : bool
        Fit the spreading term of (I12) with every layer's kernel (default); without it the kernels
        keep the spreading's bias, which the model file then only reports.

    Raises
    ------
    IdentificationError
        One sentence: too few layers, rank-deficient maps, mixed grids, NaN.
    """
    if not 0 < coverage < 1 or not 0 < level < 1:
        raise IdentificationError(f"coverage and level must be in (0, 1), got {coverage!r}, {level!r}")
    if not (reference_pulse_us > 0 and reference_volume_fl > 0):
        raise IdentificationError("the reference pulse and volume must be positive")
    shape = check_layers(layers, kernel_shape)
    uniform = [layer for layer in layers if is_uniform(layer.pulse_width_us)]
    random = [layer for layer in layers if not is_uniform(layer.pulse_width_us)]
    if len(random) < MIN_RANDOM_LAYERS:
        what = "uniform maps only" if random == [] and uniform else f"{len(random)} random-pulse layer(s)"
        raise IdentificationError(
            f"too few layers for the unknowns: {what} of {len(layers)}; a {kernel_shape[0]}x{kernel_shape[1]} kernel "
            f"and its per-layer variation need >= {MIN_RANDOM_LAYERS} layers of varying pulse widths "
            "(silc-ident --plan writes them)")
    increments = [layer.increment_nm for layer in random]
    exponents = [fit_layer_exponent(inc, layer.pulse_width_us, kernel_shape, reference_pulse_us, reference_volume_fl)
                 for inc, layer in zip(increments, random)]
    exponent = exponent_from_layers(np.array(exponents), level)
    correlator = _Correlator(kernel_shape, shape)
    plain, fits, inputs, coefficients = [], [], [], []
    for inc, layer in zip(increments, random):
        f = input_um(layer.pulse_width_us, reference_pulse_us, reference_volume_fl, exponent.exponent)
        try:
            fit, _ = fit_layer_kernel(inc, f, kernel_shape, correlator)
            plain.append(fit)
            kappa = 0.0
            if spreading:
                # the film before the layer seen by both scans: (s_before + s_after - ĥ ⊛ f)/2 carries the scan
                # noise as (n_before + n_after)/2, uncorrelated with the increment's n_after - n_before
                film = layer.scan_before_nm + 0.5 * _residual(inc, f, fit.kernel)
                for _ in range(2):                  # the regressor uses the kernel it corrects: twice is enough
                    z = spreading_regressor(fit.kernel, f, film)
                    fit, kappa = fit_layer_kernel(inc, f, kernel_shape, correlator, z)
        except IdentificationError as exc:
            raise IdentificationError(f"{layer.source} layer {layer.layer}: {exc}") from None
        fits.append(fit)
        coefficients.append(kappa)
        inputs.append((f, z if spreading else None, kappa))
    stats = kernel_statistics(np.stack([fit.kernel for fit in fits]), np.stack([fit.covariance for fit in fits]),
                              coverage, level)
    residuals = [_residual(inc, f, fit.kernel) - (0.0 if z is None else kappa * z)
                 for inc, (f, z, kappa), fit in zip(increments, inputs, fits)]
    scan_noise, bias = _noise_and_spreading(random, residuals, plain, fits, coefficients, spreading)
    log_gain_variance = float(stats.tap_variance.sum() / stats.kernel.sum() ** 2)
    uniform_fit = uniform_calibration(np.array([float(np.mean(u.pulse_width_us)) for u in uniform]),
                                      np.array([float(np.mean(u.increment_nm)) for u in uniform]),
                                      reference_pulse_us, log_gain_variance, level)
    sources = [{"source": layer.source, "layer": int(layer.layer),
                "kind": "uniform" if is_uniform(layer.pulse_width_us) else "random"} for layer in layers]
    return IdentifiedModel(
        grid_rows=shape[0], grid_cols=shape[1], kernel_nm_per_um=stats.kernel,
        kernel_covariance_nm2_per_um2=stats.covariance, kernel_confidence_bound_nm_per_um=stats.confidence_bound,
        layer_kernels_nm_per_um=np.stack([fit.kernel for fit in fits]), tap_variance_nm2_per_um2=stats.tap_variance,
        estimation_variance_nm2_per_um2=stats.estimation_variance, relative_variance=stats.relative_variance,
        relative_variance_interval=stats.relative_variance_interval, interval_lower_nm_per_um=stats.lower,
        interval_upper_nm_per_um=stats.upper, interval_coverage=coverage, reference_pulse_us=reference_pulse_us,
        reference_volume_fl=reference_volume_fl, exponent=exponent.exponent, exponent_interval=exponent.interval,
        min_pulse_us=min_pulse_us, max_pulse_us=max_pulse_us, confidence_level=level,
        uniform_calibration=None if uniform_fit is None else uniform_fit.as_dict(), scan_noise_nm=scan_noise,
        residual_rms_nm=tuple(fit.residual_rms_nm for fit in fits), spreading=bias,
        provenance={"layers": sources, "layer_exponents": [float(a) for a in exponents],
                    **(provenance or {})})


def _noise_and_spreading(random: list[CalibrationLayer], residuals: list[np.ndarray], plain: list, fits: list,
                         coefficients: list[float], fitted: bool) -> tuple[float | None, dict]:
    """(I11) and the spreading report of (I12)."""
    products = [float(np.mean(residuals[i] * residuals[i + 1])) for i in range(len(random) - 1)
                if random[i].source == random[i + 1].source and random[i + 1].layer == random[i].layer + 1
                and np.array_equal(random[i].scan_after_nm, random[i + 1].scan_before_nm)]
    scan_noise = float(np.sqrt(max(-np.mean(products), 0.0))) if products else None
    power = float(np.mean([np.mean(r ** 2) for r in residuals]))
    unexplained = float(np.sqrt(max(power - 2 * (scan_noise or 0.0) ** 2, 0.0)))
    before = np.stack([fit.kernel for fit in plain])
    after = np.stack([fit.kernel for fit in fits])
    change = np.linalg.norm((before - after).reshape(len(fits), -1), axis=1) / \
        np.linalg.norm(after.reshape(len(fits), -1), axis=1)
    kappa = np.array(coefficients)
    report = {"fitted": bool(fitted), "coefficient_per_nm": kappa.tolist(),
              "coefficient_mean_per_nm": float(kappa.mean()),
              "kernel_bias_relative": change.tolist(), "unexplained_rms_nm": unexplained,
              "film_roughness_nm": [float(np.std(layer.scan_before_nm)) for layer in random]}
    if fitted:
        report["summary"] = (f"spreading coefficient κ = {kappa.mean():.3g} per nm (layers {kappa.min():.3g}..."
                             f"{kappa.max():.3g}); one kernel per layer without it would be off by "
                             f"{change.mean():.2%} (max {change.max():.2%}, relative Frobenius); "
                             f"{unexplained:.3g} nm RMS left beyond the scan noise")
    else:
        report["summary"] = (f"not fitted: {unexplained:.3g} nm RMS of the increments is not explained by one kernel "
                             "per layer beyond the scan noise")
    return scan_noise, report
