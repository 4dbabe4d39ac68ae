"""Layer-to-layer update laws in the frequency domain.

Every law of this package (NO-SILC, HO-SILC, receding-horizon SILC-MPC) is,
on the nominal plant ``H0``, a linear map of the last layer's data:

    F_{l+1}(u,v) = L_f F_l + L_e E_l + L_Δe ΔE_l + L_r R          (Afkhami et al. eq. 6b)

with ``F, E, ΔE, R`` the 2-D DFTs of the input ``f_l`` (µm), the total error
``e_l`` (nm), the layer error ``Δe_l`` (nm) and the desired layer increment
``r = Δg_d`` (nm). ``L_r`` is zero for NO-SILC and HO-SILC; SILC-MPC's
forward prediction of future layers (Afkhami et al. eq. 13) gives it a feedforward
term. Filters are stored on the ``rfft2`` half spectrum.

:meth:`SpectralLaw.apply_to_scan` is the controller's path: it forms ``E_l`` and ``ΔE_l`` from the
spectra of the scans in the same compiled pass (:mod:`silc_ros.laws.spectral_kernels`), bit for bit
:meth:`SpectralLaw.apply` of the errors formed in numpy.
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

    def __post_init__(self) -> None:
        # the compiled loop takes a real L_f (every law's is: a function of |H0|²), one shape for all, C order
        filters = (self.input_filter, self.total_error_filter, self.layer_error_filter, self.reference_filter)
        compiled = np.isrealobj(self.input_filter) and np.ndim(self.input_filter) == 2 \
            and len({np.shape(f) for f in filters}) == 1
        object.__setattr__(self, "_compiled_filters", None if not compiled else (
            np.ascontiguousarray(self.input_filter, dtype=np.float64),
            *(_contiguous(f) for f in filters[1:])))
        # the compiled loop is loaded by warm_up() (a LayerController calls it when it is built), else at the
        # first update: a process that only designs a law (silc-cell checking a job's options) never loads numba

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

    def apply_to_scan(self, input_spectrum: np.ndarray, scan_spectrum: np.ndarray,
                      previous_scan_spectrum: np.ndarray, increment_spectrum: np.ndarray,
                      total_reference_spectrum: np.ndarray, next_reference_spectrum: np.ndarray,
                      total_scale: float = 1.0, out: np.ndarray | None = None) -> np.ndarray:
        """Next input spectrum from the spectra of the scans (one compiled pass, no temporaries).

        The errors of Afkhami et al. 2022 eq. (3) in the frequency domain,
        ``E_l = total_scale · G_d - S_l`` and ``ΔE_l = ΔG_d - (S_l - S_{l-1})``, go into :meth:`apply` with
        ``R = next_reference_spectrum``; the result equals ``apply(F, E, ΔE, R)`` bit for bit (numpy's
        complex products are fused multiply-adds on x86-64 with FMA, see :mod:`~silc_ros.laws.spectral_kernels`).

        Parameters
        ----------
        input_spectrum, scan_spectrum, previous_scan_spectrum : ndarray
            ``F_l``, ``S_l``, ``S_{l-1}`` on the half spectrum.
        increment_spectrum, total_reference_spectrum, next_reference_spectrum : ndarray
            ``ΔG_d(l)``, ``G_d`` (scaled by ``total_scale``: the layer count for a constant increment,
            ``1`` for a desired total given as such) and ``R = ΔG_d(l+1)``.
        total_scale : float
            Factor of ``total_reference_spectrum`` in ``E_l``.
        out : ndarray, optional
            Complex array of the spectrum's shape to write into.
        """
        shape = input_spectrum.shape
        if self._compiled_filters is None or shape != self.input_filter.shape:
            total = total_scale * total_reference_spectrum - scan_spectrum
            layer = increment_spectrum - (scan_spectrum - previous_scan_spectrum)
            return self.apply(input_spectrum, total, layer, next_reference_spectrum)
        if out is None:
            out = np.empty(shape, dtype=np.complex128)
        elif out.shape != shape or out.dtype != np.complex128 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous complex128 array of shape {shape}")
        loop = _LOOP[0] or _kernels().layer_spectrum      # (a law unpickled in another process)
        loop(*self._compiled_filters, _contiguous(input_spectrum), _contiguous(scan_spectrum),
             _contiguous(previous_scan_spectrum), _contiguous(increment_spectrum),
             _contiguous(total_reference_spectrum), _contiguous(next_reference_spectrum), float(total_scale), out)
        return out


def _contiguous(spectrum: np.ndarray) -> np.ndarray:
    """``spectrum`` as a C-contiguous complex128 array (itself when it is one, as the FFT's output is)."""
    if spectrum.dtype == np.complex128 and spectrum.flags.c_contiguous:
        return spectrum
    return np.ascontiguousarray(spectrum, dtype=np.complex128)


#: the compiled loop, once loaded (``_kernels``)
_LOOP: list = [None]


def _kernels():
    """:mod:`~silc_ros.laws.spectral_kernels`, imported and warmed up on first use (numba is not imported
    with this module: command lines that run no update start without it)."""
    from . import spectral_kernels
    spectral_kernels.warm_up()
    _LOOP[0] = spectral_kernels.layer_spectrum
    return spectral_kernels


def warm_up() -> None:
    """Load (or compile) the compiled loop of :meth:`SpectralLaw.next_input` now, not when a layer waits for it."""
    if _LOOP[0] is None:
        _kernels()
