"""``msg-tools export``: numeric MultiArray / Image topics of a bag to npz, csv or png, keeping the grid.

Every message is decoded by :func:`msg_tools.grids.decode_array_message`: a
MultiArray keeps its ``layout.dim`` shape and labels, an Image its height and
width; ``key=value;...`` labels (``job=j1;layer=3``) name the message. An
authentication tag in a label (``auth=<hex>``, see :data:`msg_tools.grids.TAG_KEYS`)
is transport, not a name: no file name, CSV column, ``label_<key>`` array or
title carries it (``dim_labels`` keeps the recorded labels verbatim).

* **npz**: ``data`` ``(n, *shape)`` (ragged: ``data_<i>``), ``log_time_ns``,
  ``dim_labels`` ``(n, ndim)`` and one ``label_<key>`` array per identity key
  (int64 when every value is an integer, else str; ``""`` where a message lacks it).
* **csv**: one row per pixel (long format): ``log_time_ns``, the identity keys
  (``job``, ``layer``), the index columns (``row, col`` of a grid; ``index`` of
  a vector; ``i0, i1, ...`` otherwise; ``channel`` of a colour image), ``value``.
* **png**: one image per message, a heightmap with axes in pixels (or µm with
  ``--pitch-um``) and a colour bar in ``--unit``, named
  ``<topic>_<key>-<value>_...png`` from the identity (``<topic>_<i>.png``
  without one); ``--grid``: every message in one image on one colour scale, what
  all messages share (the job) in the figure's title, what varies (the layer) over
  each panel.
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .bag_reader import BagPathError, deserialize, read_bag
from .grids import ArrayMessage, decode_array_message, safe_name

EXIT_FAILED, EXIT_USAGE = 1, 2
HEIGHTMAP_CMAP = "viridis"


@dataclass
class ExportedTopic:
    """The decoded messages of one topic, in log-time order."""

    topic: str
    type_name: str
    log_times_ns: np.ndarray
    messages: list[ArrayMessage]

    @property
    def arrays(self) -> list[np.ndarray]:
        return [m.array for m in self.messages]

    def stacked(self) -> np.ndarray:
        """``(n_messages, *shape)`` array; raises ValueError if shapes differ."""
        shapes = {a.shape for a in self.arrays}
        if len(shapes) > 1:
            raise ValueError(f"messages on {self.topic} have different shapes {sorted(shapes)}")
        return np.stack(self.arrays) if self.arrays else np.empty((0,))

    def identity_keys(self) -> list[str]:
        """Every identity key of the topic, in first-seen order."""
        keys: dict[str, None] = {}
        for m in self.messages:
            keys.update(dict.fromkeys(m.identity))
        return list(keys)


def load_topic_arrays(bag: str, topic: str) -> ExportedTopic:
    """Decode every message of ``topic`` in ``bag``."""
    messages, times, type_name = [], [], ""
    for message in read_bag(bag, topics=[topic]):
        type_name = message.type_name
        messages.append(decode_array_message(deserialize(message)))
        times.append(message.log_time_ns)
    return ExportedTopic(topic, type_name, np.asarray(times, dtype=np.int64), messages)


def _label_array(values: list[str]) -> np.ndarray:
    if values and all(v.lstrip("-").isdigit() for v in values):
        return np.asarray([int(v) for v in values], dtype=np.int64)
    return np.asarray(values, dtype=str)


def export_npz(data: ExportedTopic, out: Path) -> list[Path]:
    """npz with data, times, dimension labels and identities (see the module docstring)."""
    try:
        arrays = {"data": data.stacked()}
    except ValueError:
        arrays = {f"data_{i}": a for i, a in enumerate(data.arrays)}
    ndim = max((len(m.dim_labels) for m in data.messages), default=0)
    arrays["dim_labels"] = np.asarray([list(m.dim_labels) + [""] * (ndim - len(m.dim_labels))
                                       for m in data.messages], dtype=str).reshape(len(data.messages), ndim)
    for key in data.identity_keys():
        arrays[f"label_{key}"] = _label_array([m.identity.get(key, "") for m in data.messages])
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, log_time_ns=data.log_times_ns, **arrays)
    return [out]


def _index_columns(message: ArrayMessage) -> tuple[list[str], np.ndarray]:
    """Names and values ``(size, k)`` of the index columns of one message's pixels (row-major)."""
    grid = message.heightmap
    array = grid if grid is not None else message.array
    if message.color:
        names = ["row", "col", "channel"]
    elif grid is not None:
        names = ["row", "col"]
    elif array.ndim == 1:
        names = ["index"]
    else:
        names = [f"i{k}" for k in range(array.ndim)]
    index = np.indices(array.shape).reshape(array.ndim, -1).T
    return names, index


