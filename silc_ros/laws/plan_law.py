"""A "law" that learns nothing: it replays given input maps, one per layer (a calibration job).

The calibration job of docs/identification.md prints a plan of pulse-width maps; run by the controller
like any law, it is recorded like any job (bags with maps and scans, checkpoints, restarts). The law
finds the layer it is at from the input the controller applied last: the plan's maps are distinct
(random draws, distinct uniform pulses), so the nearest one in the l2 norm of the spectrum is the layer
just printed, and the next map is returned. It keeps no state, so a restarted controller continues the
plan from its restored input.
"""
from __future__ import annotations

import numpy as np

from ..model.calibration import PulseCalibration
from ..model.kernels import SpectralGrid

__all__ = ["PlanLaw"]


class PlanLaw:
    """Replays ``pulse_width_us`` ``(L, M, N)`` (µs) through ``calibration``; layer 1 is the first map."""

    name = "calibration_plan"

    def __init__(self, pulse_width_us: np.ndarray, calibration: PulseCalibration) -> None:
        maps = np.asarray(pulse_width_us, dtype=np.float32)
        if maps.ndim != 3 or maps.shape[0] < 1:
            raise ValueError(f"a plan holds (layers, rows, cols) maps, got shape {maps.shape}")
        self.pulse_width_us = maps
        self.calibration = calibration
        grid = SpectralGrid(maps.shape[1:])
        # the inputs the controller will have applied: the saturated float32 maps through the calibration
        self._inputs = calibration.input_um(calibration.saturate_us(maps).astype(np.float32))
        self._spectra = grid.forward(self._inputs)
        self.input_filter = np.zeros(self._spectra.shape[1:])

    @property
    def parameters(self) -> dict:
        return {"layers": int(self.pulse_width_us.shape[0])}

    @property
    def first_pulse_width_us(self) -> np.ndarray:
        return self.pulse_width_us[0]

    def with_error_units(self, error_unit_nm: float) -> "PlanLaw":
        return self

    def layer_of(self, input_spectrum: np.ndarray) -> int:
        """The plan layer (1-based) whose input is nearest to ``input_spectrum``."""
        distance = np.sum(np.abs(self._spectra - np.asarray(input_spectrum)[None]) ** 2, axis=(1, 2))
        return int(np.argmin(distance)) + 1

    def next_input(self, grid: SpectralGrid, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
                   layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> np.ndarray:
        """The input of the plan's next layer (the last one again after the plan's end)."""
        layer = min(self.layer_of(input_spectrum) + 1, self.pulse_width_us.shape[0])
        return self._inputs[layer - 1].astype(float)
