"""``msg-tools export``: numeric MultiArray / Image topics of a bag to npz, csv or png."""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .arrays import message_to_numpy
from .bag_reader import deserialize, read_bag


@dataclass
class ExportedTopic:
    """The arrays of one topic, in log-time order."""

    topic: str
    type_name: str
    log_times_ns: np.ndarray
    arrays: list[np.ndarray]

    def stacked(self) -> np.ndarray:
        """``(n_messages, *shape)`` array; raises ValueError if shapes differ."""
        shapes = {a.shape for a in self.arrays}
        if len(shapes) > 1:
            raise ValueError(f"messages on {self.topic} have different shapes {sorted(shapes)}")
        return np.stack(self.arrays) if self.arrays else np.empty((0,))


def load_topic_arrays(bag: str, topic: str) -> ExportedTopic:
    """Decode every message of ``topic`` in ``bag`` into a NumPy array."""
    arrays, times, type_name = [], [], ""
    for message in read_bag(bag, topics=[topic]):
        type_name = message.type_name
        arrays.append(message_to_numpy(deserialize(message)))
        times.append(message.log_time_ns)
    return ExportedTopic(topic, type_name, np.asarray(times, dtype=np.int64), arrays)


def _safe(topic: str) -> str:
    return topic.strip("/").replace("/", "_") or "topic"


def export_npz(data: ExportedTopic, out: Path) -> list[Path]:
    """``log_time_ns`` (n,) and ``data`` (n, *shape) (ragged shapes: ``data_<i>`` each)."""
    try:
        arrays = {"data": data.stacked()}
    except ValueError:
        arrays = {f"data_{i}": a for i, a in enumerate(data.arrays)}
    np.savez_compressed(out, log_time_ns=data.log_times_ns, **arrays)
    return [out]


def export_csv(data: ExportedTopic, out: Path) -> list[Path]:
    """One row per message: ``log_time_ns`` then the row-major flattened values."""
    width = max((a.size for a in data.arrays), default=0)
    with out.open("w", encoding="utf-8") as f:
        f.write(",".join(["log_time_ns"] + [f"v{i}" for i in range(width)]) + "\n")
        for t, a in zip(data.log_times_ns, data.arrays):
            values = np.full(width, np.nan)
            values[: a.size] = a.ravel()
            f.write(f"{int(t)}," + ",".join(np.char.mod("%.9g", values)) + "\n")
    return [out]


def export_png(data: ExportedTopic, out: Path, grid: bool) -> list[Path]:
    """One image per message (``out`` is a directory), or all in one grid image (``out`` file)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def draw(ax: Any, a: np.ndarray, title: str) -> None:
        if a.ndim == 1:
            ax.plot(a)
        else:
            im = ax.imshow(a.reshape(a.shape[0], -1) if a.ndim > 2 and a.shape[-1] not in (3, 4)
                           else a, aspect="auto")
            if a.ndim == 2:
                ax.figure.colorbar(im, ax=ax)
        ax.set_title(title, fontsize=8)

    written = []
    if grid:
        n = max(1, len(data.arrays))
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 2.5 * rows), squeeze=False)
        for i, ax in enumerate(axes.flat):
            if i < len(data.arrays):
                draw(ax, data.arrays[i], f"#{i}")
            else:
                ax.axis("off")
        fig.suptitle(data.topic)
        fig.tight_layout()
        fig.savefig(out, dpi=80)
        plt.close(fig)
        return [out]
    out.mkdir(parents=True, exist_ok=True)
    for i, (t, a) in enumerate(zip(data.log_times_ns, data.arrays)):
        fig, ax = plt.subplots(figsize=(5, 4))
        draw(ax, a, f"{data.topic} #{i} t={int(t)}")
        path = out / f"{_safe(data.topic)}_{i:05d}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written


def run_export(bag: str, topic: str, fmt: str, output: str | None, grid: bool) -> int:
    """Export ``topic`` of ``bag`` to ``fmt``; prints the written path(s)."""
    try:
        data = load_topic_arrays(bag, topic)
    except (TypeError, ValueError) as exc:
        print(f"export: {exc}", file=sys.stderr)
        return 1
    if not data.arrays:
        print(f"export: no messages on {topic} in {bag}", file=sys.stderr)
        return 1
    default = Path(bag) / f"{_safe(topic)}{'' if fmt == 'png' and not grid else '.' + fmt}"
    out = Path(output) if output else default
    if fmt == "npz":
        written = export_npz(data, out)
    elif fmt == "csv":
        written = export_csv(data, out)
    else:
        written = export_png(data, out, grid)
    print(f"export: {len(data.arrays)} messages of {topic} -> "
          f"{written[0] if len(written) == 1 else out} ({len(written)} file(s))")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``export``."""
    p = subparsers.add_parser(
        "export", help="write MultiArray/Image messages of a bag topic to npz, csv or png",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=("Decode each message of TOPIC (std_msgs/*MultiArray shaped by layout.dim,\n"
                     "row-major, data_offset respected; or sensor_msgs/Image such as 32FC1)\n"
                     "into a NumPy array and write:\n"
                     "  npz  log_time_ns (n,) and data (n, *shape)\n"
                     "  csv  one row per message: log_time_ns, then the flattened values\n"
                     "  png  one image per message into directory OUT (or --grid: one file)"),
        epilog="example:\n  msg-tools export bags/run1 --topic /cell/height_map --to npz -o hm.npz")
    p.add_argument("bag", metavar="DIR")
    p.add_argument("--topic", required=True, metavar="T")
    p.add_argument("--to", dest="fmt", required=True, choices=("npz", "csv", "png"))
    p.add_argument("-o", "--output", metavar="OUT",
                   help="output file (directory for png without --grid); default inside DIR")
    p.add_argument("--grid", action="store_true", help="png: all messages in one grid image")
    p.set_defaults(func=lambda a: run_export(a.bag, a.topic, a.fmt, a.output, a.grid))
