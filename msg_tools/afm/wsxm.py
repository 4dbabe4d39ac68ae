"""WSxM images (``.top`` topography, ``.stp``, any ``SxM Image file``), read and written here.

Why a reader of our own: no maintained, permissively licensed Python package reads WSxM images (the
one that does, AFMReader, is GPL-3.0 and truncates the Z amplitude to an integer, a 1.25 % height
error on the test file), and the format is a short documented text header plus a raw array, which
is less code than wrapping a library would be.

The format: the lines ``WSxM file copyright ...``, ``SxM Image file``, ``Image header size: N``,
then ``[Section]`` blocks of ``Key: value`` lines ending with ``[Header end]``; the image follows at
byte ``N``, little-endian, ``Number of rows`` x ``Number of columns`` of ``Image Data Type``
(``short`` (the default) int16, ``integer`` int32, ``float``, ``double``). Lateral size:
``[Control] X Amplitude`` and ``Y Amplitude`` (with unit); heights: the stored range (``[Miscellaneous]
Minimum`` .. ``Maximum``, else the data's own) maps onto ``[General Info] Z Amplitude`` (with unit)
to its full precision, so the lowest pixel is 0 nm:

    h = (raw - raw_min) * Z_amplitude / (raw_max - raw_min)

(Gwyddion scales the same way and keeps the raw offset; the integer data carry no absolute height).
WSxM stores the picture rotated by 180 degrees with respect to Gwyddion's display (Gwyddion's importer
reverses rows and columns); the reader does the same, and the writer the inverse.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .scan import AfmFileError, AfmScan, length_to_nm, length_to_nm_or_none

__all__ = ["read_wsxm", "write_wsxm", "parse_header", "DATA_TYPES"]

FIRST_LINE = b"WSxM file copyright"
DATA_TYPES = {"short": "<i2", "integer": "<i4", "int": "<i4", "float": "<f4", "double": "<f8"}
_QUANTITY = re.compile(r"^\s*([-+0-9.eE]+)\s*(\S*)\s*$")


def parse_header(path: Path, blob: bytes) -> tuple[dict[str, str], int]:
    """``({"Section::Key": value}, header size in bytes)``; :class:`AfmFileError` if it is not WSxM."""
    if not blob.startswith(FIRST_LINE):
        raise AfmFileError(path, "not a WSxM file (no 'WSxM file copyright' first line)")
    match = re.search(rb"Image header size:\s*(\d+)", blob[:300])
    if not match:
        raise AfmFileError(path, "WSxM header without 'Image header size'")
    size = int(match.group(1))
    if size > len(blob) or b"[Header end]" not in blob[:size]:
        raise AfmFileError(path, f"truncated WSxM file: the header of {size} bytes has no [Header end]")
    fields: dict[str, str] = {}
    section = ""
    for line in blob[:size].decode("latin-1").splitlines():
        line = line.strip()
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
        elif ":" in line and section:
            key, _, value = line.partition(":")
            fields[f"{section}::{key.strip()}"] = value.strip()
    return fields, size


def _quantity(path: Path, fields: dict[str, str], key: str) -> tuple[float, str]:
    text = fields.get(key)
    match = _QUANTITY.match(text or "")
    if not match:
        raise AfmFileError(path, f"WSxM header lacks a valid '{key.split('::')[1]}' ({text!r})")
    return float(match.group(1)), match.group(2)


def read_wsxm(path: Path, channel: str | None = None) -> AfmScan:
    """The image of a WSxM file (one channel per file: ``Acquisition channel``, e.g. ``Topography``)."""
    blob = Path(path).read_bytes()
    fields, size = parse_header(path, blob)
    name = fields.get("General Info::Acquisition channel", "Topography") or "Topography"
    if channel is not None and channel.lower() != name.lower():
        raise AfmFileError(path, f"no channel {channel!r} (channels: {name})")
    try:
        rows = int(fields["General Info::Number of rows"])
        cols = int(fields["General Info::Number of columns"])
    except (KeyError, ValueError):
        raise AfmFileError(path, "WSxM header lacks 'Number of rows'/'Number of columns'") from None
    kind = fields.get("General Info::Image Data Type", "short").lower()
    if kind not in DATA_TYPES:
        raise AfmFileError(path, f"unknown WSxM data type {kind!r}")
    dtype = np.dtype(DATA_TYPES[kind])
    need = rows * cols * dtype.itemsize
    if len(blob) - size < need:
        raise AfmFileError(path, f"truncated WSxM file: {len(blob) - size} data bytes, {rows} x {cols} {kind} "
                                 f"need {need}")
    z_amp, z_unit = _quantity(path, fields, "General Info::Z Amplitude")
    if length_to_nm_or_none(z_unit) is None:
        raise AfmFileError(path, f"no height channel: {name!r} is in {z_unit or 'no unit'!r}, not a length")
    x_amp, x_unit = _quantity(path, fields, "Control::X Amplitude")
    y_amp, y_unit = _quantity(path, fields, "Control::Y Amplitude")
    raw = np.frombuffer(blob, dtype=dtype, count=rows * cols, offset=size).reshape(rows, cols)
    raw = raw[::-1, ::-1].astype(np.float64)
    try:
        lo = float(fields["Miscellaneous::Minimum"])
        hi = float(fields["Miscellaneous::Maximum"])
    except (KeyError, ValueError):
        lo, hi = float(raw.min()), float(raw.max())
    z_nm = z_amp * length_to_nm(z_unit, path=path)
    height = (raw - lo) * (z_nm / (hi - lo)) if hi > lo else np.zeros_like(raw)
    meta = dict(fields)
    meta["z_amplitude_nm"] = z_nm
    return AfmScan(height_nm=height, pixel_nm=(y_amp * length_to_nm(y_unit, path=path) / rows,
                                               x_amp * length_to_nm(x_unit, path=path) / cols),
                   channel=name, format="wsxm", source=path, metadata=meta, channels=(name,))


def _header(rows: int, cols: int, pixel_nm: tuple[float, float], z_amp_nm: float, lo: int, hi: int,
            channel: str, extra: dict[str, str]) -> bytes:
    lines = ["[Control]", "", f"    X Amplitude: {cols * pixel_nm[1]!r} nm",
             f"    Y Amplitude: {rows * pixel_nm[0]!r} nm", "", "[General Info]", "",
             f"    Acquisition channel: {channel}", "    Head type: AFM", "    Image Data Type: short",
             f"    Number of columns: {cols}", f"    Number of rows: {rows}", f"    Z Amplitude: {z_amp_nm!r} nm",
             "", "[Miscellaneous]", "", f"    Maximum: {hi}", f"    Minimum: {lo}"]
    lines += [f"    {k}: {v}" for k, v in extra.items()]
    lines += ["", "[Header end]", ""]
    body = "\r\n".join(lines).encode("latin-1")
    size = 0
    while True:   # the size line counts itself: iterate until the number of digits is stable
        head = b"WSxM file copyright UAM\r\nSxM Image file\r\n" + f"Image header size: {size}\r\n\r\n".encode()
        if len(head) + len(body) == size:
            return head + body
        size = len(head) + len(body)


def write_wsxm(path: Path, height_nm: np.ndarray, pixel_nm: tuple[float, float], *, channel: str = "Topography",
               metadata: dict[str, str] | None = None) -> None:
    """Write a WSxM ``.top`` as an instrument does: int16 data over the full range, header with Z amplitude.

    The heights are quantised to ``Z amplitude / 65535`` (the instrument's own resolution); the
    lowest pixel reads back as 0 nm.
    """
    height = np.asarray(height_nm, dtype=np.float64)
    rows, cols = height.shape
    h_lo, h_hi = float(height.min()), float(height.max())
    span = h_hi - h_lo
    lo, hi = -32768, 32767
    raw = np.zeros_like(height) + lo if span <= 0 else np.rint((height - h_lo) / span * (hi - lo)) + lo
    data = raw[::-1, ::-1].astype("<i2")
    header = _header(rows, cols, pixel_nm, span, lo, hi, channel, dict(metadata or {}))
    with open(path, "wb") as fh:
        fh.write(header)
        fh.write(data.tobytes())
