"""Pictures of a job: seed A Fig. 4 panels from per-layer metrics (matplotlib, Agg).

matplotlib is imported only when a picture is drawn.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..model.metrics import LayerMetrics


def write_report(metrics: list[LayerMetrics], png: str | os.PathLike[str], title: str = "",
                 label: str = "cell") -> Path:
    """Four panels of seed A Fig. 4 (layer error, total error, roughness, model uncertainty) as PNG."""
    from .plots import plot_fig4  # matplotlib (Agg) only when a report is drawn
    return plot_fig4({label: metrics}, png, title)
