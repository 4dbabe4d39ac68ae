"""Levelling an AFM image on bare substrate: Gwyddion's standard steps, fitted outside the print.

Every step takes the height image ``z`` (nm, row 0 at the top, Gwyddion's orientation) and a boolean
``substrate`` mask (True = bare substrate to fit on, False = the printed footprint and its margin,
which the fits never see: a film is not a background). Coordinates of the fits are the pixel centres
mapped to ``x, y in [-1, 1]`` (column and row), which keeps the normal equations well conditioned.

The steps, under the names of Gwyddion's *Data Process* menu:

* **Plane level** (Level -> Plane Level): least-squares plane on the substrate, subtracted::

      min_{a,b,c} sum_{substrate} (z - a - b x - c y)^2                               (L1)

* **Align rows, median** (Correct Data -> Align Rows, method *Median*): each scan line ``r`` is
  shifted by the median of its substrate pixels, which removes the line-to-line offsets of the slow
  scan axis (a line with fewer than ``min_pixels`` substrate pixels takes the offset interpolated
  from its neighbours)::

      z[r, :] -= median_{c in substrate[r]} z[r, c]                                    (L2)

* **Polynomial level** (Level -> Polynomial Background, total degree ``n``, default 2: the bow of
  the piezo scanner)::

      min_{a_ij} sum_{substrate} (z - sum_{i+j<=n} a_ij x^i y^j)^2                     (L3)

* **Remove scars** (Correct Data -> Remove Scars): a scar is a run of at least ``min_length`` pixels
  along a line that sits above (or below) *both* the line above and the line below by more than
  ``threshold`` times the robust standard deviation ``sigma`` of the line-to-line differences
  (``sigma = 1.4826 * median(|z[r] - z[r-1]|)``); scar pixels are replaced by the mean of the pixels
  above and below. A ridge or step of the print is not a scar: it continues in the next line.

      scar(r, c)  <=>  min(|z[r,c] - z[r-1,c]|, |z[r,c] - z[r+1,c]|) > threshold * sigma,
                       same sign of both differences                                    (L4)

* **Zero mean** (Level -> Fix Zero / Zero Mean Value on the substrate mask): the substrate's mean
  height becomes 0 nm, the height origin of the print grid (heights above the substrate's mean)::

      z -= mean_{substrate} z                                                           (L5)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import ndimage

__all__ = ["plane_level", "align_rows", "polynomial_level", "remove_scars", "zero_mean", "level",
           "Levelled", "STEPS", "DEFAULT_STEPS", "MAX_FIT_PIXELS"]

#: At most this many substrate pixels enter a least-squares fit (an even subsample beyond it).
MAX_FIT_PIXELS = 32768


def _mask(z: np.ndarray, substrate: np.ndarray | None) -> np.ndarray:
    if substrate is None:
        return np.ones(z.shape, dtype=bool)
    mask = np.asarray(substrate, dtype=bool)
    if mask.shape != z.shape:
        raise ValueError(f"substrate mask {mask.shape} does not match the image {z.shape}")
    if mask.sum() < 16:
        raise ValueError(f"the substrate mask has {int(mask.sum())} pixels: too few to level on")
    return mask


def _coordinates(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = shape
    return np.linspace(-1.0, 1.0, rows), np.linspace(-1.0, 1.0, cols)


def _fit_polynomial(z: np.ndarray, substrate: np.ndarray, degree: int) -> np.ndarray:
    """The least-squares polynomial of total degree ``degree`` on the substrate, over the whole image."""
    y, x = _coordinates(z.shape)
    rr, cc = np.nonzero(substrate)
    if rr.size > MAX_FIT_PIXELS:
        step = rr.size // MAX_FIT_PIXELS + 1
        rr, cc = rr[::step], cc[::step]
    powers = [(i, j) for total in range(degree + 1) for j in range(total + 1) for i in (total - j,)]
    vy = np.vander(y, degree + 1, increasing=True)          # rows x (degree+1): y^j
    vx = np.vander(x, degree + 1, increasing=True)          # cols x (degree+1): x^i
    design = np.stack([vx[cc, i] * vy[rr, j] for i, j in powers], axis=1)
    coef, *_ = np.linalg.lstsq(design, z[rr, cc], rcond=None)
    table = np.zeros((degree + 1, degree + 1))               # table[j, i] = a_ij
    for (i, j), a in zip(powers, coef):
        table[j, i] = a
    return vy @ table @ vx.T


def plane_level(z: np.ndarray, substrate: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(L1): ``(z - plane, plane)`` with the plane fitted on the substrate pixels."""
    z = np.asarray(z, dtype=np.float64)
    background = _fit_polynomial(z, _mask(z, substrate), 1)
    return z - background, background


