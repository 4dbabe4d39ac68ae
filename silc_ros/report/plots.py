"""Figures: Afkhami et al. Fig. 4 panels and pictures of the part (heightmaps, error map, cross-section, 3-D view).

Every panel is drawn from plain data: per-layer :class:`LayerMetrics` and a
:class:`~silc_ros.report.part.PartPictures` (scans, desired height, pitch).
Maps have axes in µm (the pitch) and colour bars in nm; the heightmaps share
one colour scale, so the growth from the first to the last layer reads off the
colours.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ..model.metrics import LayerMetrics  # noqa: E402
from .campaign import BUILD_PANELS, CampaignPictures  # noqa: E402
from .part import PartPictures  # noqa: E402

FIG4_PANELS = (
    ("layer_error", "(a) normalised layer error ‖Δe_l‖/‖Δg_d‖"),
    ("total_error", "(b) normalised total error ‖e_l‖/‖g_d(l)‖"),
    ("roughness_nm", "(c) roughness: std of total height over the film (nm)"),
    ("model_uncertainty", "(d) model uncertainty mean ‖h(g_l)−h0‖_F/‖h0‖_F"),
)
HEIGHT_CMAP = "viridis"
ERROR_CMAP = "RdBu_r"
DPI = 100
#: Grid cells per axis drawn in the 3-D view at most (a 1000 × 1000 scan is decimated to 60 × 60).
SURFACE_CELLS = 60


@dataclass(frozen=True)
class RenderedReport:
    """A written report: its path, image size and where each panel is.

    ``panels`` maps a panel name to its axes box ``(x0, y0, x1, y1)`` in image
    pixels (origin top-left), e.g. ``layer_25``, ``error``, ``profile``,
    ``reference``, ``surface``, ``fig4_layer_error``.
    """

    path: Path
    size_px: tuple[int, int]                 # (height, width)
    panels: dict[str, tuple[int, int, int, int]]


def draw_fig4(axes: Sequence[Any], runs: Mapping[str, Sequence[LayerMetrics]]) -> None:
    """The four panels of Afkhami et al. Fig. 4 on ``axes`` (one line per run)."""
    for ax, (field, label) in zip(axes, FIG4_PANELS):
        for name, metrics in runs.items():
            ax.plot([m.layer for m in metrics], [getattr(m, field) for m in metrics], marker=".", label=name)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("layer l")
        ax.grid(True, alpha=0.3)
        if field in ("layer_error", "total_error", "roughness_nm"):
            ax.set_yscale("log")


def fig4_legend(fig: Any, axes: Sequence[Any], runs: Mapping[str, Sequence[LayerMetrics]], **where: Any) -> None:
    """One legend for the four Fig. 4 panels, outside them (inside, it covered panel (a)'s curves); none for
    a single run (the title names it)."""
    if len(runs) > 1:
        fig.legend(*axes[0].get_legend_handles_labels(), fontsize=8, ncol=min(len(runs), 3), frameon=False, **where)


def plot_fig4(runs: Mapping[str, Sequence[LayerMetrics]], path: str | Path, title: str = "") -> Path:
    """Draw the four panels of Afkhami et al. Fig. 4 for one or several runs and save a PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), constrained_layout=True)
    draw_fig4(axes.ravel(), runs)
    fig4_legend(fig, axes.ravel(), runs, loc="outside lower center")
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _map_axes(ax: Any, title: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")


def _draw_part(fig: Any, grid: Any, part: PartPictures) -> dict[str, Any]:
    """Rows 2-3 of the report: heightmaps, error map, cross-section, reference, 3-D view."""
    axes: dict[str, Any] = {}
    low, high = part.height_range_nm()
    extent = part.extent_um()
    shown = part.shown_layers()
    images = []
    for column in range(3):
        ax = fig.add_subplot(grid[1, column])
        if column >= len(shown):
            ax.axis("off")
            continue
        layer = shown[column]
        images.append(ax.imshow(part.scans_nm[layer], cmap=HEIGHT_CMAP, vmin=low, vmax=high, extent=extent,
                                interpolation="nearest"))
        _map_axes(ax, f"printed topography s_{layer}, layer {layer}")
        axes[f"layer_{layer}"] = ax
    last = axes[f"layer_{part.last_layer}"]
    row_y = (part.profile_row + 0.5) * part.pitch_um
    last.axhline(row_y, color="white", linestyle="--", linewidth=0.8)
    fig.colorbar(images[0], ax=[axes[f"layer_{layer}"] for layer in shown], label="height (nm)", shrink=0.9)

    error = part.error_nm()
    ax = fig.add_subplot(grid[1, 3])
    if error is None:
        ax.axis("off")
        ax.text(0.5, 0.5, "no reference: no error map", ha="center", va="center", transform=ax.transAxes)
    else:
        span, center = part.error_range_nm(), part.error_center_nm()
        im = ax.imshow(error, cmap=ERROR_CMAP, vmin=center - span, vmax=center + span, extent=extent,
                       interpolation="nearest")
        _map_axes(ax, f"total error e_{part.last_layer} = g_d({part.last_layer}) − s_{part.last_layer}\n"
                      f"white = its mean, {center:+.2f} nm")
        bar = fig.colorbar(im, ax=ax, label="g_d − s (nm)", shrink=0.9, extend="both")
        bar.ax.axhline(center, color="black", linewidth=0.8)
        axes["error"] = ax

    ax = fig.add_subplot(grid[2, 0:2])
    x = part.profile_x_um()
    row = part.profile_row
    for layer in shown:
        ax.plot(x, part.scans_nm[layer][row], label=f"printed s_{layer}", linewidth=1.0)
    if part.desired_nm is not None:
        ax.plot(x, part.desired_nm[row], "k--", label=f"reference g_d({part.last_layer})", linewidth=1.2)
    ax.set_title(f"cross-section at y = {row_y:.1f} µm (dashed line on layer {part.last_layer})", fontsize=9)
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("height (nm)")
    ax.grid(True, alpha=0.3)
    # room above the curves for a one-row legend, so that it covers none of them
    bottom, top = ax.get_ylim()
    ax.set_ylim(bottom, top + 0.22 * (top - bottom))
    ax.legend(fontsize=8, loc="upper center", ncol=len(shown) + (part.desired_nm is not None), frameon=False)
    axes["profile"] = ax

    surface_cols = slice(3, 4) if part.patterned else slice(2, 4)
    if part.patterned:
        ax = fig.add_subplot(grid[2, 2])
        im = ax.imshow(part.desired_nm, cmap=HEIGHT_CMAP, vmin=low, vmax=high, extent=extent,
                       interpolation="nearest")
        _map_axes(ax, f"reference g_d({part.last_layer})")
        fig.colorbar(im, ax=ax, label="height (nm)", shrink=0.9)
        axes["reference"] = ax
    ax = fig.add_subplot(grid[2, surface_cols], projection="3d")
    _draw_surface(ax, part)
    axes["surface"] = ax
    return axes


def _draw_surface(ax: Any, part: PartPictures) -> None:
    """The final part as a surface coloured by its own height range (decimated to :data:`SURFACE_CELLS` per axis)."""
    rows, cols = part.shape
    z = part.scans_nm[part.last_layer]
    low, high = float(z.min()), float(z.max())
    step_r, step_c = max(1, -(-rows // SURFACE_CELLS)), max(1, -(-cols // SURFACE_CELLS))
    y_um, x_um = np.mgrid[0:rows, 0:cols] * part.pitch_um
    ax.plot_surface(x_um[::step_r, ::step_c], y_um[::step_r, ::step_c], z[::step_r, ::step_c], cmap=HEIGHT_CMAP,
                    vmin=low, vmax=high, linewidth=0, antialiased=False, rstride=1, cstride=1)
    ax.set_box_aspect((cols, rows, 0.4 * max(rows, cols)))
    ax.set_xlabel("x (µm)", fontsize=10, labelpad=8)
    ax.set_ylabel("y (µm)", fontsize=10, labelpad=8)
    ax.set_zlabel("height (nm)", fontsize=10, labelpad=10)
    ax.set_title(f"final part, layer {part.last_layer} (3-D, height exaggerated)", fontsize=9)
    ax.tick_params(labelsize=9)
    for axis, ticks in ((ax.xaxis, 5), (ax.yaxis, 5), (ax.zaxis, 4)):     # fewer, readable ticks
        axis.set_major_locator(MaxNLocator(ticks))


def _box_px(ax: Any, height_px: int) -> tuple[int, int, int, int]:
    box = ax.get_window_extent()
    return (int(round(box.x0)), int(round(height_px - box.y1)), int(round(box.x1)), int(round(height_px - box.y0)))


def _save(fig: Any, path: Path, heading: str, axes: dict[str, Any], dpi: int) -> RenderedReport:
    """Title, write and close ``fig``; where each named panel landed."""
    if heading:
        fig.suptitle(heading)
    fig.savefig(path, dpi=dpi)
    width, height = (int(round(v)) for v in fig.get_size_inches() * dpi)
    panels = {name: _box_px(ax, height) for name, ax in axes.items()}
    plt.close(fig)
    return RenderedReport(path, (height, width), panels)


def render_report(runs: Mapping[str, Sequence[LayerMetrics]], path: str | Path, title: str = "", *,
                  part: PartPictures | None = None, dpi: int = DPI, warning: str = "") -> RenderedReport:
    """Draw the report PNG: Afkhami et al. Fig. 4 panels, and the part's pictures when ``part`` is given.

    Layout with a part: row 1 the Fig. 4 panels (a)-(d); row 2 the printed
    topography of the first, a middle and the last layer (one colour scale, one
    colour bar in nm) and the total-error map ``g_d(L) − s_L``; row 3 a
    cross-section through the middle row against the reference, the reference
    itself for a patterned job, and a 3-D view of the final part. ``warning`` (an incomplete job) is
    written in red in the top-left corner, above the title's panels.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if part is None:
        fig = plt.figure(figsize=(11, 8), dpi=dpi, layout="constrained")
        grid = fig.add_gridspec(2, 2)
        fig4 = [fig.add_subplot(grid[i, j]) for i in range(2) for j in range(2)]
        axes: dict[str, Any] = {}
    else:
        # a fixed layout: constrained layout would double the drawing time (ticks are measured twice)
        fig = plt.figure(figsize=(17, 13), dpi=dpi)
        legend_rows = -(-len(runs) // 3) if len(runs) > 1 else 0       # the runs' legend above row 1
        top = 0.92 - 0.018 * legend_rows
        grid = fig.add_gridspec(3, 4, height_ratios=(0.8, 1.0, 1.0), left=0.05, right=0.96, bottom=0.05,
                                top=top, wspace=0.38, hspace=0.32)
        fig4 = [fig.add_subplot(grid[0, j]) for j in range(4)]
        axes = _draw_part(fig, grid, part)
    draw_fig4(fig4, runs)
    if part is None:
        fig4_legend(fig, fig4, runs, loc="outside lower center")
    else:
        fig4_legend(fig, fig4, runs, loc="lower center", bbox_to_anchor=(0.5, top + 0.02))
    axes.update({f"fig4_{field}": ax for ax, (field, _) in zip(fig4, FIG4_PANELS)})
    heading = title if part is None or not part.label else f"{title}\n{part.label}" if title else part.label
    if warning:
        fig.text(0.01, 0.995, warning, color="#c00000", fontsize=12, fontweight="bold", ha="left", va="top")
    return _save(fig, path, heading, axes, dpi)


def render_campaign_report(campaign: CampaignPictures, path: str | Path, title: str = "", *,
                           dpi: int = DPI) -> RenderedReport:
    """Draw the report PNG of a print campaign.

    Row 1: the figures against the build index (:data:`~silc_ros.report.campaign.BUILD_PANELS`).
    Row 2: total error and film roughness against the layer, one curve per build. Row 3: the
    final heightmaps of the first and the last build on one colour scale (nm) and their
    total-error maps ``g_d(L) − s_L`` on one symmetric scale. Panel names: ``build_total_error``,
    ``build_roughness_nm``, ``build_mean_layer_error``, ``build_mean_total_error``,
    ``layers_total_error``, ``layers_roughness_nm``, ``first_height``, ``last_height``,
    ``first_error``, ``last_error``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(17, 13), dpi=dpi)
    grid = fig.add_gridspec(3, 4, height_ratios=(0.8, 0.9, 1.0), left=0.05, right=0.96, bottom=0.05, top=0.91,
                            wspace=0.38, hspace=0.36)
    axes: dict[str, Any] = {}
    builds = campaign.indices
    names = ("build_total_error", "build_roughness_nm", "build_mean_layer_error", "build_mean_total_error")
    for column, ((_, label), values, name) in enumerate(zip(BUILD_PANELS, campaign.panel_values(), names)):
        ax = fig.add_subplot(grid[0, column])
        ax.plot(builds, values, marker="o")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("build b")
        ax.set_xticks(builds)
        ax.grid(True, alpha=0.3)
        axes[name] = ax
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(builds)))
    for column, (field, label) in enumerate((("total_error", "total error ‖e_l‖/‖g_d(l)‖ by layer"),
                                             ("roughness_nm", "film roughness by layer (nm)"))):
        ax = fig.add_subplot(grid[1, 2 * column:2 * column + 2])
        for build, metrics, colour in zip(builds, campaign.builds, colours):
            ax.plot([m.layer for m in metrics], [getattr(m, field) for m in metrics], marker=".", color=colour,
                    label=f"build {build}")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("layer l")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=max(1, len(builds) // 8))
        axes[f"layers_{field}"] = ax
    low, high = campaign.height_range_nm()
    span = campaign.error_range_nm()
    last_build = builds[-1]
    heights, errors = [], []
    for column, (name, part, build) in enumerate((("first", campaign.first, builds[0]),
                                                  ("last", campaign.last, last_build))):
        extent, layer = part.extent_um(), part.last_layer
        ax = fig.add_subplot(grid[2, column])
        heights.append(ax.imshow(part.scans_nm[layer], cmap=HEIGHT_CMAP, vmin=low, vmax=high, extent=extent,
                                 interpolation="nearest"))
        _map_axes(ax, f"build {build}: printed topography s_{layer}")
        axes[f"{name}_height"] = ax
        ax = fig.add_subplot(grid[2, 2 + column])
        error = part.error_nm()
        if error is None:
            ax.axis("off")
            ax.text(0.5, 0.5, "no reference: no error map", ha="center", va="center", transform=ax.transAxes)
        else:
            errors.append(ax.imshow(error, cmap=ERROR_CMAP, vmin=-span, vmax=span, extent=extent,
                                    interpolation="nearest"))
            _map_axes(ax, f"build {build}: total error g_d({layer}) − s_{layer}")
        axes[f"{name}_error"] = ax
    fig.colorbar(heights[0], ax=[axes["first_height"], axes["last_height"]], label="height (nm)", shrink=0.9)
    if errors:
        fig.colorbar(errors[0], ax=[axes["first_error"], axes["last_error"]], label="g_d − s (nm)", shrink=0.9,
                     extend="both")
    if warning := campaign.incomplete_note():
        fig.text(0.01, 0.995, warning, color="#c00000", fontsize=12, fontweight="bold", ha="left", va="top")
    heading = "\n".join(text for text in (title, campaign.label) if text)
    return _save(fig, path, heading, axes, dpi)
