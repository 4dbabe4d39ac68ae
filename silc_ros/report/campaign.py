"""A print campaign as its report draws it: every build's metrics and the part of the first and the last build.

No matplotlib here: :class:`CampaignPictures` checks the data once and answers what the
campaign panels show: each figure against the build index (its value at the last layer,
and its mean over the layers), the per-layer curves of every build, and the shared colour
ranges of the first and the last build's heightmaps and total-error maps
(``e_L = g_d(L) − s_L``, Afkhami et al. eq. 3), so the improvement from build to build reads off
one scale. The cell (from its bag) and the simulator (from memory) pass plain arrays.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..model.metrics import LayerMetrics
from .part import PartPictures

#: The figures drawn against the build index: (metric, title).
BUILD_PANELS = (
    ("total_error", "(a) final total error ‖e_L‖/‖g_d(L)‖"),
    ("roughness_nm", "(b) final film roughness (nm)"),
    ("layer_error", "(c) mean layer error over the build"),
    ("total_error", "(d) mean total error over the build"),
)


@dataclass(frozen=True, eq=False)
class CampaignPictures:
    """Metrics of every build and the parts of the first and the last build, checked once.

    Attributes
    ----------
    builds : sequence of sequence of LayerMetrics
        ``builds[b]`` the per-layer metrics of build ``b`` (0-based, ``PrinterConfig.build``);
        at least one build, each with at least one layer.
    first, last : PartPictures
        The scans (and desired height) of the first and the last build (the same part).
    label : str
        What the campaign is (law, learner, seed), shown in the title.
    planned_builds, planned_layers : int or None
        The builds the campaign was to print and the layers of each: when the metrics end before
        them (an aborted or interrupted campaign), :meth:`incomplete_note` says so.
    """

    builds: Sequence[Sequence[LayerMetrics]]
    first: PartPictures
    last: PartPictures
    label: str = ""
    planned_builds: int | None = None
    planned_layers: int | None = None

    def __post_init__(self) -> None:
        builds = [list(metrics) for metrics in self.builds]
        if not builds or not all(builds):
            raise ValueError("a campaign report needs at least one build with at least one layer")
        if self.first.shape != self.last.shape:
            raise ValueError(f"the first build's scans are {self.first.shape}, the last build's {self.last.shape}")
        object.__setattr__(self, "builds", builds)

    @property
    def indices(self) -> np.ndarray:
        """Build numbers ``1..K`` as the logs and tables count them (``builds[b]`` is build ``b + 1``)."""
        return np.arange(1, len(self.builds) + 1)

    def incomplete_note(self) -> str:
        """``"INCOMPLETE: build 2 of 3 stopped after layer 3 of 4 (...)"``, or ``""`` for a finished campaign."""
        done = len(self.builds)
        last_layer = max(m.layer for m in self.builds[-1])
        if self.planned_layers is not None and last_layer < self.planned_layers:
            stop = f"build {done} of {self.planned_builds or done} stopped after layer {last_layer} of " \
                   f"{self.planned_layers}"
        elif self.planned_builds is not None and done < self.planned_builds:
            stop = f"builds 1-{done} of {self.planned_builds} printed"
        else:
            return ""
        return f"INCOMPLETE: {stop} (the campaign stopped early; `silc-cell --resume` continues it)"

    def final(self, name: str) -> np.ndarray:
        """``name`` of the last layer of every build."""
        return np.array([getattr(metrics[-1], name) for metrics in self.builds], dtype=float)

    def mean(self, name: str) -> np.ndarray:
        """``name`` averaged over the layers of every build."""
        return np.array([np.mean([getattr(m, name) for m in metrics]) for metrics in self.builds], dtype=float)

    def panel_values(self) -> list[np.ndarray]:
        """The values of :data:`BUILD_PANELS`, in order."""
        return [self.final("total_error"), self.final("roughness_nm"), self.mean("layer_error"),
                self.mean("total_error")]

    def height_range_nm(self) -> tuple[float, float]:
        """One colour range for the final heightmaps of the first and the last build (and a pattern's reference)."""
        maps = [part.scans_nm[part.last_layer] for part in (self.first, self.last)]
        maps += [part.desired_nm for part in (self.first, self.last) if part.patterned]
        low, high = min(float(m.min()) for m in maps), max(float(m.max()) for m in maps)
        return (low, high) if high > low else (low - 0.5, high + 0.5)

    def error_range_nm(self) -> float:
        """Half-width of the symmetric colour range of both total-error maps (nm, > 0): the larger 99th percentile
        of ``|e_L|`` on the film (``g_d > 0``; every pixel of a flat film), so that the edge of a pad, where
        material runs off the film, does not wash out the film's error, which is what builds improve (the
        colour bar extends beyond it)."""
        peaks = []
        for part in (self.first, self.last):
            error = part.error_nm()
            if error is None:
                continue
            film = part.desired_nm > 0
            peaks.append(float(np.percentile(np.abs(error[film] if film.any() else error), 99)))
        peak = max(peaks, default=0.0)
        return peak if peak > 0 else 1.0


__all__ = ["BUILD_PANELS", "CampaignPictures"]
