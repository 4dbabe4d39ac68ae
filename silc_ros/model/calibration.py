"""Pulse width → droplet volume → input ``f`` (cube root of volume).

The e-jet printer is commanded in pulse width ``t_p`` (µs, Afkhami et al. Fig. 2A);
the SILC laws work on ``f = V^(1/3)`` (µm), Afkhami et al. eq. (1). We use the
monotone power-law calibration

    V(t_p) = V_ref * (t_p / t_ref) ** alpha      [µm³ = fL],  t_p ≥ 0,

so ``f(t_p) = V_ref^(1/3) (t_p / t_ref)^(alpha/3)`` and its inverse
``t_p(f) = t_ref (f / V_ref^(1/3))^(3/alpha)``. ``t_p = 0`` means no droplet.
The defaults (``t_ref = 1000 µs``, ``V_ref = 1 fL``, ``alpha = 1.5``) give
``f = 1 µm`` at 1000 µs, the pulse width of a nominal 150 nm layer on the
default kernel. Pulse widths are limited to ``[min_us, max_us]``; the applied
input saturates to those limits (Altın et al. eq. 8, Prop. 2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _power(base: np.ndarray, exponent: float) -> np.ndarray:
    """``base ** exponent`` with the exact fast kernels for the exponents of the default calibration.

    ``np.power`` with a generic float exponent costs several times ``np.sqrt`` or
    ``np.square``; the conversions run on every layer update.
    """
    if exponent == 0.5:
        return np.sqrt(base)
    if exponent == 2.0:
        return np.square(base)
    if exponent == 1.0:
        return base
    return np.power(base, exponent)


@dataclass(frozen=True)
class PulseCalibration:
    """Monotone pulse-width calibration and printer limits (µs, fL, µm)."""

    reference_pulse_us: float = 1000.0
    reference_volume_fl: float = 1.0
    exponent: float = 1.5
    min_pulse_us: float = 0.0
    max_pulse_us: float = 4000.0

    def __post_init__(self) -> None:
        if not (self.reference_pulse_us > 0 and self.reference_volume_fl > 0 and self.exponent > 0):
            raise ValueError("calibration reference pulse, volume and exponent must be positive")
        if not (0.0 <= self.min_pulse_us < self.max_pulse_us) or not np.isfinite(self.max_pulse_us):
            raise ValueError(
                "pulse-width limits must satisfy 0 <= min < max < inf, "
                f"got [{self.min_pulse_us}, {self.max_pulse_us}] µs")

    def input_um(self, pulse_width_us: np.ndarray) -> np.ndarray:
        """Input ``f`` = cube root of droplet volume (µm), Afkhami et al. eq. (1).

        Computed as ``V_ref^(1/3) (t_p / t_ref)^(alpha/3)``, one power instead of power + cube root
        (it runs on every layer update).
        """
        t = np.maximum(np.asarray(pulse_width_us, dtype=float), 0.0) / self.reference_pulse_us
        return np.cbrt(self.reference_volume_fl) * _power(t, self.exponent / 3.0)

    def pulse_width_us(self, input_um: np.ndarray) -> np.ndarray:
        """Inverse calibration: pulse width (µs) that gives input ``f`` (negative f → 0 µs)."""
        f = np.maximum(np.asarray(input_um, dtype=float), 0.0)
        f_ref = np.cbrt(self.reference_volume_fl)
        return self.reference_pulse_us * _power(f / f_ref, 3.0 / self.exponent)

    def saturate_us(self, pulse_width_us: np.ndarray) -> np.ndarray:
        """Clip pulse widths to the printer limits (the saturation of Altın et al. eq. 8)."""
        return np.clip(pulse_width_us, self.min_pulse_us, self.max_pulse_us)

    @property
    def input_limits_um(self) -> tuple[float, float]:
        """Input limits ``(f_min, f_max)`` in µm that correspond to the pulse-width limits."""
        lo, hi = self.input_um(np.array([self.min_pulse_us, self.max_pulse_us]))
        return float(lo), float(hi)
