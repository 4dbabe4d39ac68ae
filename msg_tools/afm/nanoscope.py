"""Bruker / Veeco Nanoscope files (``.spm``, ``.001`` ...; version 4.3 and later), read and written here.

Why a reader of our own: pySPM (Apache-2.0) has a Bruker reader, but ``import pySPM.Bruker`` runs
the package's ``__init__``, which imports its ToF-SIMS PCA module and with it pandas and
scikit-learn (about 140 MB with joblib, threadpoolctl, cloudpickle; measured with ``pip install
--target``) on top of IPython/seaborn that its metadata requires, to parse a text header of a few
dozen lines. The header is documented (Bruker's "NanoScope file format" notes) and Gwyddion's
importer spells out the scaling; this module reads what both describe, in ~100 lines, and was
checked against pySPM 0.6.3 on the files its writer makes (docs/afm.md).

The format: a text header of ``\\Key: value`` lines in ``\\*Section`` blocks, from ``\\*File list`` to
``\\*File list end``; each image is one ``\\*Ciao image list`` block with ``Data offset``, ``Data length``,
``Samps/line`` (columns), ``Number of lines`` (rows), ``Bytes/pixel``, ``Scan Size: X Y unit``,
``Line Direction`` and ``@2:Image Data: S [Height] "Height"``. Heights (Gwyddion's
``get_physical_scale``)::

    h = raw / 256**bytes_per_pixel * hard_value * sensitivity

with ``@2:Z scale: V [Sens. ZsensSens] (hard scale V/LSB) hard_value V`` and the soft scale
``@Sens. ZsensSens: V sensitivity nm/V`` found in the scanner / scan lists. The data are
little-endian integers (``Data length / (rows * cols)`` bytes each); the first stored line is the
bottom of the picture, so the rows are flipped (as Gwyddion does). Channels are named
``<name>_trace`` / ``<name>_retrace`` (``Height_trace``); a height channel's soft scale is in a
length per volt.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .scan import AfmFileError, AfmScan, choose_channel, length_to_nm, length_to_nm_or_none

__all__ = ["read_nanoscope", "write_nanoscope", "parse_header"]

FIRST_LINE = b"\\*File list"
END_LINE = b"\\*File list end"
_Z_SCALE = re.compile(r"^\s*\S+\s*\[([^\]]+)\]\s*\(([-+0-9.eE]+)\s*[^)]*\)\s*([-+0-9.eE]+)\s*(\S*)")
_KEY = re.compile(r"^((?:@\d+:)?[^:]+):(.*)$")   # "@2:Z scale: ...": the "@2:" belongs to the key
_IMAGE_DATA = re.compile(r'\[([^\]]*)\]\s*"([^"]*)"')


def parse_header(path: Path, blob: bytes) -> list[tuple[str, dict[str, str]]]:
    """The header's sections in order: ``[(section name, {lowercase key: value})]``."""
    if not blob.startswith(FIRST_LINE):
        raise AfmFileError(path, "not a Nanoscope file (no '\\*File list' first line)")
    end = blob.find(END_LINE)
    if end < 0:
        raise AfmFileError(path, "truncated Nanoscope file: the header has no '\\*File list end'")
    sections: list[tuple[str, dict[str, str]]] = []
    for raw in blob[:end].decode("latin-1").splitlines():
        line = raw.strip().lstrip("\\")
        if line.startswith("*"):
            sections.append((line[1:].strip(), {}))
        elif sections and (match := _KEY.match(line)):
            sections[-1][1].setdefault(match.group(1).strip().lower(), match.group(2).strip())
    return sections


def _soft_scale(sections: list[tuple[str, dict[str, str]]], name: str) -> tuple[float, str] | None:
    for title, fields in sections:
        if "image list" in title.lower():
            continue
        value = fields.get(f"@{name}".lower())
        if value:
            parts = value.split()
            try:
                return float(parts[1]), parts[2] if len(parts) > 2 else ""
            except (IndexError, ValueError):
                return None
    return None


def _channel(path: Path, sections, fields: dict[str, str]) -> tuple[str, float | None]:
    """(name, nm per raw/256**bpp unit, or None for a non-height channel) of one image section."""
    match = _IMAGE_DATA.search(fields.get("@2:image data", ""))
    name = match.group(2) if match else fields.get("@2:image data", "image")
    direction = "retrace" if fields.get("line direction", "Trace").lower() == "retrace" else "trace"
    scale = _Z_SCALE.match(fields.get("@2:z scale", ""))
    nm_per_unit = None
    if scale:
        soft = _soft_scale(sections, scale.group(1))
        if soft is not None:
            unit = soft[1].split("/")[0]
            factor = length_to_nm_or_none(unit)
            if factor is not None:
                nm_per_unit = float(scale.group(3)) * soft[0] * factor
    return f"{name}_{direction}", nm_per_unit