def polynomial_level(z: np.ndarray, substrate: np.ndarray | None = None, degree: int = 2
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(L3): ``(z - polynomial, polynomial)``, total degree ``degree`` fitted on the substrate pixels."""
    if degree < 0:
        raise ValueError("degree must be >= 0")
    z = np.asarray(z, dtype=np.float64)
    background = _fit_polynomial(z, _mask(z, substrate), degree)
    return z - background, background


def align_rows(z: np.ndarray, substrate: np.ndarray | None = None, min_pixels: int = 8
               ) -> tuple[np.ndarray, np.ndarray]:
    """(L2): ``(z - offsets[:, None], offsets)``: every row minus the median of its substrate pixels."""
    z = np.asarray(z, dtype=np.float64)
    mask = _mask(z, substrate)
    masked = np.where(mask, z, np.nan)
    counts = mask.sum(axis=1)
    good = counts >= min_pixels
    if not good.any():
        raise ValueError(f"no scan line has {min_pixels} substrate pixels to align on")
    offsets = np.full(z.shape[0], np.nan)
    offsets[good] = np.nanmedian(masked[good], axis=1)
    rows = np.arange(z.shape[0])
    offsets = np.interp(rows, rows[good], offsets[good])
    return z - offsets[:, None], np.broadcast_to(offsets[:, None], z.shape).copy()


def remove_scars(z: np.ndarray, substrate: np.ndarray | None = None, threshold: float = 6.0,
                 min_length: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """(L4): ``(z with scars replaced, scar mask)``; ``substrate`` is unused (scars cross the print too)."""
    z = np.asarray(z, dtype=np.float64)
    up = z[1:-1] - z[:-2]
    down = z[1:-1] - z[2:]
    sigma = 1.4826 * float(np.median(np.abs(np.diff(z, axis=0))))
    if sigma <= 0:
        return z.copy(), np.zeros(z.shape, dtype=bool)
    limit = threshold * sigma
    candidate = (np.minimum(np.abs(up), np.abs(down)) > limit) & (np.sign(up) == np.sign(down))
    runs, _ = ndimage.label(candidate, structure=np.array([[0, 0, 0], [1, 1, 1], [0, 0, 0]]))
    lengths = np.bincount(runs.ravel())
    long_enough = lengths >= min_length
    long_enough[0] = False
    scars = np.zeros(z.shape, dtype=bool)
    scars[1:-1] = long_enough[runs]
    fixed = z.copy()
    fixed[1:-1][scars[1:-1]] = (0.5 * (z[:-2] + z[2:]))[scars[1:-1]]
    return fixed, scars


def zero_mean(z: np.ndarray, substrate: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(L5): ``(z - mean, mean)`` with the mean over the substrate pixels (0 nm = the substrate's mean)."""
    z = np.asarray(z, dtype=np.float64)
    mean = float(z[_mask(z, substrate)].mean())
    return z - mean, np.full(z.shape, mean)


#: Gwyddion's name -> step function.
STEPS = {"plane level": plane_level, "align rows": align_rows, "polynomial level": polynomial_level,
         "remove scars": remove_scars, "zero mean": zero_mean}
#: The default sequence. The polynomial goes before the row alignment (a row's median is taken over other
#: columns in a line that crosses the print than in one that does not, so an unremoved bow would turn into
#: row offsets), the row offsets before the scars are looked for (an offset line looks like a scar the
#: whole line long); the polynomial and the row alignment are then fitted once more without the scars (a
#: least-squares fit is not robust to a 60 nm streak). On a synthetic scan with bow, tilt, row offsets and
#: scars (tests/test_afm_levelling.py) this leaves 0.3 nm RMS against the truth; the single pass in the
#: order of the menu (plane, align, polynomial, scars, zero) left 4.6 nm.
DEFAULT_STEPS: tuple[str, ...] = ("plane level", "polynomial level", "align rows", "remove scars",
                                  "polynomial level", "align rows", "zero mean")


@dataclass(frozen=True)
class Levelled:
    """The result of :func:`level`.

    Attributes
    ----------
    height_nm : ndarray
        The levelled image (nm; 0 nm = the substrate's mean).
    background_nm : ndarray
        What was subtracted (plane + row offsets + polynomial + zero), so ``raw = height + background``
        except at the repaired scar pixels.
    scars : ndarray of bool
        The pixels replaced by *remove scars*.
    background_rms_nm : float
        RMS of the levelled substrate (nm): what is left on bare substrate (roughness, noise and any
        background the steps did not remove).
    steps : tuple of str
        The steps applied, in order.
    """

    height_nm: np.ndarray
    background_nm: np.ndarray
    scars: np.ndarray
    background_rms_nm: float
    steps: tuple[str, ...]


def level(z: np.ndarray, substrate: np.ndarray, steps: Sequence[str] = DEFAULT_STEPS, *,
          polynomial_degree: int = 2) -> Levelled:
    """Apply ``steps`` (Gwyddion names, :data:`STEPS`) in order, each fitted on ``substrate``."""
    unknown = [s for s in steps if s not in STEPS]
    if unknown:
        raise ValueError(f"unknown levelling steps {unknown}; known: {list(STEPS)}")
    raw = np.asarray(z, dtype=np.float64)
    mask = _mask(raw, substrate)
    current = raw
    scars = np.zeros(raw.shape, dtype=bool)
    background = np.zeros(raw.shape)
    for name in steps:
        if name == "polynomial level":
            current, part = polynomial_level(current, mask, polynomial_degree)
        elif name == "remove scars":
            current, scars = remove_scars(current)
            continue
        else:
            current, part = STEPS[name](current, mask)
        background += part
    rms = float(np.sqrt(np.mean(current[mask] ** 2)))
    return Levelled(height_nm=current, background_nm=background, scars=scars, background_rms_nm=rms,
                    steps=tuple(steps))
