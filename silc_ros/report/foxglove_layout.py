"""The Foxglove layout of a cell: heightmap, metric plots, diagnostics, job status (``foxglove.layouts``).

The shipped ``config/foxglove_layout.json`` (installed as
``share/silc_ros/config/foxglove_layout.json``) is :func:`cell_layout` of the
root namespace; ``silc-cell --foxglove`` writes the layout of its own
namespace next to the bag. Topic names come in as plain strings (the caller
knows the cell's topics and the bridge's derived channels), so this module
stays below the ROS shell.

Panels: the scan's ``foxglove.Grid`` in a 3-D panel (top-down, coloured by
height in nm) and the 32FC1 topography image; the per-layer metrics of the
supervisor (``<diagnostics>/values.supervisor_metrics``) plotted against the
layer; the diagnostics summary; the job's progress and its last command.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CellTopics:
    """The channel names and message paths the layout refers to (as the bridge advertises them).

    ``values`` is the bridge's JSON channel of the diagnostics; ``metrics`` and ``progress`` are the
    keys of the supervisor's statuses in it. Every cell publishes on the absolute ``/diagnostics``, so
    ``hardware_id`` (the cell's namespace) filters the statuses of this cell out of the shared channel
    (a message-path filter ``{hardware_id=="/cell1"}``); empty: no filter.
    """

    grid: str
    image: str
    values: str
    diagnostics: str
    job_command: str
    metrics: str = "supervisor_metrics"
    progress: str = "supervisor_progress"
    grid_field: str = "value_nm"
    hardware_id: str = ""

    def __post_init__(self) -> None:
        for name in ("grid", "image", "values", "diagnostics", "job_command"):
            if not getattr(self, name).startswith("/"):
                raise ValueError(f"{name} topic {getattr(self, name)!r} must be absolute")

    def status_path(self, key: str) -> str:
        """The message path of one of the supervisor's statuses in ``values``, this cell's only."""
        where = f'{{hardware_id=="{self.hardware_id}"}}' if self.hardware_id else ""
        return f"{self.values}.{key}{where}"


def _metric_plot(fl, topics: CellTopics, title: str, keys: tuple[str, ...]):
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{topics.status_path(topics.metrics)}.values.{key}", label=key,
                             timestamp_method="receiveTime") for key in keys],
        x_axis_val="custom", x_axis_path=fl.PlotXAxisPath(value=f"{topics.status_path(topics.metrics)}.values.layer"),
        x_axis_label="layer", show_legend=True, legend_display="top"))


def cell_layout(topics: CellTopics, *, frame_id: str = "heightmap") -> str:
    """The layout JSON for one cell (see the module docstring)."""
    import foxglove.layouts as fl

    heightmap = fl.ThreeDeePanel(title="heightmap (colour = height, nm)", config=fl.ThreeDeeConfig(
        follow_tf=frame_id,
        camera_state=fl.ThreeDeeCameraState(perspective=False, distance=1.5, phi=0.0, target=(0.5, 0.5, 0.0)),
        topics={topics.grid: fl.BaseRendererGridTopicSettings(visible=True, color_mode="colormap",
                                                              color_field=topics.grid_field, color_map="turbo")}))
    image = fl.ImagePanel(title="topography image (32FC1, nm)", config=fl.ImageConfig(
        image_mode=fl.ImageModeConfig(image_topic=topics.image, color_mode="colormap", color_map="turbo")))
    content = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=1, content=heightmap), fl.SplitItem(proportion=1, content=image)])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=_metric_plot(fl, topics, "layer and total error (normalised)",
                                              ("layer_error", "total_error"))),
            fl.SplitItem(content=_metric_plot(fl, topics, "roughness (nm)", ("roughness_nm",))),
            fl.SplitItem(content=_metric_plot(fl, topics, "model uncertainty, update (ms)",
                                              ("model_uncertainty", "update_ms")))])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=fl.DiagnosticsSummaryPanel(
                title="diagnostics", config=fl.DiagnosticsSummaryConfig(topic_to_render=topics.diagnostics))),
            fl.SplitItem(content=fl.RawMessagesPanel(
                title="job status", config=fl.RawMessagesConfig(topic_path=topics.status_path(topics.progress)))),
            fl.SplitItem(content=fl.RawMessagesPanel(
                title="job command", config=fl.RawMessagesConfig(topic_path=f"{topics.job_command}.data")))])),
    ])
    return fl.Layout(content=content).to_json()
