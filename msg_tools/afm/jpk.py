"""JPK image files (``.jpk``: TIFF with JPK's private tags), read with ``tifffile`` (BSD-3-Clause).

The first IFD carries the scan grid (``0x8042``/``0x8043``: u and v lengths in metres,
``0x8045``: reflect); each further IFD is one channel (``0x8050``: name, ``0x8051``: retrace) of raw
integers with a chain of calibration slots (``0x8080``: count, ``0x8081``: the default slot; slot
``i`` at ``0x8090 + 0x30 i``: name, ``0x80A2``: unit, ``0x80A3``: scaling type, ``0x80A4``: multiplier,
``0x80A5``: offset). As Gwyddion's JPK importer does, the value is ``raw * multiplier + offset`` of the
default slot (JPK writes each slot's linear scaling relative to the raw integers) and the rows are
flipped unless the grid says *reflect*. Channels are named ``<name>_trace`` / ``<name>_retrace``
(``height_trace``); a height channel has a length unit and "height" in its name.
"""
from __future__ import annotations

import struct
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

__all__ = ["read_jpk", "TAG_U_LENGTH", "TAG_V_LENGTH", "TAG_REFLECT", "TAG_CHANNEL", "TAG_RETRACE"]

TAG_U_LENGTH, TAG_V_LENGTH, TAG_THETA, TAG_REFLECT = 0x8042, 0x8043, 0x8044, 0x8045
TAG_CHANNEL, TAG_RETRACE = 0x8050, 0x8051
TAG_SLOT_COUNT, TAG_DEFAULT_SLOT = 0x8080, 0x8081
SLOT_NAME, SLOT_UNIT, SLOT_SCALING, SLOT_MULTIPLY, SLOT_OFFSET, SLOT_STRIDE = 0x8090, 0x80A2, 0x80A3, 0x80A4, \
    0x80A5, 0x30


def _tags(page) -> dict[int, object]:
    return {tag.code: tag.value for tag in page.tags}


def _calibration(tags: dict[int, object]) -> tuple[float, float, str]:
    """(multiplier, offset, unit) of the channel's default slot."""
    slot = tags.get(TAG_DEFAULT_SLOT)
    for i in range(int(tags.get(TAG_SLOT_COUNT, 0))):
        if tags.get(SLOT_NAME + SLOT_STRIDE * i) == slot:
            if tags.get(SLOT_SCALING + SLOT_STRIDE * i) != "LinearScaling":
                return 1.0, 0.0, ""
            return (float(tags[SLOT_MULTIPLY + SLOT_STRIDE * i]), float(tags[SLOT_OFFSET + SLOT_STRIDE * i]),
                    str(tags.get(SLOT_UNIT + SLOT_STRIDE * i, "")))
    return 1.0, 0.0, ""


def _check_complete(path: Path, tif) -> None:
    """:class:`AfmFileError` if an IFD points past the end of the file (tifffile only logs it and stops)."""
    size = Path(path).stat().st_size
    pages = list(tif.pages)
    for page in pages:
        if any(o + c > size for o, c in zip(page.dataoffsets, page.databytecounts)):
            raise AfmFileError(path, f"truncated JPK file: image data past its end ({size} bytes)")
    if pages and not tif.is_bigtiff:
        order = tif.byteorder
        with open(path, "rb") as fh:
            fh.seek(pages[-1].offset)
            count = struct.unpack(order + "H", fh.read(2))[0]
            fh.seek(pages[-1].offset + 2 + 12 * count)
            tail = fh.read(4)
        following = struct.unpack(order + "I", tail)[0] if len(tail) == 4 else size
        if following >= size:
            raise AfmFileError(path, f"truncated JPK file: its channel {len(pages)} points past the end "
                                     f"({size} bytes)")


def read_jpk(path: Path, channel: str | None = None) -> AfmScan:
    """The height channel ``channel`` (None: the first ``*height*_trace``) of a JPK ``.jpk`` image."""
    try:
        import tifffile
    except ImportError as exc:
        raise AfmReaderMissingError("JPK .jpk", "tifffile") from exc
    with open(path, "rb") as fh:
        if fh.read(4) not in (b"MM\x00\x2a", b"II\x2a\x00"):
            raise AfmFileError(path, "not a JPK image (not a TIFF file)")
    try:
        with quiet_library("tifffile"), tifffile.TiffFile(str(path)) as tif:
            _check_complete(path, tif)
            grid = _tags(tif.pages[0])
            if TAG_U_LENGTH not in grid or TAG_V_LENGTH not in grid:
                raise AfmFileError(path, "a TIFF file without JPK's scan grid tags (not a JPK image)")
            pages = []
            for page in tif.pages[1:]:
                tags = _tags(page)
                if TAG_CHANNEL in tags:
                    pages.append((page, tags))
            if not pages:
                raise AfmFileError(path, "the JPK file holds no channel")
            entries = []
            for page, tags in pages:
                name = f"{tags[TAG_CHANNEL]}_{'retrace' if tags.get(TAG_RETRACE) else 'trace'}"
                entries.append((name, page, tags))
            names = tuple(e[0] for e in entries)
            heights = sorted((e[0] for e in entries if "height" in e[0].lower()
                              and length_to_nm_or_none(_calibration(e[2])[2]) is not None),
                             key=lambda name: name.endswith("_retrace"))
            name, page, tags = entries[choose_channel(path, names, heights, channel)]
            raw = page.asarray().astype(np.float64)
    except AfmFileError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged TIFF raises anything from the parser
        raise library_error(path, "JPK file", exc) from None
    multiplier, offset, unit = _calibration(tags)
    z_nm = length_to_nm(unit, path=path, what=f"height of {name!r}")
    image = raw * multiplier + offset
    if not grid.get(TAG_REFLECT):
        image = image[::-1, :]
    rows, cols = image.shape
    u_nm, v_nm = float(grid[TAG_U_LENGTH]) * 1e9, float(grid[TAG_V_LENGTH]) * 1e9
    meta = {"u_length_nm": u_nm, "v_length_nm": v_nm, "grid_theta_rad": float(grid.get(TAG_THETA, 0.0)),
            "reflect": bool(grid.get(TAG_REFLECT)), "default_slot": str(tags.get(TAG_DEFAULT_SLOT, ""))}
    return AfmScan(height_nm=image * z_nm, pixel_nm=(v_nm / rows, u_nm / cols), channel=name, format="jpk",
                   source=path, metadata=meta, channels=names)