def export_csv(data: ExportedTopic, out: Path) -> list[Path]:
    """One row per pixel: ``log_time_ns``, identity keys, index columns, ``value``."""
    keys = data.identity_keys()
    out.parent.mkdir(parents=True, exist_ok=True)
    header_index = None
    with out.open("w", encoding="utf-8", newline="") as f:
        for t, message in zip(data.log_times_ns, data.messages):
            names, index = _index_columns(message)
            if header_index is None:
                header_index = names
                csv.writer(f).writerow(["log_time_ns", *keys, *names, "value"])
            elif names != header_index:
                raise ValueError(f"messages on {data.topic} have different index columns "
                                 f"{header_index} and {names}")
            prefix = io.StringIO()
            csv.writer(prefix, lineterminator="").writerow([int(t), *(message.identity.get(k, "") for k in keys)])
            values = np.char.mod("%.9g", message.array.ravel().astype(float))
            cells = [np.char.mod("%d", index[:, k]) for k in range(index.shape[1])] + [values]
            lines = np.full(values.shape, prefix.getvalue(), dtype=object)
            for column in cells:
                lines = lines + "," + column.astype(object)
            f.write("\n".join(lines.tolist()) + "\n")
    return [out]


@dataclass(frozen=True)
class PngOptions:
    """How ``--to png`` draws: colour-bar unit, pixel pitch, a fixed colour range."""

    unit: str | None = None
    pitch_um: float | None = None
    value_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.pitch_um is not None and not (math.isfinite(self.pitch_um) and self.pitch_um > 0):
            raise ValueError(f"--pitch-um must be positive, got {self.pitch_um}")
        if self.value_range is not None:
            low, high = self.value_range
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"--range needs finite LOW < HIGH, got {low} {high}")

    @property
    def colorbar_label(self) -> str:
        return self.unit or "value"

    def extent(self, shape: tuple[int, ...]) -> tuple[float, float, float, float] | None:
        if self.pitch_um is None:
            return None
        return (0.0, shape[1] * self.pitch_um, shape[0] * self.pitch_um, 0.0)



def file_stem(topic: str, message: ArrayMessage, index: int) -> str:
    """``<topic>_<key>-<value>_...`` from the identity (integers padded to 4 digits), else ``<topic>_<index>``."""
    if not message.identity:
        return f"{safe_name(topic)}_{index:05d}"
    parts = [f"{safe_name(k)}-{v.zfill(4) if v.isdigit() else safe_name(v)}" for k, v in message.identity.items()]
    return "_".join([safe_name(topic), *parts])


