"""A calibration plan: the pulse-width maps of a calibration job, layer by layer.

What the identification needs, around the lab's working point ``t_w`` (µs):

- ``random_layers`` layers of independent pulse widths per pixel, uniform in ``t_w (1 ± spread)``:
  white inputs make the normal equations (I3) well conditioned for any kernel support, and a
  fresh draw every layer keeps one layer's topography from repeating in the next;
- uniform layers at the pulse widths ``uniform_pulses_us`` (for example ``0.5 t_w, t_w, 2 t_w``):
  the calibration check (I10) over a wider range.

The random layers come first (they identify the kernel on the smoothest films). A plan is a
``.npz`` file: ``pulse_width_us`` ``(L, M, N)`` float32 and ``plan_json`` (the parameters and each
layer's kind), written by ``silc-ident --plan`` and replayed by the controller's ``calibration_plan``
parameter (``silc-cell --calibration-job``).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import IdentificationError

__all__ = ["CalibrationPlan", "make_plan", "load_plan", "save_plan", "PLAN_FORMAT"]

PLAN_FORMAT = "silc-ros calibration plan"


@dataclass(frozen=True, eq=False)
class CalibrationPlan:
    """Pulse-width maps ``(L, M, N)`` in µs and each layer's kind (``"random"`` or ``"uniform"``)."""

    pulse_width_us: np.ndarray
    kinds: tuple[str, ...]
    parameters: dict

    def __post_init__(self) -> None:
        maps = np.asarray(self.pulse_width_us, dtype=np.float32)
        if maps.ndim != 3 or maps.shape[0] < 1:
            raise IdentificationError(f"a plan holds (layers, rows, cols) maps, got shape {maps.shape}")
        if not np.all(np.isfinite(maps)) or np.any(maps < 0):
            raise IdentificationError("a plan's pulse widths must be finite and >= 0")
        if len(self.kinds) != maps.shape[0] or not set(self.kinds) <= {"random", "uniform"}:
            raise IdentificationError(f"a plan needs one kind (random/uniform) per layer, got {self.kinds!r}")
        object.__setattr__(self, "pulse_width_us", maps)
        object.__setattr__(self, "kinds", tuple(self.kinds))

    @property
    def layers(self) -> int:
        return int(self.pulse_width_us.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.pulse_width_us.shape[1:])

    def map_for(self, layer: int) -> np.ndarray:
        """The map of layer ``layer`` (1-based, as the cell numbers layers)."""
        if not 1 <= layer <= self.layers:
            raise IdentificationError(f"the plan has layers 1..{self.layers}, not {layer}")
        return self.pulse_width_us[layer - 1]


def make_plan(shape: tuple[int, int], *, random_layers: int = 8, uniform_pulses_us: tuple[float, ...] = (500.0, 2000.0),
              working_pulse_us: float = 1000.0, spread: float = 0.3, seed: int = 0,
              max_pulse_us: float = 4000.0) -> CalibrationPlan:
    """The plan of the module docstring (``spread`` is the relative half-width of the random pulses)."""
    rows, cols = shape
    if rows < 1 or cols < 1:
        raise IdentificationError(f"grid must be positive, got {rows}x{cols}")
    if random_layers < 2:
        raise IdentificationError(f"a plan needs >= 2 random layers (kernel and its variation), got {random_layers}")
    if not 0 < spread < 1:
        raise IdentificationError(f"spread must be in (0, 1), got {spread!r}")
    if not 0 < working_pulse_us * (1 + spread) <= max_pulse_us:
        raise IdentificationError(f"working pulse {working_pulse_us:g} µs ± {spread:.0%} exceeds the limit "
                                  f"{max_pulse_us:g} µs")
    if any(not 0 < p <= max_pulse_us for p in uniform_pulses_us):
        raise IdentificationError(f"uniform pulses must be in (0, {max_pulse_us:g}] µs, got {list(uniform_pulses_us)}")
    rng = np.random.default_rng([seed, rows, cols])
    random = working_pulse_us * (1.0 + spread * rng.uniform(-1.0, 1.0, (random_layers, rows, cols)))
    uniform = np.stack([np.full((rows, cols), p) for p in uniform_pulses_us]) if uniform_pulses_us else \
        np.zeros((0, rows, cols))
    parameters = {"format": PLAN_FORMAT, "rows": rows, "cols": cols, "random_layers": random_layers,
                  "uniform_pulses_us": [float(p) for p in uniform_pulses_us], "working_pulse_us": working_pulse_us,
                  "spread": spread, "seed": seed, "max_pulse_us": max_pulse_us}
    return CalibrationPlan(np.concatenate([random, uniform]),
                           ("random",) * random_layers + ("uniform",) * len(uniform_pulses_us), parameters)


def save_plan(plan: CalibrationPlan, path: str | os.PathLike[str]) -> Path:
    """Write the plan as ``.npz`` (``pulse_width_us``, ``plan_json``)."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(plan.parameters, kinds=list(plan.kinds))
    np.savez_compressed(path, pulse_width_us=plan.pulse_width_us, plan_json=np.array(json.dumps(meta)))
    return path


def load_plan(path: str | os.PathLike[str]) -> CalibrationPlan:
    """Read a plan file; a defect is one :class:`IdentificationError` sentence."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            maps = data["pulse_width_us"]
            meta = json.loads(str(data["plan_json"]))
    except (OSError, KeyError, ValueError) as exc:
        raise IdentificationError(f"{path} is not a calibration plan (.npz from silc-ident --plan): {exc}") from None
    if meta.get("format") != PLAN_FORMAT:
        raise IdentificationError(f"{path} is not a {PLAN_FORMAT}")
    return CalibrationPlan(maps, tuple(meta.get("kinds", ())), meta)
