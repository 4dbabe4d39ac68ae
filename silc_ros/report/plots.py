"""Figures: seed A Fig. 4 panels (layer error, total error, roughness, model uncertainty vs layer)."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..model.metrics import LayerMetrics  # noqa: E402

FIG4_PANELS = (
    ("layer_error", "(a) normalised layer error ‖Δe_l‖/‖Δg_d‖"),
    ("total_error", "(b) normalised total error ‖e_l‖/‖g_d(l)‖"),
    ("roughness_nm", "(c) roughness: std of total height over the film (nm)"),
    ("model_uncertainty", "(d) model uncertainty mean ‖h(g_l)−h0‖_F/‖h0‖_F"),
)


def plot_fig4(runs: Mapping[str, Sequence[LayerMetrics]], path: str | Path, title: str = "") -> Path:
    """Draw the four panels of seed A Fig. 4 for one or several runs and save a PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), constrained_layout=True)
    for ax, (field, label) in zip(axes.ravel(), FIG4_PANELS):
        for name, metrics in runs.items():
            ax.plot([m.layer for m in metrics], [getattr(m, field) for m in metrics], marker=".", label=name)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("layer l")
        ax.grid(True, alpha=0.3)
        if field in ("layer_error", "total_error", "roughness_nm"):
            ax.set_yscale("log")
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