def draw_message(ax: Any, message: ArrayMessage, options: PngOptions, value_range: tuple[float, float] | None
                 ) -> Any:
    """Draw one message on ``ax``: a heightmap (returns its image), colours, or a line; None when no colour bar."""
    grid = message.heightmap
    if message.color:
        ax.imshow(message.array, interpolation="nearest")
        return None
    if grid is None:
        flat = message.array.reshape(-1) if message.array.ndim <= 1 else None
        if flat is not None:
            ax.plot(flat)
            return None
        grid = message.array.reshape(-1, message.array.shape[-1])   # stack of grids: one tall map
    low, high = value_range if value_range is not None else (float(np.min(grid)), float(np.max(grid)))
    image = ax.imshow(grid, cmap=HEIGHTMAP_CMAP, vmin=low, vmax=high if high > low else low + 1,
                      extent=options.extent(grid.shape), interpolation="nearest")
    ax.set_xlabel("x (µm)" if options.pitch_um is not None else "col (px)")
    ax.set_ylabel("y (µm)" if options.pitch_um is not None else "row (px)")
    return image


def identity_text(identity: dict[str, str]) -> str:
    """``job j1, layer 3`` of ``{"job": "j1", "layer": "3"}`` (what a title shows)."""
    return ", ".join(f"{k} {v}" for k, v in identity.items())


def _title(topic: str, message: ArrayMessage, extra: str = "") -> str:
    return " ".join(part for part in (topic, identity_text(message.identity), extra) if part)


def split_identities(messages: list[ArrayMessage]) -> tuple[dict[str, str], list[dict[str, str]]]:
    """The identity pairs every message shares (the job of a job's scans), and what varies per message."""
    if not messages:
        return {}, []
    first = messages[0].identity
    common = {k: v for k, v in first.items() if all(m.identity.get(k) == v for m in messages)}
    return common, [{k: v for k, v in m.identity.items() if k not in common} for m in messages]


