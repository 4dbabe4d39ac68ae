"""The calibration law ``V = V_ref (t_p/t_ref)^α`` from scans.

Scans measure heights, not volumes: a layer's increment depends on the kernel and the input only
through ``h ⊛ f``, so the kernel's gain and ``V_ref^{1/3}`` are one unknown. The model file states
``t_ref`` and ``V_ref`` as the lab's convention (the working-point pulse and, by default, 1 fL, or a
droplet volume measured by other means) and identifies the exponent ``α`` and the kernel in nm per
µm of that ``f``.

Two estimates of ``α``:

- from the random-pulse layers (:func:`.kernel_fit.fit_layer_exponent`, variable projection),
  one ``α_l`` per layer; ``α̂ = mean α_l`` with the Student-t interval of their spread

      α̂ ± t_{0.975, R-1} sd(α_l) / sqrt(R);                                    (I9)

- from the mean increments ``m_l`` of uniform layers at pulse widths ``t_l``. The spreading of the
  printer moves material but conserves it, so ``m_l = S_l V_ref^{1/3} (t_l/t_ref)^{α/3}`` exactly,
  ``S_l`` the layer's kernel sum. Least squares of

      log m_l = log(S̄ V_ref^{1/3}) + (α/3) log(t_l/t_ref)                       (I10)

  with the known scatter of ``log S_l`` (the per-layer variation, relative variance
  ``Σ_k σ_k² / (Σ_k ĥ_k)²``) gives the slope's interval. The per-layer variation of the kernel sum
  (17 % with the printer's default 0.2 per tap) makes this estimate wide unless many uniform layers are
  printed; it checks the power law over a wider range of pulses than the random layers cover.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats

__all__ = ["ExponentEstimate", "exponent_from_layers", "uniform_calibration"]


@dataclass(frozen=True)
class ExponentEstimate:
    """An estimate of the calibration exponent ``α`` with its ``level`` confidence interval."""

    exponent: float
    interval: tuple[float, float]
    layers: int
    method: str
    gain_nm: float | None = None                      # S̄ V_ref^{1/3} of (I10), nm (uniform layers)
    gain_interval_nm: tuple[float, float] | None = None

    def as_dict(self) -> dict:
        out = {"exponent": self.exponent, "exponent_interval": list(self.interval), "layers": self.layers,
               "method": self.method}
        if self.gain_nm is not None:
            out.update(increment_at_reference_nm=self.gain_nm,
                       increment_at_reference_interval_nm=list(self.gain_interval_nm))
        return out


def exponent_from_layers(exponents: np.ndarray, level: float = 0.95) -> ExponentEstimate:
    """(I9) from the per-layer exponents."""
    values = np.asarray(exponents, dtype=float)
    mean = float(values.mean())
    if values.size < 2:
        return ExponentEstimate(mean, (float("-inf"), float("inf")), int(values.size), "random layers (I9)")
    half = float(scipy.stats.t.ppf(0.5 + level / 2, values.size - 1) * values.std(ddof=1) / np.sqrt(values.size))
    return ExponentEstimate(mean, (mean - half, mean + half), int(values.size), "random layers (I9)")


def uniform_calibration(pulse_us: np.ndarray, mean_increment_nm: np.ndarray, reference_pulse_us: float,
                        log_gain_variance: float, level: float = 0.95) -> ExponentEstimate | None:
    """(I10) from uniform layers; ``None`` with fewer than two distinct pulse widths or a nonpositive increment."""
    t = np.asarray(pulse_us, dtype=float)
    m = np.asarray(mean_increment_nm, dtype=float)
    if t.size < 2 or np.unique(np.round(t, 6)).size < 2 or np.any(m <= 0) or np.any(t <= 0):
        return None
    x = np.log(t / reference_pulse_us)
    design = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(design, np.log(m), rcond=None)
    covariance = max(log_gain_variance, 0.0) * np.linalg.inv(design.T @ design)
    z = float(scipy.stats.norm.ppf(0.5 + level / 2))
    slope_half, icpt_half = z * np.sqrt(covariance[1, 1]), z * np.sqrt(covariance[0, 0])
    return ExponentEstimate(float(3 * coef[1]), (float(3 * (coef[1] - slope_half)), float(3 * (coef[1] + slope_half))),
                            int(t.size), "uniform layers (I10)", float(np.exp(coef[0])),
                            (float(np.exp(coef[0] - icpt_half)), float(np.exp(coef[0] + icpt_half))))
