"""Between-layer controller: scans in, pulse-width maps out.

Holds the learning state of Afkhami et al. Fig. 1 (``f_l``, the last scan and so
``e_l``, ``Δe_l``) and applies a :class:`~silc_ros.laws.spectral_law.SpectralLaw`:

1. from the scan ``s_l`` and the previous scan, ``Δe_l = Δg_d - (s_l - s_{l-1})``
   and ``e_l = g_d(l) - s_l`` (Afkhami et al. eq. 3), formed in the frequency domain
   from one FFT of the scan (the previous scan's spectrum is kept); with a
   layer-dependent reference (``reference.layer_dependent``) ``Δg_d(l)``,
   ``g_d(l)`` and the next increment ``R = Δg_d(l+1)`` are taken every layer;
2. ``F_{l+1} = L_f F_l + L_e E_l + L_Δe ΔE_l + L_r R`` and one inverse FFT;
3. pulse width ``t_p = calibration⁻¹(f_{l+1})``, saturated to the printer
   limits (Altın et al. eq. 8) and rounded to float32 as it goes on the wire; the
   input the printer will really apply, ``f = calibration(t_p)``, becomes
   ``f_{l+1}`` for the next update.

``F_l`` is the spectrum of the applied input, so it is transformed every layer
(a forward FFT batched with the scan's): the applied input is not the law's
``f_{l+1}`` even where nothing clipped, the float32 pulse width of the wire
moves it by up to 6e-8 relative in every pixel, and keeping the law's spectrum
instead would change every map in its last float32 bits. Everything between
the FFTs is compiled (:mod:`silc_ros.laws.spectral_kernels` for a linear law,
:mod:`silc_ros.loop.update_kernels` for the scan and the calibration) and
equals the numpy formulation bit for bit. An update costs three real 2-D FFTs
(the README's "Speed" section has the ratios).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..laws.protocols import StatefulLaw, UpdateLaw
from ..laws.spectral_law import SpectralLaw
from ..model.calibration import PulseCalibration
from ..model.kernels import SpectralGrid
from ..model.references import Reference


def _update_kernels():
    """:mod:`~silc_ros.loop.update_kernels`, imported and warmed up when the first controller is built, with the
    linear laws' compiled loop (:func:`~silc_ros.laws.spectral_law.warm_up`); numba is not imported with
    this module."""
    from ..laws import spectral_law
    from . import update_kernels
    update_kernels.warm_up()
    spectral_law.warm_up()
    return update_kernels


@dataclass(frozen=True)
class UpdateInfo:
    """What one controller update reports."""

    layer: int
    update_ms: float
    saturated_fraction: float
    solver_iterations: int | None = None
    solver_residual: float | None = None


class LayerController:
    """Layer-to-layer learning controller over one update law.

    Parameters
    ----------
    law : UpdateLaw
        Learning filters on the nominal plant (:class:`~silc_ros.laws.protocols.UpdateLaw`).
    reference : Reference
        Desired increment per layer and film region.
    calibration : PulseCalibration
        Pulse width ↔ input map and printer limits.
    first_pulse_width_us : float or ndarray
        Pulse widths of layer 1 (before anything was learned).
    run_to_run : bool
        Altın et al.'s run-to-run mode: every iteration is printed on the same fresh
        substrate, so the "previous scan" stays the substrate scan and the layer
        error is the whole error of the iteration.
    """

    def __init__(self, law: UpdateLaw, reference: Reference, calibration: PulseCalibration,
                 first_pulse_width_us: float | np.ndarray, run_to_run: bool = False) -> None:
        self.law = law
        self.run_to_run = bool(run_to_run)
        self.reference = reference
        self.calibration = calibration
        self.grid = SpectralGrid(reference.shape)
        expected = (reference.shape[0], reference.shape[1] // 2 + 1)
        if law.input_filter.shape != expected:
            raise ValueError(f"law filters {law.input_filter.shape} do not match the grid {reference.shape}")
        self._reference_spectrum = self.grid.forward(reference.increment_nm)
        first = np.broadcast_to(np.asarray(first_pulse_width_us, dtype=float), reference.shape)
        self._first_pulse = self._to_wire(first)
        self._buffer = np.empty((2,) + reference.shape)  # scan and input, transformed in one call
        self._spectrum = np.empty(expected, dtype=np.complex128)   # F_{l+1}, overwritten by the inverse FFT
        self._scan_row, self._input_row = self._buffer[0], self._buffer[1]
        # the compiled calibration is the numpy one's arithmetic for alpha = 1.5 only (see update_kernels)
        self._compiled_wire = type(calibration) is PulseCalibration and calibration.exponent == 1.5
        self._unit_input_um = float(np.cbrt(calibration.reference_volume_fl))
        self._law_kind: tuple = (None, False, False)
        self._kernels = _update_kernels()
        self.layer = 0
        self._input_um: np.ndarray | None = None
        self.previous_scan_nm: np.ndarray | None = None
        self._previous_scan_spectrum: np.ndarray | None = None

    @property
    def input_um(self) -> np.ndarray | None:
        """The input ``f_l`` (µm) the printer applies to the next layer (``None`` before :meth:`start`)."""
        return self._input_um

    @input_um.setter
    def input_um(self, value: np.ndarray | None) -> None:
        self._input_um = None if value is None else np.array(value, dtype=float)
        if value is not None:
            self._buffer[1] = self._input_um

    @property
    def first_pulse_width_us(self) -> np.ndarray:
        """The layer-1 pulse-width map (float32, µs)."""
        return self._first_pulse.copy()

    def _to_wire(self, pulse_width_us: np.ndarray) -> np.ndarray:
        return self.calibration.saturate_us(pulse_width_us).astype(np.float32)

    def start(self, substrate_scan_nm: np.ndarray) -> np.ndarray:
        """Begin a job from the substrate scan; returns the pulse-width map of layer 1 (float32, µs)."""
        self._check_scan(substrate_scan_nm)
        self.layer = 0
        self.previous_scan_nm = np.asarray(substrate_scan_nm, dtype=np.float32).copy()
        self._previous_scan_spectrum = self.grid.forward(self.previous_scan_nm.astype(float))
        self.input_um = self.calibration.input_um(self._first_pulse)
        return self._first_pulse.copy()

    def _check_scan(self, scan_nm: np.ndarray) -> None:
        scan = np.asarray(scan_nm)
        if scan.shape != self.reference.shape:
            raise ValueError(f"scan has shape {scan.shape}, the controller grid is {self.reference.shape}")
        if not np.all(np.isfinite(scan)):
            raise ValueError("scan has NaN/Inf values")

    def update(self, scan_nm: np.ndarray) -> tuple[np.ndarray, UpdateInfo]:
        """Learn from the scan of the layer just printed; return the next pulse-width map (float32, µs)."""
        if self.input_um is None:
            raise RuntimeError("controller not started: call start(substrate_scan) first")
        begin = time.perf_counter()
        scan = np.ascontiguousarray(scan_nm, dtype=np.float32)
        if scan.shape != self.reference.shape:
            raise ValueError(f"scan has shape {scan.shape}, the controller grid is {self.reference.shape}")
        kept = np.empty(scan.shape, dtype=np.float32)
        if not self._kernels.take_scan(scan, self._scan_row, kept):
            raise ValueError("scan has NaN/Inf values")
        layer = self.layer + 1
        scan_spectrum, input_spectrum = self.grid.forward(self._buffer)
        desired_total = self.reference.layer_dependent and not self.run_to_run    # g_d(l) given as such
        if desired_total:
            increment, total, reference = self.grid.forward(np.stack([self.reference.increment_at(layer),
                                                                      self.reference.total_nm(layer),
                                                                      self.reference.increment_at(layer + 1)]))
            scale = 1
        else:
            reference = increment = total = self._reference_spectrum
            scale = 1 if self.run_to_run else layer
        linear, stateful = self._kind()
        if linear:
            spectrum = self.law.apply_to_scan(input_spectrum, scan_spectrum, self._previous_scan_spectrum,
                                              increment, total, reference, scale, out=self._spectrum)
            next_input = self.grid.inverse(spectrum)
        else:
            total_error = (total if desired_total else scale * total) - scan_spectrum
            layer_error = increment - (scan_spectrum - self._previous_scan_spectrum)
            next_input = self.law.next_input(self.grid, input_spectrum, total_error, layer_error, reference)
        pulse, clipped = self._wire(next_input)
        if not self.run_to_run:
            self.previous_scan_nm = kept
            self._previous_scan_spectrum = scan_spectrum
        self.layer = layer
        saturated = clipped / next_input.size
        elapsed_ms = 1e3 * (time.perf_counter() - begin)
        # iterative laws (constrained SILC-MPC) report their last solve; linear laws have none
        if stateful:
            return pulse, UpdateInfo(layer, elapsed_ms, saturated, self.law.last_iterations, self.law.last_residual)
        return pulse, UpdateInfo(layer, elapsed_ms, saturated)

    def _kind(self) -> tuple[bool, bool]:
        """Whether the law is linear (:class:`SpectralLaw`) and whether it has state (:class:`StatefulLaw`).

        Cached per law object: a ``runtime_checkable`` protocol's ``isinstance`` costs more than an FFT at
        100 × 100.
        """
        if self._law_kind[0] is not self.law:
            self._law_kind = (self.law, isinstance(self.law, SpectralLaw), isinstance(self.law, StatefulLaw))
        return self._law_kind[1], self._law_kind[2]

    def _wire(self, next_input: np.ndarray) -> tuple[np.ndarray, int]:
        """The float32 pulse widths of ``next_input`` and the count of clipped pixels; the applied input becomes
        ``input_um`` (and the input row of the forward transform's buffer)."""
        cal = self.calibration
        if self._compiled_wire:
            pulse = np.empty(next_input.shape, dtype=np.float32)
            applied = np.empty(next_input.shape)
            clipped = self._kernels.wire_pulse(np.ascontiguousarray(next_input), cal.reference_pulse_us,
                                               self._unit_input_um, cal.min_pulse_us, cal.max_pulse_us, pulse,
                                               applied, self._input_row)
            self._input_um = applied
            return pulse, int(clipped)
        wanted = cal.pulse_width_us(next_input)
        pulse = self._to_wire(wanted)
        clipped = np.count_nonzero((next_input < 0) | (wanted > cal.max_pulse_us) | (wanted < cal.min_pulse_us))
        self.input_um = cal.input_um(pulse)
        return pulse, int(clipped)

    def state(self) -> dict:
        """Checkpointable learning state (everything needed to continue bit for bit)."""
        return {"layer": self.layer, "input_um": None if self.input_um is None else self.input_um.copy(),
                "previous_scan_nm": None if self.previous_scan_nm is None else self.previous_scan_nm.copy()}

    def restore(self, layer: int, input_um: np.ndarray, previous_scan_nm: np.ndarray) -> None:
        """Continue from a checkpoint taken with :meth:`state`."""
        self._check_scan(previous_scan_nm)
        self.layer = int(layer)
        self.input_um = input_um
        self.previous_scan_nm = np.asarray(previous_scan_nm, dtype=np.float32).copy()
        self._previous_scan_spectrum = self.grid.forward(self.previous_scan_nm.astype(float))