def export_png(data: ExportedTopic, out: Path, grid: bool, options: PngOptions | None = None) -> list[Path]:
    """One PNG per message in directory ``out``, or (``grid``) all messages in the one file ``out``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    options = options or PngOptions()
    if grid:
        maps = [m.heightmap for m in data.messages if m.heightmap is not None]
        shared = options.value_range or ((float(min(g.min() for g in maps)), float(max(g.max() for g in maps)))
                                         if maps else None)
        n = max(1, len(data.messages))
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols + 1.2, 2.6 * rows + 0.6), squeeze=False,
                                 sharex=True, sharey=True, layout="constrained")
        common, varying = split_identities(data.messages)
        image = None
        for i, ax in enumerate(axes.flat):
            if i < n and data.messages:
                image = draw_message(ax, data.messages[i], options, shared) or image
                ax.set_title(identity_text(varying[i]) or f"message {i}", fontsize=10)
                if i % cols:
                    ax.set_ylabel("")
                if i + cols < n:
                    ax.set_xlabel("")
                else:                          # nothing below: show its x ticks as well
                    ax.xaxis.set_tick_params(labelbottom=True)
            else:
                ax.axis("off")
        if image is not None:
            fig.colorbar(image, ax=axes.ravel().tolist(), label=options.colorbar_label, shrink=0.8)
        fig.suptitle(f"{data.topic}: {identity_text(common)}" if common else data.topic)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=80, metadata={"Title": data.topic, "Description": f"unit={options.colorbar_label}"})
        plt.close(fig)
        return [out]
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    used: set[str] = set()
    for i, (t, message) in enumerate(zip(data.log_times_ns, data.messages)):
        fig, ax = plt.subplots(figsize=(6, 5))
        image = draw_message(ax, message, options, options.value_range)
        if image is not None:
            fig.colorbar(image, ax=ax, label=options.colorbar_label)
        ax.set_title("\n".join(part for part in (data.topic, identity_text(message.identity),
                                                  f"log time {int(t)} ns") if part), fontsize=9)
        stem = file_stem(data.topic, message, i)
        if stem in used:                      # the same identity again (a re-published layer)
            stem = f"{stem}_{i:05d}"
        used.add(stem)
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=100, metadata={"Title": _title(data.topic, message),
                                             "Description": f"unit={options.colorbar_label}"})
        plt.close(fig)
        written.append(path)
    return written


def run_export(bag: str, topic: str, fmt: str, output: str | None, grid: bool,
               options: PngOptions | None = None) -> int:
    """Export ``topic`` of ``bag`` to ``fmt``; prints the written path(s)."""
    try:
        data = load_topic_arrays(bag, topic)
    except BagPathError as exc:
        print(f"export: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (TypeError, ValueError, OSError) as exc:
        print(f"export: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if not data.messages:
        print(f"export: no messages on {topic} in {bag}", file=sys.stderr)
        return EXIT_FAILED
    default = Path(bag) / f"{safe_name(topic)}{'' if fmt == 'png' and not grid else '.' + fmt}"
    out = Path(output) if output else default
    try:
        if fmt == "npz":
            written = export_npz(data, out)
        elif fmt == "csv":
            written = export_csv(data, out)
        else:
            written = export_png(data, out, grid, options)
    except (ValueError, OSError) as exc:
        print(f"export: {exc}", file=sys.stderr)
        return EXIT_FAILED
    print(f"export: {len(data.messages)} messages of {topic} -> "
          f"{written[0] if len(written) == 1 else out} ({len(written)} file(s))")
    return 0


def _options(args: argparse.Namespace, parser: argparse.ArgumentParser) -> PngOptions:
    try:
        return PngOptions(unit=args.unit, pitch_um=args.pitch_um,
                          value_range=tuple(args.range) if args.range else None)
    except ValueError as exc:
        parser.error(str(exc))   # exits with code 2


def add_parser(subparsers: Any) -> None:
    """Register ``export``."""
    p = subparsers.add_parser(
        "export", help="write MultiArray/Image messages of a bag topic to npz, csv or png (keeps the grid)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=("Decode each message of TOPIC (std_msgs/*MultiArray shaped by layout.dim,\n"
                     "row-major, data_offset respected; or sensor_msgs/Image such as 32FC1) and write:\n"
                     "  npz  data (n, *shape), log_time_ns, dim_labels, label_<key> per identity key\n"
                     "  csv  one row per pixel: log_time_ns, identity keys (job, layer), row, col, value\n"
                     "  png  one heightmap per message into directory OUT, named by its identity\n"
                     "       (<topic>_job-<id>_layer-<n>.png), colour bar in --unit; --grid: one file\n"
                     "A grid is what is left after leading axes of size 1 (1 x M x N -> M x N).\n"
                     "Dimension labels 'key=value;key=value' (job=j1;layer=3) are the identity."),
        epilog=("examples:\n"
                "  msg-tools export out/cell_test4 --topic /topography_scan --to png --unit nm -o out/scans/\n"
                "  msg-tools export out/cell_test4 --topic /topography_scan --to csv -o out/scans.csv\n"
                "  msg-tools export out/cell_test4 --topic /pulse_width_map --to npz -o out/maps.npz\n"
                "  msg-tools export out/cell_test4 --topic /topography_image --to png --grid -o out/all.png"))
    p.add_argument("bag", metavar="DIR")
    p.add_argument("--topic", required=True, metavar="T")
    p.add_argument("--to", dest="fmt", required=True, choices=("npz", "csv", "png"))
    p.add_argument("-o", "--output", metavar="OUT",
                   help="output file (directory for png without --grid); default inside DIR")
    p.add_argument("--grid", action="store_true", help="png: all messages in one image, one colour scale")
    p.add_argument("--unit", metavar="UNIT", help="png: unit of the values for the colour bar, e.g. nm "
                                                  "(default: none, the bar says 'value')")
    p.add_argument("--pitch-um", type=float, metavar="P", help="png: pixel pitch in µm (axes in µm; default pixels)")
    p.add_argument("--range", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="png: fixed colour range in the unit (default: each image its own min..max)")
    p.set_defaults(func=lambda a: run_export(a.bag, a.topic, a.fmt, a.output, a.grid, _options(a, p)))

