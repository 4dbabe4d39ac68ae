"""Plain height grids (``.npy``, ``.csv``, ``.txt``) with a stated pixel size.

A plain grid carries no metadata, so the pixel size is stated: the ``pixel_nm`` argument, or a
sidecar JSON file beside the grid with the same stem (``scan.npy`` + ``scan.json``) holding
``{"pixel_nm": 1000.0}`` or ``{"pixel_nm": [dy_nm, dx_nm]}`` (and optionally ``"channel"``).
Heights are in nm; row 0 is the first row of the array / the first line of the text file and is
the top of the image. ``.csv`` is comma separated, ``.txt`` whitespace (or comma) separated;
``#`` starts a comment.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .scan import AfmFileError, AfmScan

__all__ = ["read_grid", "write_grid", "sidecar_path", "stated_pixel_nm"]


def sidecar_path(path: Path) -> Path:
    """The sidecar JSON of a plain grid: same folder and stem, suffix ``.json``."""
    return Path(path).with_suffix(".json")


def stated_pixel_nm(path: Path, pixel_nm: float | tuple[float, float] | None) -> tuple[float, float]:
    """``(dy, dx)`` nm from the argument, else from the sidecar; :class:`AfmFileError` if neither says."""
    if pixel_nm is None:
        side = sidecar_path(path)
        try:
            pixel_nm = json.loads(side.read_text())["pixel_nm"]
        except FileNotFoundError:
            raise AfmFileError(path, f"a plain grid needs its pixel size: pass pixel_nm (--pixel-nm) or write "
                                     f"{side.name} with {{\"pixel_nm\": ...}}") from None
        except (ValueError, KeyError, TypeError) as exc:
            raise AfmFileError(side, f"sidecar without a valid 'pixel_nm' ({type(exc).__name__}: {exc})") from None
    values = np.atleast_1d(np.asarray(pixel_nm, dtype=np.float64))
    if values.size not in (1, 2):
        raise AfmFileError(path, f"pixel_nm must be one number or [dy_nm, dx_nm], not {pixel_nm!r}")
    return (float(values[0]), float(values[-1]))


def read_grid(path: Path, channel: str | None = None, *,
              pixel_nm: float | tuple[float, float] | None = None) -> AfmScan:
    """A plain height grid (nm) with its stated pixel size."""
    pixel = stated_pixel_nm(path, pixel_nm)
    suffix = Path(path).suffix.lower()
    try:
        if suffix == ".npy":
            height = np.load(path, allow_pickle=False)
        else:
            text = Path(path).read_text(encoding="utf-8", errors="strict")
            first = next((ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), "")
            height = np.loadtxt(path, delimiter="," if (suffix == ".csv" or "," in first) else None, ndmin=2,
                                comments="#")
    except (ValueError, OSError, EOFError, UnicodeDecodeError) as exc:
        raise AfmFileError(path, f"not a readable {suffix} height grid ({type(exc).__name__}: {exc})") from None
    if height.dtype.kind not in "fiu":
        raise AfmFileError(path, f"a {suffix} grid of {height.dtype}, not of numbers")
    return AfmScan(height_nm=height, pixel_nm=pixel, channel=channel or "height", format=suffix[1:], source=path,
                   metadata={"pixel_source": "argument" if pixel_nm is not None else str(sidecar_path(path))})


def write_grid(path: Path, height_nm: np.ndarray, pixel_nm: tuple[float, float], *, channel: str = "height",
               metadata: dict[str, str] | None = None, sidecar: Path | None = None) -> None:
    """Write a plain grid (``.npy`` or ``.csv``/``.txt``, nm) and the sidecar JSON (pixel size) of ``sidecar``.

    ``sidecar`` is the grid's final name when ``path`` is a temporary one (default: ``path``).
    """
    height = np.asarray(height_nm, dtype=np.float64)
    path = Path(path)
    if path.suffix.lower() == ".npy":
        with open(path, "wb") as fh:
            np.save(fh, height)
    else:
        np.savetxt(path, height, delimiter="," if path.suffix.lower() == ".csv" else " ", fmt="%.9g")
    side = {"pixel_nm": [float(pixel_nm[0]), float(pixel_nm[1])], "channel": channel, "height_unit": "nm"}
    side.update(metadata or {})
    side_path = sidecar_path(Path(sidecar) if sidecar is not None else path)
    tmp = side_path.with_name(f".{side_path.name}.partial")
    tmp.write_text(json.dumps(side, indent=1) + "\n")
    os.replace(tmp, side_path)
