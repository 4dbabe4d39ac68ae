"""The AFM scan record every reader returns, and the errors of the readers.

Orientation convention (the same for every format)
---------------------------------------------------
``height_nm[0, 0]`` is the **top-left pixel of the image as Gwyddion displays it**: row 0 is the top
row of that picture and rows go down it, column 0 is its left column and columns go right. Each reader
applies the flips Gwyddion's own importer applies for that format (Igor waves and JPK/Nanoscope TIFF or
raw data store the first line at the bottom and are flipped up-down; WSxM stores the image rotated by
180 degrees), so a scan read here and the same file opened in Gwyddion show the same picture with
the same pixel at the same index. ``pixel_nm = (dy_nm, dx_nm)`` is the distance between neighbouring
pixel centres down the rows and along the columns.

Heights are in nm as the file stores them (no levelling, no offset removed) except where the format
only stores a height *range* (WSxM integer data: 0 nm is the lowest pixel; see :mod:`.wsxm`).
"""
from __future__ import annotations

import logging
import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

__all__ = ["AfmScan", "AfmFileError", "AfmReaderMissingError", "LENGTH_UNITS_NM", "length_to_nm",
           "length_to_nm_or_none", "choose_channel", "library_error", "quiet_library"]

#: nm per unit of every length unit the instrument formats write (µ/u/~ spellings of micrometres).
LENGTH_UNITS_NM: Mapping[str, float] = MappingProxyType({
    "m": 1e9, "mm": 1e6, "um": 1e3, "µm": 1e3, "μm": 1e3, "~m": 1e3, "nm": 1.0, "a": 0.1, "å": 0.1,
    "Å": 0.1, "angstrom": 0.1, "pm": 1e-3,
})


