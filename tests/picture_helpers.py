"""Reading pictures back by content: crop a panel of a PNG and map its colours back to values.

The report and ``msg-tools export --to png`` draw maps with a known colormap;
inverting it (nearest colour of the colormap, ``scipy.spatial.cKDTree``) gives
each pixel's position on the colour scale, so tests compare pictures with the
data they show instead of golden bytes.
"""
from __future__ import annotations

import matplotlib
import matplotlib.image
import numpy as np
from scipy.spatial import cKDTree

LEVELS = 256


def read_png(path) -> np.ndarray:
    """``(height, width, 3)`` RGB floats in [0, 1] of a PNG."""
    return matplotlib.image.imread(str(path))[..., :3]


def colormap_positions(rgb: np.ndarray, cmap: str) -> tuple[np.ndarray, np.ndarray]:
    """``(position in [0, 1], colour distance)`` of every pixel on the colormap ``cmap``."""
    lut = matplotlib.colormaps[cmap](np.linspace(0.0, 1.0, LEVELS))[:, :3]
    distance, index = cKDTree(lut).query(rgb.reshape(-1, 3))
    return (index / (LEVELS - 1)).reshape(rgb.shape[:2]), distance.reshape(rgb.shape[:2])


def panel_cells(rgb: np.ndarray, box: tuple[int, int, int, int], shape: tuple[int, int], cmap: str,
                inset: int = 3) -> np.ndarray:
    """Mean colormap position per grid cell of a map panel (``box`` = its axes in pixels, the map fills it)."""
    x0, y0, x1, y1 = box
    crop = rgb[y0 + inset:y1 - inset, x0 + inset:x1 - inset]
    positions, distance = colormap_positions(crop, cmap)
    assert np.median(distance) < 0.05, "the panel is not drawn with this colormap"
    rows = np.minimum(((np.arange(crop.shape[0]) + inset + 0.5) / (y1 - y0) * shape[0]).astype(int), shape[0] - 1)
    cols = np.minimum(((np.arange(crop.shape[1]) + inset + 0.5) / (x1 - x0) * shape[1]).astype(int), shape[1] - 1)
    total = np.zeros(shape)
    count = np.zeros(shape)
    np.add.at(total, (rows[:, None], cols[None, :]), positions)
    np.add.at(count, (rows[:, None], cols[None, :]), 1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the runs of True in a 1-D boolean array."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def map_boxes(rgb: np.ndarray, cmap: str, tolerance: float = 0.03) -> list[tuple[int, int, int, int]]:
    """Boxes ``(x0, y0, x1, y1)`` of the regions drawn in ``cmap`` (a map and its colour bar), widest first.

    Column runs where many pixels are colormap colours, then the row runs within each (maps in a
    grid of panels give one box each).
    """
    _, distance = colormap_positions(rgb, cmap)
    on = distance < tolerance
    boxes = []
    for x0, x1 in _runs(on.mean(axis=0) > 0.25):
        for y0, y1 in _runs(on[:, x0:x1].mean(axis=1) > 0.5):
            if y1 - y0 > 4:
                boxes.append((int(x0), int(y0), int(x1), int(y1)))
    return sorted(boxes, key=lambda b: b[2] - b[0], reverse=True)


def decode_grid(file_descriptor_set: bytes, payload: bytes) -> tuple[np.ndarray, object]:
    """``(cells, message)`` of a protobuf ``foxglove.Grid``, decoded as a client does: from its schema.

    ``file_descriptor_set`` is the channel's schema (the bytes of a ``FileDescriptorSet``); the
    cells are the first float32 field, shaped ``(rows, column_count)``.
    """
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for proto in descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set).file:
        pool.Add(proto)
    grid = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.Grid")).FromString(payload)
    assert grid.cell_stride == 4 and grid.row_stride == 4 * grid.column_count
    cells = np.frombuffer(grid.data, dtype="<f4").reshape(-1, grid.column_count)
    return cells, grid
