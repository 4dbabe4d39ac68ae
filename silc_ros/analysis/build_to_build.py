"""Build-to-build convergence of the combined (layer-to-layer + build-to-build) law, per spatial frequency.

On an LTI plant (``κ = 0``, no active bound) every spatial frequency is
independent. With ``G_m`` the learner's model (B2) on the nominal ``H0``,
``G_p`` the same closed loop on the true plant ``H_p`` and ``K`` of (B4), the
estimate of (B5) obeys, for a constant gain ``γ`` and a repeatable error ``d``
(``e^k = d - G_p U^k``, ``U^k = K d̂_{k-1}``, ``d̂_0 = 0``)::

    d̂_k = T d̂_{k-1} + γ d,     T(ω) = (1 - γ) I + γ (G_m - G_p) K            (B7)

an ``L x L`` matrix per frequency. The build-to-build factor of frequency ``ω``
is ``ρ(T(ω))``: the corrections and the errors converge geometrically at that
rate iff ``ρ(T) < 1``, to ``d̂_∞ = γ (I - T)^{-1} d`` and
``e_∞ = d - G_p K d̂_∞``. On the exact model (``G_p = G_m``) ``T = (1 - γ) I``:
``γ = 1`` converges in one build, ``0 < γ < 2`` converges, ``γ > 2`` diverges.
Error increments propagate as ``e^{k+1} - e^k = -G_p K (d̂_k - d̂_{k-1})`` with
``d̂_k - d̂_{k-1} = T (d̂_{k-1} - d̂_{k-2})`` (B8), so the whole sequence of
per-frequency errors is predicted from build 1 (:func:`predict_errors`).
With ``γ_k = 1/k`` (the default) ``d̂_k`` is the mean of the builds' observations;
on the exact model it converges at build 2 and on a mismatched one as a mean of
a geometric sequence (no fixed factor; the analysis uses constant ``γ``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..laws.build_to_build import (
    COST_UNIT_NM,
    BuildToBuildOptions,
    closed_loop_response,
    law_filters,
    learning_matrix,
    toeplitz_lower,
)
from ..model.kernels import kernel_transfer
from ..model.plant import PrinterConfig


def lti_plant_transfer(config: PrinterConfig) -> np.ndarray:
    """``H_p``: the printer's kernel with its repetitive error (and offset), as an LTI transfer (nm/µm)."""
    kernel = np.asarray(config.kernel, dtype=float) * (1.0 + config.repetitive_error)
    if config.kernel_offset is not None:
        kernel = kernel + config.kernel_offset
    return kernel_transfer(kernel, config.shape)


@dataclass(frozen=True, eq=False)
class BuildToBuildOperators:
    """``K``, ``G_m``, ``G_p`` (µm per µm) and ``T`` of (B7) per frequency (shape ``spectrum + (L, L)``)."""

    learning: np.ndarray
    model: np.ndarray
    plant: np.ndarray
    factor_matrix: np.ndarray
    gain: float

    @property
    def factor(self) -> np.ndarray:
        """``ρ(T(ω))`` per frequency: the predicted build-to-build convergence factor."""
        return np.max(np.abs(np.linalg.eigvals(self.factor_matrix)), axis=-1)

    def converges(self) -> bool:
        return bool(np.all(self.factor < 1.0))


def build_operators(law, model_transfer: np.ndarray, plant_transfer: np.ndarray, layers: int,
                    options: BuildToBuildOptions) -> BuildToBuildOperators:
    """The matrices of (B7) for a law (nm errors), the learner's model and the true LTI plant.

    ``options.gain`` must be a constant ``γ`` (the analysis of a fixed-factor iteration).
    """
    if options.gain is None:
        raise ValueError("the factor analysis needs a constant gain γ (BuildToBuildOptions(gain=...))")
    filters = law_filters(law)
    model = toeplitz_lower(closed_loop_response(model_transfer, filters, layers) / COST_UNIT_NM)
    plant = toeplitz_lower(closed_loop_response(plant_transfer, filters, layers) / COST_UNIT_NM)
    learning = learning_matrix(model, options)
    gain = float(options.gain)
    factor = (1.0 - gain) * np.eye(layers) + gain * (model - plant) @ learning
    return BuildToBuildOperators(learning, model, plant, factor, gain)


def predict_errors(operators: BuildToBuildOperators, first_build_errors_nm: np.ndarray, builds: int) -> np.ndarray:
    """Per-frequency total-error spectra (nm) of builds ``1..builds`` from build 1's (B7)-(B8).

    Parameters
    ----------
    first_build_errors_nm : ndarray, shape ``(L,) + spectrum``
        ``rfft2`` of the total errors ``e^1_l`` of the first (uncorrected) build: the repeatable ``d``.
    """
    d = np.moveaxis(np.asarray(first_build_errors_nm), 0, -1) / COST_UNIT_NM      # spectrum + (L,)
    estimate = np.zeros_like(d)
    out = []
    for _ in range(builds):
        correction = np.einsum("...ij,...j->...i", operators.learning, estimate)
        errors = d - np.einsum("...ij,...j->...i", operators.plant, correction)
        out.append(np.moveaxis(errors, -1, 0) * COST_UNIT_NM)
        observed = errors + np.einsum("...ij,...j->...i", operators.model, correction)
        estimate = estimate + operators.gain * (observed - estimate)
    return np.array(out)


def increment_ratios(error_spectra: np.ndarray) -> np.ndarray:
    """``‖E^{k+1}(ω) - E^k(ω)‖ / ‖E^k(ω) - E^{k-1}(ω)‖`` over the layers, per frequency, ``k = 2..K-1``.

    The measured build-to-build factor of each frequency (tends to ``ρ(T(ω))``).
    """
    steps = np.linalg.norm(np.diff(np.asarray(error_spectra), axis=0), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return steps[1:] / steps[:-1]