class AfmFileError(ValueError):
    """A file that is not what its name says, is truncated, or has no height channel.

    The message is one line that names the file and the reason (``msg-tools afm-info`` prints it
    as it is and exits with status 2).
    """

    def __init__(self, path: str | Path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class AfmReaderMissingError(ImportError):
    """The optional reader library of a format is not installed (``pip install .[afm]``)."""

    def __init__(self, fmt: str, module: str):
        self.format = fmt
        super().__init__(f"reading/writing {fmt} files needs the Python package {module!r}, which is not "
                         f"installed: pip install '.[afm]' (or `make setup`)", name=module)


def length_to_nm(unit: str, *, path: str | Path = "", what: str = "length") -> float:
    """nm per ``unit`` (``"um"``, ``"nm"``, ``"m"``, ...); :class:`AfmFileError` for a non-length unit."""
    key = unit.strip()
    factor = LENGTH_UNITS_NM.get(key, LENGTH_UNITS_NM.get(key.lower()))
    if factor is None:
        raise AfmFileError(path, f"the {what} unit {unit!r} is not a length (no height channel?)")
    return factor


@contextmanager
def quiet_library(*names: str) -> Iterator[None]:
    """Mute the ``logging`` loggers of reader libraries while they parse (igor2 and tifffile log what
    they then raise or skip; the reader reports it once, as an :class:`AfmFileError`)."""
    loggers = [logging.getLogger(name) for name in names]
    before = [lg.disabled for lg in loggers]
    for lg in loggers:
        lg.disabled = True
    try:
        yield
    finally:
        for lg, was in zip(loggers, before):
            lg.disabled = was


def library_error(path: str | Path, what: str, exc: BaseException) -> AfmFileError:
    """One line for an exception a reader library raised on a damaged file (its message cut to 100 chars)."""
    text = " ".join(str(exc).split())
    text = text if len(text) <= 100 else text[:97] + "..."
    return AfmFileError(path, f"truncated or damaged {what} ({type(exc).__name__}: {text})")


def length_to_nm_or_none(unit: str) -> float | None:
    """nm per ``unit``, or None for an empty or non-length unit (to tell height channels apart)."""
    key = unit.strip()
    return LENGTH_UNITS_NM.get(key, LENGTH_UNITS_NM.get(key.lower())) if key else None


def choose_channel(path: str | Path, names: Sequence[str], heights: Sequence[str], channel: str | None) -> int:
    """Index in ``names`` of ``channel`` (case-insensitive) or, for None, of the first of ``heights``.

    ``heights`` are the height channels in order of preference (trace before retrace).
    """
    if channel is None:
        if not heights:
            raise AfmFileError(path, f"no height channel (channels: {', '.join(names)})")
        return list(names).index(heights[0])
    for i, name in enumerate(names):
        if name.lower() == channel.lower():
            return i
    raise AfmFileError(path, f"no channel {channel!r} (channels: {', '.join(names)})")


@dataclass(frozen=True)
class AfmScan:
    """One height channel of an AFM file, in nm, in the orientation convention of this module.

    Parameters
    ----------
    height_nm : ndarray, shape (rows, cols), float64
        Heights (nm). Row 0 is the top row of the image as Gwyddion displays it, column 0 its left
        column. Stored read-only.
    pixel_nm : (float, float)
        ``(dy_nm, dx_nm)``: nm between pixel centres down the rows and along the columns, from the
        file's own metadata (or the stated pixel size of a plain grid).
    channel : str
        The channel's name as the file names it (e.g. ``"HeightTracee"``, ``"height_trace"``).
    format : str
        The format key (``"gwy"``, ``"ibw"``, ``"spm"``, ``"jpk"``, ``"wsxm"``, ``"npy"``, ``"csv"``).
    source : Path
        The file it was read from.
    metadata : mapping
        What the file says besides the heights (scan size, instrument settings, ...), read-only.
    channels : tuple of str
        Every channel the file holds (height or not), for error messages and ``afm-info``.
    """

    height_nm: np.ndarray
    pixel_nm: tuple[float, float]
    channel: str
    format: str
    source: Path
    metadata: Mapping[str, Any] = field(default_factory=dict)
    channels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        height = np.array(self.height_nm, dtype=np.float64)
        if height.ndim != 2 or min(height.shape) < 2:
            raise AfmFileError(self.source, f"channel {self.channel!r} is not a 2-D image (shape {height.shape})")
        if not np.isfinite(height).all():
            raise AfmFileError(self.source, f"channel {self.channel!r} holds non-finite heights")
        dy, dx = (float(v) for v in self.pixel_nm)
        if not (math.isfinite(dy) and math.isfinite(dx) and dy > 0 and dx > 0):
            raise AfmFileError(self.source, f"pixel size {self.pixel_nm} nm is not positive and finite")
        height.flags.writeable = False
        object.__setattr__(self, "height_nm", height)
        object.__setattr__(self, "pixel_nm", (dy, dx))
        object.__setattr__(self, "source", Path(self.source))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))
        object.__setattr__(self, "channels", tuple(self.channels) or (self.channel,))

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` in pixels."""
        return self.height_nm.shape

    @property
    def size_nm(self) -> tuple[float, float]:
        """``(height_nm, width_nm)`` of the scanned area: pixels times pixel size."""
        return self.shape[0] * self.pixel_nm[0], self.shape[1] * self.pixel_nm[1]

    def summary(self) -> str:
        """A few lines for people: format, channel, shape, pixel size, scan size, height range."""
        h = self.height_nm
        return "\n".join([
            f"file:       {self.source}",
            f"format:     {self.format}",
            f"channel:    {self.channel}"
            + (f"   (channels: {', '.join(self.channels)})" if len(self.channels) > 1 else ""),
            f"shape:      {self.shape[0]} x {self.shape[1]} px (rows x cols)",
            f"pixel:      {self.pixel_nm[0]:.6g} x {self.pixel_nm[1]:.6g} nm (dy x dx)",
            f"scan size:  {self.size_nm[0] / 1e3:.6g} x {self.size_nm[1] / 1e3:.6g} um",
            f"height:     {h.min():.6g} .. {h.max():.6g} nm (mean {h.mean():.6g}, RMS about mean "
            f"{h.std():.4g} nm)",
        ])
