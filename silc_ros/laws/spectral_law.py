"""Layer-to-layer update laws in the frequency domain.

Every law of this package (NO-SILC, HO-SILC, receding-horizon SILC-MPC) is,
on the nominal plant ``H0``, a linear map of the last layer's data:

    F_{l+1}(u,v) = L_f F_l + L_e E_l + L_Δe ΔE_l + L_r R          (seed A eq. 6b)

with ``F, E, ΔE, R`` the 2-D DFTs of the input ``f_l`` (µm), the total error
``e_l`` (nm), the layer error ``Δe_l`` (nm) and the desired layer increment
``r = Δg_d`` (nm). ``L_r`` is zero for NO-SILC and HO-SILC; SILC-MPC's
forward prediction of future layers (seed A eq. 13) gives it a feedforward
term. Filters are stored on the ``rfft2`` half spectrum.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class SpectralLaw:
    """Frequency-domain learning filters of one update law.

    Attributes
    ----------
    name : str
        Human-readable law name, e.g. ``"ho_silc"``.
    input_filter, total_error_filter, layer_error_filter, reference_filter : ndarray
        ``L_f``, ``L_e``, ``L_Δe`` and ``L_r`` on the half spectrum, complex.
    parameters : dict
        The weights the filters were built from (recorded in bags and JSON).
    """

    name: str
    input_filter: np.ndarray
    total_error_filter: np.ndarray
    layer_error_filter: np.ndarray
    reference_filter: np.ndarray
    parameters: dict = field(default_factory=dict)

    def with_error_units(self, error_unit_nm: float) -> "SpectralLaw":
        """The same law fed with errors in nm when it was designed for errors in units of ``error_unit_nm``.

        A law designed on the normalised plant ``H0 / γ`` (errors counted in
        units of ``γ`` nm) acts on nm errors through ``L_e / γ``, ``L_Δe / γ``
        and ``L_r / γ``; ``L_f`` is unchanged.
        """
        scale = 1.0 / float(error_unit_nm)
        return SpectralLaw(self.name, self.input_filter, self.total_error_filter * scale,
                           self.layer_error_filter * scale, self.reference_filter * scale,
                           {**self.parameters, "error_unit_nm": float(error_unit_nm)})

    def next_input(self, grid, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
                   layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> np.ndarray:
        """Next input map ``f_{l+1}`` (µm) on ``grid`` (a :class:`~silc_ros.model.kernels.SpectralGrid`).

        This is the interface :class:`~silc_ros.loop.controller.LayerController` calls; nonlinear
        laws (e.g. constrained SILC-MPC) implement the same method.
        """
        return grid.inverse(self.apply(input_spectrum, total_error_spectrum, layer_error_spectrum,
                                       reference_spectrum))

    def apply(self, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
              layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> np.ndarray:
        """Next input spectrum ``F_{l+1}`` from the spectra of ``f_l, e_l, Δe_l, r``."""
        return (self.input_filter * input_spectrum
                + self.total_error_filter * total_error_spectrum
                + self.layer_error_filter * layer_error_spectrum
                + self.reference_filter * reference_spectrum)
