"""Bag replay as a regression check: compare a node's replayed outputs with the recorded ones, layer by layer.

No ROS here: :func:`compare_layers` takes the recorded and the replayed arrays by layer
(maps of a controller, scans of a printer) and returns a :class:`ReplayComparison` — the
largest absolute difference of every recorded layer, the first layer that differs by more
than the tolerance (or was not replayed), and the table ``silc-cell replay`` prints. The ROS
side (start the node from the bag's configuration, feed it the recorded inputs) is
:mod:`silc_ros.ros.replay`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..errors import ExitCode

#: What each node's outputs are, and their unit.
OUTPUTS = {"controller": ("pulse-width maps", "µs"), "printer": ("scans", "nm")}


def max_abs_difference(replayed: np.ndarray, recorded: np.ndarray) -> float:
    """``max |replayed - recorded|`` (float64); ``inf`` for another shape or NaN/Inf at other places."""
    a, b = np.asarray(replayed, dtype=float), np.asarray(recorded, dtype=float)
    if a.shape != b.shape:
        return math.inf
    finite_a, finite_b = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(finite_a, finite_b) or not np.array_equal(a[~finite_a], b[~finite_b], equal_nan=True):
        return math.inf
    return float(np.max(np.abs(a[finite_a] - b[finite_b]), initial=0.0))


@dataclass(frozen=True)
class LayerComparison:
    """One recorded output layer: its largest difference (``nan`` when it was not replayed)."""

    layer: int
    max_abs_diff: float

    @property
    def replayed(self) -> bool:
        return not math.isnan(self.max_abs_diff)

    def agrees(self, tol: float) -> bool:
        return self.replayed and self.max_abs_diff <= tol


@dataclass(frozen=True)
class ReplayComparison:
    """The per-layer comparison of one replay (see :func:`compare_layers`)."""

    node: str
    job_id: str
    tol: float
    layers: tuple[LayerComparison, ...]
    extra_layers: tuple[int, ...] = ()      # replayed outputs the bag has no record of (not compared)

    def __post_init__(self) -> None:
        if self.node not in OUTPUTS:
            raise ValueError(f"node must be one of {', '.join(OUTPUTS)}, got {self.node!r}")
        if not (self.tol >= 0 and math.isfinite(self.tol)):
            raise ValueError(f"the tolerance must be finite and >= 0, got {self.tol!r}")

    @property
    def diverging(self) -> tuple[int, ...]:
        """Layers that differ by more than the tolerance or were not replayed."""
        return tuple(c.layer for c in self.layers if not c.agrees(self.tol))

    @property
    def first_diverging(self) -> int | None:
        return self.diverging[0] if self.diverging else None

    @property
    def ok(self) -> bool:
        """Every recorded layer was replayed and agrees within the tolerance (and there was one)."""
        return bool(self.layers) and not self.diverging

    @property
    def exit_code(self) -> int:
        return ExitCode.OK if self.ok else ExitCode.FAILED

    def table(self) -> str:
        """The per-layer table and a last line with the verdict (what ``silc-cell replay`` prints)."""
        what, unit = OUTPUTS[self.node]
        width = len(f"max |replayed - recorded| ({unit})")
        lines = [f"{'layer':>5}  {f'max |replayed - recorded| ({unit})':>{width}}  result"]
        for c in self.layers:
            diff = "not replayed" if not c.replayed else f"{c.max_abs_diff:.6g}"
            verdict = "ok" if c.agrees(self.tol) else ("MISSING" if not c.replayed else "DIFFERS")
            lines.append(f"{c.layer:>5}  {diff:>{width}}  {verdict}")
        lines.append(self.verdict())
        return "\n".join(lines)

    def verdict(self) -> str:
        what, unit = OUTPUTS[self.node]
        span = f"{self.layers[0].layer}..{self.layers[-1].layer}" if self.layers else "none"
        worst = max((c.max_abs_diff for c in self.layers if c.replayed), default=math.nan)
        extra = f"; {len(self.extra_layers)} more replayed layer(s) not in the bag" if self.extra_layers else ""
        if not self.layers:
            return f"FAIL: the bag records no {what} of job {self.job_id}"
        if self.ok:
            return (f"OK: all {len(self.layers)} {what} (layers {span}) of job {self.job_id} agree within "
                    f"{self.tol:g} {unit} (largest difference {worst:.6g} {unit}){extra}")
        return (f"FAIL: {len(self.diverging)} of {len(self.layers)} {what} (layers {span}) of job {self.job_id} "
                f"differ by more than {self.tol:g} {unit} or were not replayed; first diverging layer: "
                f"{self.first_diverging}{extra}")


def compare_layers(recorded: Mapping[int, np.ndarray], replayed: Mapping[int, np.ndarray], *, node: str,
                   job_id: str, tol: float = 0.0) -> ReplayComparison:
    """Compare every recorded layer with the replayed one.

    Parameters
    ----------
    recorded, replayed : mapping of layer to array
        The node's outputs as recorded in the bag and as the replay produced them.
    node : str
        ``"controller"`` (maps, µs) or ``"printer"`` (scans, nm).
    job_id : str
        The job (for the verdict line).
    tol : float
        Largest absolute difference that still agrees (the outputs' unit; 0 = bit for bit).
    """
    rows = tuple(LayerComparison(layer, max_abs_difference(replayed[layer], recorded[layer])
                                 if layer in replayed else math.nan) for layer in sorted(recorded))
    return ReplayComparison(node=node, job_id=job_id, tol=float(tol), layers=rows,
                            extra_layers=tuple(sorted(set(replayed) - set(recorded))))
