"""Pictures of a job: Afkhami et al. Fig. 4 panels and the part itself (heightmaps, error map, cross-section, 3-D).

The data come in as plain arrays (metrics, scans per layer, the desired
height, the pitch), so the cell (from its bag), the simulator (from memory)
and later campaigns draw the same report. matplotlib is imported only when a
picture is drawn.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..model.metrics import LayerMetrics
from .campaign import CampaignPictures
from .part import PartPictures

__all__ = ["CampaignPictures", "PartPictures", "incomplete_note", "write_campaign_report", "write_report"]


def write_report(metrics: Sequence[LayerMetrics] | Mapping[str, Sequence[LayerMetrics]],
                 png: str | os.PathLike[str], title: str = "", label: str = "cell", *,
                 scans_nm: Mapping[int, np.ndarray] | None = None, desired_nm: np.ndarray | None = None,
                 pitch_um: float = 1.0, part_label: str = "", layers: int | None = None) -> Path:
    """Write the PNG report of a job and return its path.

    Parameters
    ----------
    metrics
        Per-layer metrics of one run (labelled ``label``), or ``{label: metrics}`` of several runs
        drawn together in the Fig. 4 panels (a)-(d).
    png
        Output path.
    title
        Figure title.
    scans_nm
        Layer → AFM scan (nm, ``M × N``; layer 0 the substrate). Adds the part's pictures: the
        first, a middle and the last layer as heightmaps, the total-error map, a cross-section,
        the reference of a patterned job and a 3-D view.
    desired_nm
        ``g_d(L)``, the desired total height after the last scanned layer (nm, ``M × N``).
    pitch_um
        Pixel pitch (µm) of the map axes.
    part_label
        What the pictured run is (shown in the title; e.g. the first run of a comparison).
    layers
        The layers the job was to print. When the metrics end before it (an aborted or interrupted
        job), the report says so in red under its title: "INCOMPLETE: layers 1-k of N".
    """
    from .plots import render_report  # matplotlib (Agg) only when a report is drawn

    runs = dict(metrics) if isinstance(metrics, Mapping) else {label: list(metrics)}
    part = None if scans_nm is None else PartPictures(scans_nm, desired_nm, pitch_um, part_label)
    return render_report(runs, png, title, part=part, warning=incomplete_note(runs, layers)).path


def incomplete_note(runs: Mapping[str, Sequence[LayerMetrics]], layers: int | None) -> str:
    """``"INCOMPLETE: layers 1-10 of 25 printed (the job stopped before its last layer)"``, or ``""``."""
    printed = max((m.layer for metrics in runs.values() for m in metrics), default=0)
    if layers is None or printed >= layers:
        return ""
    return (f"INCOMPLETE: layers 1-{printed} of {layers} printed (the job stopped before its last layer; "
            "`silc-cell --resume` continues it)")


def write_campaign_report(builds: Sequence[Sequence[LayerMetrics]], png: str | os.PathLike[str], title: str = "", *,
                          first_scans_nm: Mapping[int, np.ndarray], last_scans_nm: Mapping[int, np.ndarray],
                          desired_nm: np.ndarray | None = None, last_desired_nm: np.ndarray | None = None,
                          pitch_um: float = 1.0, label: str = "", planned_builds: int | None = None,
                          planned_layers: int | None = None) -> Path:
    """Write the PNG report of a print campaign and return its path.

    Parameters
    ----------
    builds
        ``builds[b]``: the per-layer metrics of the ``b``-th build (0-based here; the report numbers
        builds ``1..K`` as the logs do).
    png, title
        Output path, figure title.
    first_scans_nm, last_scans_nm
        Layer → AFM scan (nm) of the first and the last build (their final layers are drawn).
    desired_nm, last_desired_nm
        ``g_d`` (nm) after the last layer of the first and of the last build drawn (the same part every
        build: ``last_desired_nm`` defaults to ``desired_nm``; it differs when the last build stopped early).
    pitch_um
        Pixel pitch (µm) of the map axes.
    label
        What the campaign is, under the title.
    planned_builds, planned_layers
        The builds the campaign was to print and the layers of each. When the metrics end before
        them (an aborted or interrupted campaign), the report says so in red under its title:
        "INCOMPLETE: build k of K stopped after layer l of L".

    The figures against the build index, the per-layer curves of every build, and the final
    heightmaps and total-error maps of the first and the last build on shared scales
    (:func:`silc_ros.report.plots.render_campaign_report`).
    """
    from .plots import render_campaign_report  # matplotlib (Agg) only when a report is drawn

    last_desired_nm = desired_nm if last_desired_nm is None else last_desired_nm
    pictures = CampaignPictures(builds, PartPictures(first_scans_nm, desired_nm, pitch_um),
                                PartPictures(last_scans_nm, last_desired_nm, pitch_um), label, planned_builds,
                                planned_layers)
    return render_campaign_report(pictures, png, title).path
