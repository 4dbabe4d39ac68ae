"""Headless layer-by-layer simulation: the cell's loop without ROS.

The loop mirrors the ROS cell message for message: the printer scans the
substrate (layer 0), the controller answers with the layer-1 map; then for
each layer the printer prints the float32 pulse-width map, scans (float32),
and the controller learns from the scan. Because the same float32 arrays
cross the same functions, a cell bag and ``silc-sim`` agree to float32
rounding for the same test and seed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..laws.presets import ControllerDesign
from ..model.kernels import kernel_transfer
from ..model.metrics import LayerMetrics, compute_layer_metrics
from ..model.plant import EjetPrinter, PrinterConfig
from ..model.references import Reference, flat_film
from .controller import LayerController, UpdateInfo

#: Mean thickness of the first layer from "conventional pre-prints" (Afkhami et al. Sec. 4), nm, for a 150 nm increment.
FIRST_LAYER_TARGET_NM = 130.0
NOMINAL_INCREMENT_NM = 150.0


def preprint_pulse_width_us(config: PrinterConfig, increment_nm: float | np.ndarray = NOMINAL_INCREMENT_NM
                            ) -> float | np.ndarray:
    """Pulse width (scalar or map) of the first layer, from "conventional pre-prints".

    Pre-prints measure the true mean gain, repetitive model error included, and
    aim at 130 nm per 150 nm of desired increment (Afkhami et al. Sec. 4):
    ``f = (130/150) Δg_d / (Σ h0 · (1 + repetitive_error) + Σ kernel_offset)``; 0 where nothing is
    to be printed.
    """
    gain = float(np.sum(config.kernel)) * (1.0 + config.repetitive_error)
    if config.kernel_offset is not None:
        gain += float(np.sum(config.kernel_offset))
    target = FIRST_LAYER_TARGET_NM / NOMINAL_INCREMENT_NM * np.asarray(increment_nm, dtype=float)
    pulse = config.calibration.pulse_width_us(target / gain)
    return float(pulse) if pulse.ndim == 0 else pulse


def design_law(design: ControllerDesign, config: PrinterConfig):
    """The learning law of ``design`` on the printer's nominal kernel ``h0`` (built once per design)."""
    return design.build_law(kernel_transfer(config.kernel, config.shape))


def build_controller(design: ControllerDesign, config: PrinterConfig, reference: Reference,
                     first_pulse_width_us: float | None = None, law=None) -> LayerController:
    """Controller for ``design`` (its ``law`` if already designed); layer 1 defaults to the pre-print."""
    first = preprint_pulse_width_us(config, reference.increment_at(1)) if first_pulse_width_us is None \
        else first_pulse_width_us
    return LayerController(design_law(design, config) if law is None else law, reference, config.calibration,
                           first, run_to_run=config.run_to_run)


@dataclass
class SimulationResult:
    """Per-layer metrics and the final state of one simulated job."""

    config: dict
    metrics: list[LayerMetrics] = field(default_factory=list)
    scans_nm: list[np.ndarray] = field(default_factory=list)
    pulse_widths_us: list[np.ndarray] = field(default_factory=list)
    solver: list[dict] = field(default_factory=list)
    initial_scan_nm: np.ndarray | None = None      # the scan before layer 1 (kept with keep_maps)

    def series(self, name: str) -> np.ndarray:
        return np.array([getattr(m, name) for m in self.metrics])

    def as_dict(self) -> dict:
        """JSON form; iterative laws add ``solver_iterations`` and ``solver_residual`` to each layer."""
        layers = [m.as_dict() for m in self.metrics]
        for row, solver in zip(layers, self.solver):
            row.update(solver)
        return {"config": self.config, "layers": layers}


def simulate(design: ControllerDesign, config: PrinterConfig | None = None, layers: int = 25,
             reference: Reference | None = None, first_pulse_width_us: float | None = None,
             keep_maps: bool = False, progress: Callable[[LayerMetrics, UpdateInfo], None] | None = None,
             design_config: PrinterConfig | None = None) -> SimulationResult:
    """Print ``layers`` layers under ``design`` and return the per-layer metrics.

    ``progress(metrics, update_info)`` is called after every layer. ``design_config`` is the printer the
    controller believes in (kernel, calibration, repetitive error for the pre-print; an identified model's
    :meth:`~silc_ros.ident.IdentifiedModel.nominal_config`); default ``config``, the true printer's nominal one.
    """
    if layers < 1:
        raise ValueError("layers must be at least 1")
    config = config or PrinterConfig()
    reference = reference or flat_film(config.shape)
    printer = EjetPrinter(config)
    controller = build_controller(design, design_config or config, reference, first_pulse_width_us)
    result = SimulationResult({"design": design.as_dict(), "printer": config.as_dict(), "layers": layers,
                               **({"design_printer": design_config.as_dict()} if design_config else {}),
                               "seed": config.seed,
                               "first_pulse_width_us": float(np.mean(controller.first_pulse_width_us))})
    previous_scan = printer.scan()
    if keep_maps:
        result.initial_scan_nm = previous_scan
    pulse = controller.start(previous_scan)
    for _ in range(layers):
        printed = printer.print_layer(pulse)
        scan = printer.scan()
        if keep_maps:
            result.pulse_widths_us.append(pulse)
            result.scans_nm.append(scan)
        pulse, info = controller.update(scan)
        metrics = compute_layer_metrics(reference, printed.layer, previous_scan, scan, printed.model_uncertainty,
                                        info.update_ms, run_to_run=config.run_to_run)
        result.metrics.append(metrics)
        if info.solver_iterations is not None:
            result.solver.append({"solver_iterations": int(info.solver_iterations),
                                  "solver_residual": float(info.solver_residual)})
        if progress:
            progress(metrics, info)
        if not config.run_to_run:
            previous_scan = scan
    return result
