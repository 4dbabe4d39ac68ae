"""Gwyddion native files (``.gwy``), read and written with ``gwyfile`` (MIT).

A ``.gwy`` file is a serialised ``GwyContainer``; each channel ``/N/data`` is a ``GwyDataField``
stored row-major with row 0 at the top of the picture, exactly as Gwyddion displays it, so no flip
is needed. Lateral and height units come from the fields' ``si_unit_xy`` and ``si_unit_z``
(SI base units, metres, as Gwyddion writes them).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .scan import AfmFileError, AfmReaderMissingError, AfmScan, choose_channel, length_to_nm, library_error

__all__ = ["read_gwy", "write_gwy", "MAGIC"]

MAGIC = b"GWYP"


def _gwyfile():
    try:
        import gwyfile
    except ImportError as exc:
        raise AfmReaderMissingError("Gwyddion .gwy", "gwyfile") from exc
    return gwyfile


def _unit(si_unit: Any) -> str:
    return "m" if si_unit is None else str(si_unit.get("unitstr", "") or "")


def read_gwy(path: Path, channel: str | None = None) -> AfmScan:
    """The height channel ``channel`` (title; None: the first channel in metres) of a ``.gwy`` file."""
    gwyfile = _gwyfile()
    with open(path, "rb") as fh:
        if fh.read(4) != MAGIC:
            raise AfmFileError(path, "not a Gwyddion file (no GWYP magic)")
    try:
        container = gwyfile.load(str(path))
        fields = gwyfile.util.get_datafields(container)
        images = {str(title): (field.data, field) for title, field in fields.items()}
    except Exception as exc:  # noqa: BLE001 - a damaged file raises anything from the parser
        raise library_error(path, "Gwyddion file", exc) from None
    if not images:
        raise AfmFileError(path, "the Gwyddion file holds no image channel")
    names = tuple(images)
    heights = [t for t in names if _unit(images[t][1].get("si_unit_z")) in ("m", "nm", "um", "µm")]
    chosen = names[choose_channel(path, names, heights, channel)]
    data, field = images[chosen]
    z_nm = length_to_nm(_unit(field.get("si_unit_z")), path=path, what=f"height of {chosen!r}")
    xy_nm = length_to_nm(_unit(field.get("si_unit_xy")), path=path, what="lateral")
    rows, cols = data.shape
    pixel = (float(field["yreal"]) * xy_nm / rows, float(field["xreal"]) * xy_nm / cols)
    meta = {"xreal_nm": float(field["xreal"]) * xy_nm, "yreal_nm": float(field["yreal"]) * xy_nm,
            "xoff_nm": float(field.get("xoff", 0.0)) * xy_nm, "yoff_nm": float(field.get("yoff", 0.0)) * xy_nm}
    for key, value in container.items():
        if key.startswith("/0/meta") or key.endswith("/title"):
            meta[key] = value
    return AfmScan(height_nm=np.asarray(data, dtype=np.float64) * z_nm, pixel_nm=pixel, channel=chosen,
                   format="gwy", source=path, metadata=meta, channels=names)


def write_gwy(path: Path, height_nm: np.ndarray, pixel_nm: tuple[float, float], *, channel: str = "Height",
              metadata: dict[str, str] | None = None) -> None:
    """Write one height channel as Gwyddion writes it (metres, row 0 at the top)."""
    objects = _gwyfile().objects
    GwyContainer, GwyDataField, GwySIUnit = objects.GwyContainer, objects.GwyDataField, objects.GwySIUnit
    height = np.ascontiguousarray(height_nm, dtype=np.float64) * 1e-9
    rows, cols = height.shape
    field = GwyDataField(height, xreal=cols * pixel_nm[1] * 1e-9, yreal=rows * pixel_nm[0] * 1e-9,
                         si_unit_xy=GwySIUnit(unitstr="m"), si_unit_z=GwySIUnit(unitstr="m"))
    container = GwyContainer()
    container["/0/data"] = field
    container["/0/data/title"] = channel
    if metadata:
        container["/0/meta"] = GwyContainer({str(k): str(v) for k, v in metadata.items()})
    with open(path, "wb") as fh:
        container.tofile(fh)
