"""The printer and its data: calibration, droplet kernels, the LPV plant, references, patterns, metrics."""

from .. import lazy_exports

#: What the docs' examples use: ``from silc_ros.model import NAME``.
_WHERE = {name: module for module, names in {
    "calibration": ("PulseCalibration",),
    "kernels": ("gaussian_kernel", "kernel_transfer"),
    "plant": ("NOISE_MODES", "EjetPrinter", "PrinterConfig"),
    "references": ("Reference", "flat_film"),
    "patterns": ("PATTERNS", "film_error_weights", "heightmap_reference", "job_reference", "load_heightmap",
                 "pattern_reference", "ring", "square_pad", "staircase", "stopping_staircase",
                 "with_keep_out"),
    "metrics": ("LayerMetrics", "compute_layer_metrics"),
}.items() for name in names}
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
