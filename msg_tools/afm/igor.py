"""Asylum Research / Igor binary waves (``.ibw``), read with ``igor2`` (LGPL-3.0-or-later).

An Asylum image is one version-5 wave of shape ``(x points, y lines, channels)``, stored with x
fastest; the channel names are the labels of dimension 2 (``HeightTrace``, ``ZSensorRetrace``,
``Phase...``) and the lateral scaling is the wave scaling ``sfA`` (metres between neighbouring points,
the per-point delta Igor itself uses; ``ScanSize``/``ScanPoints`` in the note, the scan length over the
number of points, differs from it by a factor ``(n - 1) / n``). Asylum stores heights in metres with
an empty data unit; a channel counts as a height when its data unit is a length or, with no unit, its
label names a height (``Height``, ``ZSensor``). As in Gwyddion's importer, image row ``r``, column ``c``
is wave point ``(x=c, y=r)`` and the rows are then flipped (Igor draws y upwards).

``igor2`` is LGPL-3.0-or-later: an optional, unmodified, separately installed library that this
Apache-2.0 project only imports, which the LGPL allows; nothing of it is copied here.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .scan import (
    AfmFileError,
    AfmReaderMissingError,
    AfmScan,
    choose_channel,
    length_to_nm,
    length_to_nm_or_none,
    library_error,
    quiet_library,
)

__all__ = ["read_ibw"]

HEIGHT_LABEL = re.compile(r"height|zsensor", re.IGNORECASE)


def _decode(value: bytes | str) -> str:
    return value.decode("latin-1") if isinstance(value, bytes) else str(value)


def _note(note: bytes) -> dict[str, str]:
    fields: dict[str, str] = {}
    for line in _decode(note).replace("\r", "\n").split("\n"):
        key, sep, value = line.partition(":")
        if sep and key.strip() and key.strip() not in fields:
            fields[key.strip()] = value.strip()
    return fields


def read_ibw(path: Path, channel: str | None = None) -> AfmScan:
    """The height channel ``channel`` (a layer label; None: the first height layer) of an ``.ibw`` file."""
    try:
        from igor2 import binarywave
    except ImportError as exc:
        raise AfmReaderMissingError("Asylum/Igor .ibw", "igor2") from exc
    with open(path, "rb") as fh:
        head = fh.read(2)
    if len(head) < 2 or (head[0] not in (1, 2, 3, 5) and head[1] not in (1, 2, 3, 5)):
        raise AfmFileError(path, "not an Igor binary wave (unknown version field)")
    try:
        with quiet_library("igor2", "igor2.binarywave"):
            wave = binarywave.load(str(path))["wave"]
        data = np.asarray(wave["wData"])
        header = wave["wave_header"]
        labels = [[_decode(x) for x in dim] for dim in wave.get("labels", [[], [], [], []])]
    except Exception as exc:  # noqa: BLE001 - a damaged wave raises anything from the parser
        raise library_error(path, "Igor binary wave", exc) from None
    if data.ndim == 2:
        data = data[:, :, np.newaxis]
    if data.ndim != 3 or "sfA" not in header:
        raise AfmFileError(path, f"the wave is not an image (shape {data.shape})")
    layer_labels = labels[2][1:] if len(labels) > 2 and len(labels[2]) > 1 else []
    names = tuple(layer_labels[k] if k < len(layer_labels) and layer_labels[k] else f"layer{k}"
                  for k in range(data.shape[2]))
    data_unit = _decode(wave.get("data_units", b"") or b"") or _decode(b"".join(header.get("dataUnits", [])))
    heights = [n for n in names if (length_to_nm_or_none(data_unit) is not None) or
               (not data_unit and HEIGHT_LABEL.search(n))]
    chosen = names[choose_channel(path, names, heights, channel)]
    z_nm = length_to_nm(data_unit or "m", path=path, what=f"height of {chosen!r}")
    dim_units = header.get("dimUnits")
    xy_unit = _decode(b"".join(dim_units[0])) if dim_units is not None else "m"
    xy_nm = length_to_nm(xy_unit or "m", path=path, what="lateral")
    sfa = header["sfA"]
    image = data[:, :, names.index(chosen)].T[::-1, :]
    meta = _note(wave.get("note", b""))
    meta.update({"wave_name": _decode(header.get("bname", b"")), "sfA_x_nm": float(sfa[0]) * xy_nm,
                 "sfA_y_nm": float(sfa[1]) * xy_nm})
    return AfmScan(height_nm=np.asarray(image, dtype=np.float64) * z_nm,
                   pixel_nm=(float(sfa[1]) * xy_nm, float(sfa[0]) * xy_nm), channel=chosen, format="ibw",
                   source=path, metadata=meta, channels=names)

