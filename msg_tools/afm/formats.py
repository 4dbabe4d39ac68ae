"""Which reader and writer handle which file: the format table, :func:`read_scan`, :func:`write_scan`.

The format is chosen by the file name's suffix (``FORMATS``); each reader then checks the file's own
signature, so a file that is not what its name says gives :class:`~.scan.AfmFileError`, as does a
truncated file or one without a height channel. The reader libraries (gwyfile, igor2, tifffile) are
imported only when a file of their format is read, so ``msg_tools`` and the simulated cell never
need them; a missing one gives :class:`~.scan.AfmReaderMissingError` naming ``pip install '.[afm]'``.
"""
from __future__ import annotations

import importlib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .scan import AfmFileError, AfmScan

__all__ = ["FORMATS", "FormatInfo", "format_of", "read_scan", "write_scan", "WRITABLE_SUFFIXES"]


@dataclass(frozen=True)
class FormatInfo:
    """One file format: its key, instrument, suffixes, the library that reads it and its licence."""

    key: str
    instrument: str
    suffixes: tuple[str, ...]
    library: str
    licence: str
    writable: bool


FORMATS: tuple[FormatInfo, ...] = (
    FormatInfo("gwy", "Gwyddion", (".gwy",), "gwyfile 0.3.0", "MIT", True),
    FormatInfo("ibw", "Asylum Research (Igor binary wave)", (".ibw",), "igor2 0.5.15", "LGPL-3.0-or-later", False),
    FormatInfo("spm", "Bruker / Veeco Nanoscope", (".spm", ".001"), "msg_tools.afm.nanoscope", "Apache-2.0", True),
    FormatInfo("jpk", "JPK / Bruker JPK (TIFF)", (".jpk",), "tifffile 2026.3.3", "BSD-3-Clause", False),
    FormatInfo("wsxm", "WSxM / Nanotec", (".top", ".stp"), "msg_tools.afm.wsxm", "Apache-2.0", True),
    FormatInfo("npy", "plain grid (NumPy)", (".npy",), "numpy", "BSD-3-Clause", True),
    FormatInfo("csv", "plain grid (text)", (".csv", ".txt"), "numpy", "BSD-3-Clause", True),
)

WRITABLE_SUFFIXES = tuple(s for f in FORMATS if f.writable for s in f.suffixes)
_NANOSCOPE_NUMBERED = re.compile(r"^\.\d{3}$")


def format_of(path: str | Path) -> FormatInfo:
    """The format of ``path`` by its suffix (Nanoscope's numbered ``.000``-``.999`` too)."""
    suffix = Path(path).suffix.lower()
    for info in FORMATS:
        if suffix in info.suffixes or (info.key == "spm" and _NANOSCOPE_NUMBERED.match(suffix)):
            return info
    known = ", ".join(s for f in FORMATS for s in f.suffixes)
    raise AfmFileError(path, f"unknown AFM file suffix {suffix or '(none)'!r} (known: {known})")


#: format key -> (module, reader, writer or None); imported on first use (the optional libraries)
_CODE = {"gwy": ("gwy", "read_gwy", "write_gwy"), "ibw": ("igor", "read_ibw", None),
         "spm": ("nanoscope", "read_nanoscope", "write_nanoscope"), "jpk": ("jpk", "read_jpk", None),
         "wsxm": ("wsxm", "read_wsxm", "write_wsxm"), "npy": ("grid", "read_grid", "write_grid"),
         "csv": ("grid", "read_grid", "write_grid")}


def _code(key: str, which: int) -> Callable:
    module, *names = _CODE[key]
    return getattr(importlib.import_module(f"{__package__}.{module}"), names[which])


def read_scan(path: str | Path, channel: str | None = None, *,
              pixel_nm: float | tuple[float, float] | None = None) -> AfmScan:
    """Read the height channel of an AFM file into an :class:`~.scan.AfmScan` (nm, Gwyddion's orientation).

    Parameters
    ----------
    path : str or Path
        ``.gwy``, ``.ibw``, ``.spm``/``.001``..., ``.jpk``, ``.top``/``.stp``, ``.npy``, ``.csv``/``.txt``.
    channel : str, optional
        The channel's name as the file names it (case-insensitive; ``msg-tools afm-info`` lists them).
        None: the format's first height channel (trace before retrace).
    pixel_nm : float or (float, float), optional
        Plain grids only: nm per pixel ``(dy, dx)`` (else the sidecar ``<stem>.json``). Instrument
        files take it from their own metadata and ignore this.

    Raises
    ------
    AfmFileError
        Unknown suffix, missing file, a file that is not what its name says, truncated, or without
        a height channel (one line naming the file and the reason).
    AfmReaderMissingError
        The format's optional library is not installed.
    """
    path = Path(path)
    info = format_of(path)
    if not path.is_file():
        raise AfmFileError(path, "no such file")
    reader = _code(info.key, 0)
    if info.key in ("npy", "csv"):
        return reader(path, channel, pixel_nm=pixel_nm)
    return reader(path, channel)


def write_scan(path: str | Path, height_nm: np.ndarray, pixel_nm: float | tuple[float, float], *,
               channel: str | None = None, metadata: dict[str, str] | None = None, atomic: bool = True) -> Path:
    """Write a height image (nm, row 0 at the top) as an instrument file that :func:`read_scan` reads back.

    The format follows the suffix: ``.gwy`` (Gwyddion, float64 metres), ``.top``/``.stp`` (WSxM, int16
    over the image's range: quantised to range / 65535), ``.spm`` (Nanoscope 9, int32), ``.npy``/
    ``.csv``/``.txt`` (plain grid + sidecar JSON). With ``atomic`` (the default) the file is written
    to ``.<stem>.partial<suffix>`` beside it, fsynced and renamed, so a reader never sees half a file; the
    virtual lab passes ``atomic=False`` to play a half-written upload.
    """
    path = Path(path)
    info = format_of(path)
    if not info.writable:
        raise ValueError(f"{info.instrument} files cannot be written here (writable: {', '.join(WRITABLE_SUFFIXES)})")
    height = np.asarray(height_nm, dtype=np.float64)
    if height.ndim != 2 or not np.isfinite(height).all():
        raise ValueError(f"height_nm must be a finite 2-D array, not shape {height.shape}")
    pixel = tuple(float(v) for v in np.broadcast_to(np.asarray(pixel_nm, dtype=np.float64), (2,)))
    kwargs = {"metadata": metadata}
    if channel is not None:
        kwargs["channel"] = channel
    if info.key in ("npy", "csv"):
        kwargs["sidecar"] = path
    target = path.with_name(f".{path.stem}.partial{path.suffix}") if atomic else path
    _code(info.key, 1)(target, height, pixel, **kwargs)
    if atomic:
        with open(target, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(target, path)
    return path