def read_nanoscope(path: Path, channel: str | None = None) -> AfmScan:
    """The height channel ``channel`` (None: the first height channel, trace first) of a Nanoscope file."""
    blob = Path(path).read_bytes()
    sections = parse_header(path, blob)
    images = [(fields, *_channel(path, sections, fields)) for title, fields in sections
              if "image list" in title.lower()]
    if not images:
        raise AfmFileError(path, "the Nanoscope file holds no image")
    names = tuple(name for _, name, _ in images)
    heights = sorted((im[1] for im in images if im[2] is not None), key=lambda name: name.endswith("_retrace"))
    fields, name, nm_per_unit = images[choose_channel(path, names, heights, channel)]
    if nm_per_unit is None:
        raise AfmFileError(path, f"channel {name!r} is not a height (its Z scale is not a length)")
    try:
        offset, length = int(fields["data offset"]), int(fields["data length"])
        cols, rows = int(fields["samps/line"]), int(fields["number of lines"])
        qbpp = int(fields.get("bytes/pixel", "2"))
        size = fields["scan size"].split()
    except (KeyError, ValueError):
        raise AfmFileError(path, f"image {name!r} lacks data offset/length, size or scan size") from None
    bpp = length // (rows * cols) if rows * cols else 0
    if bpp not in (2, 4):
        raise AfmFileError(path, f"image {name!r}: {length} bytes for {rows} x {cols} px")
    if offset + rows * cols * bpp > len(blob):
        raise AfmFileError(path, f"truncated Nanoscope file: image {name!r} needs bytes up to "
                                 f"{offset + rows * cols * bpp}, the file has {len(blob)}")
    raw = np.frombuffer(blob, dtype="<i2" if bpp == 2 else "<i4", count=rows * cols, offset=offset)
    height = raw.reshape(rows, cols)[::-1, :].astype(np.float64) * (nm_per_unit / 256.0 ** qbpp)
    unit = (size[2] if len(size) > 2 else size[-1]).replace("~", "u")
    xy_nm = length_to_nm(unit, path=path, what="scan size")
    x_nm = float(size[0]) * xy_nm
    y_nm = float(size[1]) * xy_nm if len(size) > 2 else x_nm
    meta = {f"{title}::{k}": v for title, f in sections if "image list" not in title.lower() for k, v in f.items()}
    meta.update({f"image::{k}": v for k, v in fields.items()})
    return AfmScan(height_nm=height, pixel_nm=(y_nm / rows, x_nm / cols), channel=name, format="spm",
                   source=path, metadata=meta, channels=names)


def write_nanoscope(path: Path, height_nm: np.ndarray, pixel_nm: tuple[float, float], *, channel: str = "Height",
                    metadata: dict[str, str] | None = None, sensitivity_nm_per_v: float = 24.42) -> None:
    """Write one trace height image as a Nanoscope 9 ``.spm`` (int32, header padded to 40960 bytes)."""
    height = np.asarray(height_nm, dtype=np.float64)
    rows, cols = height.shape
    span_v = float(f"{max(float(np.abs(height).max()) * 2.0 / sensitivity_nm_per_v, 1e-6) * 1.01:.9f}")  # full scale
    nm_per_lsb = span_v * sensitivity_nm_per_v / 2.0 ** 32
    raw = np.rint(height[::-1, :] / nm_per_lsb).astype("<i4")
    data_offset = 40960
    lines = ["\\*File list", "\\Version: 0x09400202", "\\Data length: 40960", "\\*Scanner list",
             f"\\@Sens. ZsensSens: V {sensitivity_nm_per_v!r} nm/V", "\\*Ciao scan list",
             f"\\Scan Size: {cols * pixel_nm[1]:.9g} {rows * pixel_nm[0]:.9g} nm", f"\\Samps/line: {cols}",
             f"\\Lines: {rows}", "\\*Ciao image list", f"\\Data offset: {data_offset}",
             f"\\Data length: {raw.nbytes}", "\\Bytes/pixel: 4", f"\\Samps/line: {cols}",
             f"\\Number of lines: {rows}", f"\\Scan Size: {cols * pixel_nm[1]:.9g} {rows * pixel_nm[0]:.9g} nm",
             "\\Aspect Ratio: 1:1", "\\Line Direction: Trace", f"\\@2:Image Data: S [Height] \"{channel}\"",
             f"\\@2:Z scale: V [Sens. ZsensSens] ({span_v / 65536:.12f} V/LSB) {span_v:.9f} V",
             "\\@2:Z offset: V [Sens. ZsensSens] (0 V/LSB) 0 V"]
    lines += [f"\\{k}: {v}" for k, v in (metadata or {}).items()]
    lines += ["\\*File list end"]
    header = ("\r\n".join(lines) + "\r\n\x1a").encode("latin-1")
    if len(header) > data_offset:
        raise ValueError("metadata too long for the Nanoscope header")
    with open(path, "wb") as fh:
        fh.write(header + b"\0" * (data_offset - len(header)))
        fh.write(raw.tobytes())
