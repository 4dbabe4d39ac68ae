"""The certificate of one design on an identified interval plant: robustly monotonically convergent or not.

The identified model (:mod:`silc_ros.ident`) gives interval bounds per tap that cover a stated fraction
of the per-layer kernels (I8). On them Altın et al.'s Theorem 1 (``r_int ≤ r_max``, eq. 11) certifies a
first-order design for every plant in the set, spatially and iteration varying. The certificate states
the verdict, the margin ``r_max - r_int`` (nm/µm and relative to ``r_int``), the worst-case rate bound and,
when the design fails, the smallest input weight ``s`` that the same ``q, r`` would need (from the design
map, :func:`~silc_ros.analysis.rmc.rmc_map`): one line a person can act on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ident import IdentifiedModel
from .rmc import IntervalKernel, RmcAnalysis, log_weight_grid, rmc_map

__all__ = ["Certificate", "certify", "model_interval"]


def model_interval(model: IdentifiedModel, name: str = "model") -> IntervalKernel:
    """The interval plant of an identified model (bounds centred on its design kernel)."""
    lower, upper = model.interval_bounds()
    return IntervalKernel(lower, upper, f"identified bounds of {name} ({model.interval_coverage:.0%} of per-layer "
                                        f"kernels, {model.layer_kernels_nm_per_um.shape[0]} layers)")


@dataclass(frozen=True)
class Certificate:
    """Theorem 1 on the identified intervals, with the margin and the fix."""

    certified: bool
    r_int: float
    r_max: float
    rate_bound: float
    smallest_s: float | None          # the smallest certified s at this q, r (None if none in 1e-10..1e10)
    line: str

    @property
    def margin(self) -> float:
        """``r_max - r_int`` in nm/µm (negative: not certified)."""
        return self.r_max - self.r_int

    def as_dict(self) -> dict:
        return {"certified": self.certified, "r_int_nm_per_um": self.r_int, "r_max_nm_per_um": self.r_max,
                "margin_nm_per_um": self.margin, "rate_bound": self.rate_bound, "smallest_s": self.smallest_s,
                "line": self.line}


def certify(analysis: RmcAnalysis, interval: IntervalKernel, shape: tuple[int, int], q: float, r: float,
            label: str = "") -> Certificate:
    """The certificate of a NO-SILC design's :class:`RmcAnalysis` on ``interval``."""
    margin = analysis.r_max - analysis.r_int
    design = label or "the design"
    weights = log_weight_grid(401)
    satisfied = rmc_map(interval, shape, np.array([r]), weights, q).verdict(interval.r_int)[0]
    smallest = float(weights[np.argmax(satisfied)]) if satisfied.any() else None
    if analysis.rmc:
        line = (f"CERTIFIED: {design} is robustly monotonically convergent on the identified interval plant: "
                f"r_int = {analysis.r_int:.4g} ≤ r_max = {analysis.r_max:.4g} nm/µm, margin {margin:.4g} nm/µm "
                f"({margin / analysis.r_int:.1%} of r_int), worst-case rate ≤ {analysis.rate_bound:.4f} per layer")
    else:
        fix = (f"raise s to ≥ {smallest:.3g} at this q, r (the smallest certified)" if smallest is not None
               else "no s certifies this q, r")
        line = (f"NOT CERTIFIED: {design} fails Theorem 1 on the identified interval plant: r_int = "
                f"{analysis.r_int:.4g} > r_max = {analysis.r_max:.4g} nm/µm (short by {-margin:.4g} nm/µm); {fix}")
    return Certificate(bool(analysis.rmc), analysis.r_int, analysis.r_max, analysis.rate_bound, smallest, line)
