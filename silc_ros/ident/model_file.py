"""The identified model file: what a lab's calibration prints determine, and where they came from.

One JSON document (``format = "silc-ros identified model"``, ``version = 1``), every number with its
unit in its key (docs/identification.md lists the fields):

- the repeatable kernel ``kernel_nm_per_um`` (nominal plus repetitive error, (I4)), its covariance and
  the 95 % confidence bound of (I7);
- the calibration law: ``reference_pulse_us`` and ``reference_volume_fl`` (conventions, see
  :mod:`.calibration_fit`), the identified ``exponent`` with its interval (I9), the pulse limits;
- the per-layer variation: every layer's kernel, the per-tap variance (I5) and the pooled relative
  variance (I6) with its interval;
- the interval bounds per tap (I8) with the fraction of per-layer kernels they are meant to cover;
- the residual scan noise, the fit residuals, the spreading the fit leaves (the LPV bias) and the
  provenance (files or bags and layers).

:class:`IdentifiedModel` checks all of it in ``__post_init__``; :func:`load_model` turns any defect of
a file into one :class:`~silc_ros.ident.errors.IdentificationError` sentence.
"""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..model.calibration import PulseCalibration
from .errors import IdentificationError

__all__ = ["IdentifiedModel", "load_model", "save_model", "MODEL_FORMAT", "MODEL_VERSION"]

MODEL_FORMAT = "silc-ros identified model"
MODEL_VERSION = 1

_ARRAYS = ("kernel_nm_per_um", "kernel_covariance_nm2_per_um2", "layer_kernels_nm_per_um",
           "tap_variance_nm2_per_um2", "estimation_variance_nm2_per_um2", "interval_lower_nm_per_um",
           "interval_upper_nm_per_um")


def _finite(name: str, value: Any) -> None:
    if not np.all(np.isfinite(value)):
        raise IdentificationError(f"model field {name} is not finite")


