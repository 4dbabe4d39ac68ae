"""The QA picture of one placed scan: did the scan land on the grid where it should?

Five panels: the raw image with the print grid's outline where the registration put it; the levelled
image with the substrate the fits used; the registered scan on the grid; the expected topography;
their difference. The heading carries the numbers (background RMS, rotation, shift, correlation).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .geometry import GridGeometry, Pose
from .placement import ScanPlacement

__all__ = ["render_scan_qa", "grid_outline_px"]


def grid_outline_px(grid: GridGeometry, pose: Pose, scan_shape: tuple[int, int], pixel_nm: tuple[float, float]
                    ) -> np.ndarray:
    """The grid's outer corners (closed polygon, ``(5, 2)`` of scan ``(row, col)``) by eq. (G1)."""
    hy, hx = grid.rows * grid.pitch_nm / 2.0, grid.cols * grid.pitch_nm / 2.0
    corners = np.array([[-hy, -hx], [-hy, hx], [hy, hx], [hy, -hx], [-hy, -hx]])
    shift = np.asarray(pose.shift_um) * 1e3
    scan = corners @ pose.matrix().T + shift
    return np.stack([scan[:, 0] / pixel_nm[0] + (scan_shape[0] - 1) / 2.0,
                     scan[:, 1] / pixel_nm[1] + (scan_shape[1] - 1) / 2.0], axis=1)


def _panel(fig, ax, image, title, extent, cmap="viridis", vmin=None, vmax=None):
    shown = ax.imshow(image, cmap=cmap, extent=extent, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (µm)", fontsize=8)
    ax.set_ylabel("y (µm)", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.colorbar(shown, ax=ax, shrink=0.8, pad=0.03).ax.tick_params(labelsize=7)
    return shown


def render_scan_qa(placement: ScanPlacement, raw_nm: np.ndarray, expected_nm: np.ndarray, path: str | Path,
                   title: str = "", dpi: int = 90) -> Path:
    """Write the QA PNG of ``placement`` (the raw image it came from, the expected topography) to ``path``."""
    path = Path(path)
    raw = np.asarray(raw_nm, dtype=np.float64)
    expected = np.asarray(expected_nm, dtype=np.float64)
    dy, dx = placement.pixel_nm
    scan_extent = (0.0, raw.shape[1] * dx / 1e3, raw.shape[0] * dy / 1e3, 0.0)
    pitch_um = placement.grid.pitch_nm / 1e3
    grid_extent = (0.0, expected.shape[1] * pitch_um, expected.shape[0] * pitch_um, 0.0)
    outline = grid_outline_px(placement.grid, placement.pose, raw.shape, placement.pixel_nm)
    fig = Figure(figsize=(22, 4.6))
    axes = fig.subplots(1, 5, gridspec_kw=dict(left=0.025, right=0.985, bottom=0.11, top=0.86, wspace=0.3))
    _panel(fig, axes[0], raw, "raw scan (nm) and the grid where it was found", scan_extent, cmap="afmhot")
    axes[0].plot((outline[:, 1] + 0.5) * dx / 1e3, (outline[:, 0] + 0.5) * dy / 1e3, color="cyan", lw=1.2)
    levelled = placement.levelled.height_nm
    lo, hi = np.percentile(levelled, [1, 99.5])
    _panel(fig, axes[1], levelled, "levelled (nm); blue: substrate fitted", scan_extent, cmap="afmhot",
           vmin=lo, vmax=hi)
    overlay = np.zeros((*placement.substrate_mask.shape, 4))
    overlay[placement.substrate_mask] = (0.2, 0.5, 1.0, 0.45)
    axes[1].imshow(overlay, extent=scan_extent, interpolation="nearest")
    both = (expected, placement.grid_nm)
    vmin, vmax = float(min(a.min() for a in both)), float(max(a.max() for a in both))
    _panel(fig, axes[2], placement.grid_nm, "registered scan on the grid (nm)", grid_extent, vmin=vmin, vmax=vmax)
    _panel(fig, axes[3], expected, "expected topography (nm)", grid_extent, vmin=vmin, vmax=vmax)
    diff = placement.grid_nm - expected
    bound = float(np.percentile(np.abs(diff), 99.5)) or 1.0
    _panel(fig, axes[4], diff, "registered - expected (nm)", grid_extent, cmap="RdBu_r", vmin=-bound, vmax=bound)
    d = placement.diagnostics()
    fig.suptitle(f"{title}   background RMS {d['background_rms_nm']} nm · rotation {d['rotation_deg']}° · shift "
                 f"({d['shift_dy_um']}, {d['shift_dx_um']}) µm · correlation {d['correlation']} · "
                 f"{d['scale_px_per_cell']} px per cell · {d['scars_px']} scar px", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": 1})
    return path