@dataclass(frozen=True, eq=False)
class IdentifiedModel:
    """An identified droplet model (units in every name; see the module docstring)."""

    grid_rows: int
    grid_cols: int
    kernel_nm_per_um: np.ndarray
    kernel_covariance_nm2_per_um2: np.ndarray
    kernel_confidence_bound_nm_per_um: float
    layer_kernels_nm_per_um: np.ndarray
    tap_variance_nm2_per_um2: np.ndarray
    estimation_variance_nm2_per_um2: np.ndarray
    relative_variance: float
    relative_variance_interval: tuple[float, float]
    interval_lower_nm_per_um: np.ndarray
    interval_upper_nm_per_um: np.ndarray
    interval_coverage: float
    reference_pulse_us: float
    reference_volume_fl: float
    exponent: float
    exponent_interval: tuple[float, float]
    min_pulse_us: float = 0.0
    max_pulse_us: float = 4000.0
    confidence_level: float = 0.95
    uniform_calibration: dict | None = None
    scan_noise_nm: float | None = None
    residual_rms_nm: tuple[float, ...] = ()
    spreading: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    version: int = MODEL_VERSION

    def __post_init__(self) -> None:
        if self.version != MODEL_VERSION:
            raise IdentificationError(f"model file version {self.version} is not {MODEL_VERSION} (this silc_ros)")
        for name in _ARRAYS:
            arr = np.asarray(getattr(self, name), dtype=float)
            _finite(name, arr)
            object.__setattr__(self, name, arr)
        kernel = self.kernel_nm_per_um
        if kernel.ndim != 2 or kernel.shape[0] % 2 == 0 or kernel.shape[1] % 2 == 0:
            raise IdentificationError(f"kernel_nm_per_um must be 2-D with odd sides, got shape {kernel.shape}")
        taps = kernel.size
        checks = {"kernel_covariance_nm2_per_um2": (taps, taps), "tap_variance_nm2_per_um2": kernel.shape,
                  "estimation_variance_nm2_per_um2": kernel.shape, "interval_lower_nm_per_um": kernel.shape,
                  "interval_upper_nm_per_um": kernel.shape}
        for name, shape in checks.items():
            if getattr(self, name).shape != tuple(shape):
                raise IdentificationError(f"{name} has shape {getattr(self, name).shape}, expected {tuple(shape)}")
        layers = self.layer_kernels_nm_per_um
        if layers.ndim != 3 or layers.shape[1:] != kernel.shape or layers.shape[0] < 1:
            raise IdentificationError(f"layer_kernels_nm_per_um must be (layers,) + {kernel.shape}, got {layers.shape}")
        if np.any(self.interval_lower_nm_per_um > self.interval_upper_nm_per_um):
            raise IdentificationError("interval_lower_nm_per_um exceeds interval_upper_nm_per_um at some tap")
        if kernel.sum() <= 0:
            raise IdentificationError("the identified kernel has no positive gain (sum of taps)")
        if self.grid_rows < kernel.shape[0] or self.grid_cols < kernel.shape[1]:
            raise IdentificationError(f"grid {self.grid_rows}x{self.grid_cols} smaller than the kernel {kernel.shape}")
        for name in ("kernel_confidence_bound_nm_per_um", "relative_variance"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value >= 0):
                raise IdentificationError(f"{name} must be finite and >= 0, got {value!r}")
        for name in ("interval_coverage", "confidence_level"):
            if not 0 < float(getattr(self, name)) < 1:
                raise IdentificationError(f"{name} must be in (0, 1), got {getattr(self, name)!r}")
        if self.scan_noise_nm is not None and not (np.isfinite(self.scan_noise_nm) and self.scan_noise_nm >= 0):
            raise IdentificationError(f"scan_noise_nm must be finite and >= 0, got {self.scan_noise_nm!r}")
        object.__setattr__(self, "relative_variance_interval", tuple(float(v) for v in self.relative_variance_interval))
        object.__setattr__(self, "exponent_interval", tuple(float(v) for v in self.exponent_interval))
        object.__setattr__(self, "residual_rms_nm", tuple(float(v) for v in self.residual_rms_nm))
        try:
            PulseCalibration(reference_pulse_us=float(self.reference_pulse_us),
                             reference_volume_fl=float(self.reference_volume_fl), exponent=float(self.exponent),
                             min_pulse_us=float(self.min_pulse_us), max_pulse_us=float(self.max_pulse_us))
        except ValueError as exc:
            raise IdentificationError(f"calibration of the model: {exc}") from None

    # -- what the laws and the analysis use ---------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.grid_rows), int(self.grid_cols))

    @property
    def calibration(self) -> PulseCalibration:
        """The identified calibration law (exponent; reference pulse and volume as stated; pulse limits)."""
        return PulseCalibration(reference_pulse_us=float(self.reference_pulse_us),
                                reference_volume_fl=float(self.reference_volume_fl), exponent=float(self.exponent),
                                min_pulse_us=float(self.min_pulse_us), max_pulse_us=float(self.max_pulse_us))

    @property
    def design_kernel_nm_per_um(self) -> np.ndarray:
        """The kernel every law is designed on: the repeatable kernel with its negative taps set to 0
        (material is only ever added; estimates of the outer taps can fall below 0)."""
        return np.maximum(self.kernel_nm_per_um, 0.0)

    def interval_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds centred on :attr:`design_kernel_nm_per_um` that contain (I8): the radius of a clipped tap
        grows by what the clipping moved its centre."""
        centre = self.design_kernel_nm_per_um
        radius = 0.5 * (self.interval_upper_nm_per_um - self.interval_lower_nm_per_um) \
            + np.abs(centre - 0.5 * (self.interval_upper_nm_per_um + self.interval_lower_nm_per_um))
        return centre - radius, centre + radius

    def nominal_config(self, base):
        """``base`` (a :class:`~silc_ros.model.plant.PrinterConfig`: grid, seed) with this model's design kernel
        and calibration and no separate repetitive error (the repeatable kernel includes it): the printer a
        controller designed from this model believes in (laws, pre-print pulse, input bounds)."""
        return base.with_(kernel=self.design_kernel_nm_per_um, calibration=self.calibration, repetitive_error=0.0,
                          kernel_offset=None)

    @property
    def increment_at_reference_nm(self) -> float:
        """Mean layer increment of a uniform layer at the reference pulse, ``Σ ĥ · V_ref^{1/3}`` (nm)."""
        return float(self.kernel_nm_per_um.sum() * np.cbrt(self.reference_volume_fl))

    @property
    def relative_confidence_bound(self) -> float:
        """(I7) relative to ``‖ĥ‖_F``."""
        return float(self.kernel_confidence_bound_nm_per_um / np.linalg.norm(self.kernel_nm_per_um))

    def summary(self) -> str:
        """A few lines a person reads (silc-ident prints them)."""
        lo, hi = self.exponent_interval
        vlo, vhi = self.relative_variance_interval
        rows = [f"repeatable kernel {self.kernel_nm_per_um.shape[0]}x{self.kernel_nm_per_um.shape[1]}: sum "
                f"{self.kernel_nm_per_um.sum():.4g} nm/µm, peak {self.kernel_nm_per_um.max():.4g} nm/µm, "
                f"{self.confidence_level:.0%} bound ‖ĥ - h̄‖_F ≤ {self.kernel_confidence_bound_nm_per_um:.3g} nm/µm "
                f"({self.relative_confidence_bound:.1%}) from {self.layer_kernels_nm_per_um.shape[0]} layers",
                f"calibration: V = {self.reference_volume_fl:g} fL · (t_p / {self.reference_pulse_us:g} µs)^α, "
                f"α = {self.exponent:.4f} [{lo:.4f}, {hi:.4f}]; uniform layer at {self.reference_pulse_us:g} µs: "
                f"{self.increment_at_reference_nm:.4g} nm",
                f"per-layer variation: relative variance {self.relative_variance:.4f} per tap [{vlo:.4f}, {vhi:.4f}] "
                f"(std {np.sqrt(self.relative_variance):.1%} of each tap)",
                f"interval bounds for {self.interval_coverage:.0%} of per-layer kernels: r_int = "
                f"{0.5 * np.sum(self.interval_upper_nm_per_um - self.interval_lower_nm_per_um):.4g} nm/µm",
                "scan noise: " + ("unknown (no consecutive layers)" if self.scan_noise_nm is None
                                  else f"{self.scan_noise_nm:.3g} nm per scan")
                + f"; fit residual {np.median(self.residual_rms_nm):.3g} nm RMS (median of layers)"]
        if self.spreading:
            rows.append("spreading bias: " + self.spreading.get("summary", ""))
        if self.uniform_calibration:
            u = self.uniform_calibration
            rows.append(f"uniform layers ({u['layers']}): α = {u['exponent']:.4f} "
                        f"[{u['exponent_interval'][0]:.4f}, {u['exponent_interval'][1]:.4f}] (I10)")
        return "\n".join(rows)

    # -- the file -----------------------------------------------------------------------------
    def as_dict(self) -> dict:
        out: dict[str, Any] = {"format": MODEL_FORMAT}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.tolist() if isinstance(value, np.ndarray) else (
                list(value) if isinstance(value, tuple) else value)
        return out

    @classmethod
    def from_dict(cls, data: dict, source: str = "model") -> "IdentifiedModel":
        if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
            raise IdentificationError(f"{source} is not a {MODEL_FORMAT} file (no \"format\": \"{MODEL_FORMAT}\")")
        names = {f.name for f in fields(cls)}
        missing = [f.name for f in fields(cls) if f.name not in data and f.default is MISSING
                   and f.default_factory is MISSING]
        if missing:
            raise IdentificationError(f"{source} lacks the fields {', '.join(missing)}")
        kwargs = {k: v for k, v in data.items() if k in names}
        try:
            return cls(**kwargs)
        except TypeError as exc:
            raise IdentificationError(f"{source}: {exc}") from None
        except (ValueError, IndexError) as exc:
            raise IdentificationError(f"{source}: {exc}") from None


def save_model(model: IdentifiedModel, path: str | os.PathLike[str]) -> Path:
    """Write ``model`` as JSON atomically (temporary file, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(model.as_dict(), indent=1, allow_nan=False)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_model(path: str | os.PathLike[str]) -> IdentifiedModel:
    """Read a model file; any defect is one :class:`IdentificationError` sentence naming the file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise IdentificationError(f"cannot read model file {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise IdentificationError(f"model file {path} is not JSON: {exc}") from None
    return IdentifiedModel.from_dict(data, str(path))
