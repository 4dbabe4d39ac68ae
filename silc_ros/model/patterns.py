"""Patterned references: desired topographies that vary in space, and keep-out regions.

A :class:`~silc_ros.model.references.Reference` is a per-layer increment map
``Δg_d(x, y)`` (nm) and a film mask; the desired height after layer ``l`` is
``g_d(l) = l · Δg_d`` (Afkhami et al. eq. 3). This module builds spatially varying
ones:

- :func:`square_pad`: a centred square of ``Δg_d`` with a zero margin (the
  margin is not film; with a droplet kernel wider than one pixel the sharp
  edge can only be approached by negative inputs outside it, so input bounds
  bind there);
- :func:`ring`: an annulus;
- :func:`staircase`: ``steps`` bands side by side whose per-layer increments
  are ``Δg_d · k / steps`` (``k = 1..steps``), so after ``l`` layers they form
  a staircase. Every increment is constant over layers, which is what
  :class:`~silc_ros.loop.controller.LayerController` assumes;
- :func:`stopping_staircase`: a staircase of *layers*: band ``k`` grows by
  ``Δg_d`` per layer and stops after ``k · layers_per_step`` layers, a
  :class:`ScheduledReference` whose ``total_nm(layer)`` is layer dependent;
- :func:`heightmap_reference` / :func:`load_heightmap`: from a ``.npy`` array
  or a grayscale ``.png`` (read with ``matplotlib.image.imread``);
- :func:`with_keep_out`: regions where nothing may be printed.

Keep-out regions. A :class:`PatternReference` carries ``keep_out_mask``; there
the increment is 0 and the pixels are not film. The *input* restriction is not
a property of the reference but of the controller: pass
:meth:`PatternReference.input_upper_bound_um` as the per-pixel upper bound of
the constrained law (``silc_ros.laws.constrained_mpc.constrained_design(...,
upper_bound_um=...)``), which pins ``f = 0`` (no droplet) there. Laws without
bounds ignore keep-out regions except through the zero increment.

Layer-dependent references and the controller. A :class:`ScheduledReference`
has a layer-dependent increment ``increment_at(l)`` and desired height
``total_nm(l)``. ``LayerController`` uses them every layer:
``Δe_l = Δg_d(l) - (s_l - s_{l-1})``, ``e_l = g_d(l) - s_l`` and
``R = Δg_d(l+1)`` for the next update. SILC-MPC's horizon then assumes that
``Δg_d(l+1)`` repeats over the ``N`` predicted layers. ``increment_nm`` is the
layer-1 increment. Constant references take the original path unchanged.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .references import DEFAULT_INCREMENT_NM, Reference

PATTERNS = ("flat", "pad", "ring", "staircase", "stopping_staircase")


def _check_increment(increment_nm: float) -> float:
    if not np.isfinite(increment_nm) or increment_nm <= 0:
        raise ValueError(f"layer increment must be positive, got {increment_nm}")
    return float(increment_nm)


def _check_shape(shape: tuple[int, int]) -> tuple[int, int]:
    rows, cols = (int(v) for v in shape)
    if rows < 1 or cols < 1:
        raise ValueError(f"grid must be at least 1x1, got {shape}")
    return rows, cols


@dataclass(frozen=True, eq=False)
class PatternReference(Reference):
    """A reference with an optional keep-out mask (``True`` where nothing may be printed).

    Attributes
    ----------
    increment_nm, film_mask : ndarray
        As in :class:`~silc_ros.model.references.Reference`.
    keep_out_mask : ndarray of bool, optional
        Pixels where no droplet may be placed; there ``increment_nm`` must be 0
        and ``film_mask`` False.
    name : str
        What the pattern is (for tables and plots).
    """

    keep_out_mask: np.ndarray | None = None
    name: str = "pattern"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.keep_out_mask is not None:
            keep_out = np.asarray(self.keep_out_mask, dtype=bool)
            if keep_out.shape != self.shape:
                raise ValueError(f"keep-out mask {keep_out.shape} does not match the reference {self.shape}")
            if np.any(self.increment_nm[keep_out] != 0) or np.any(self.film_mask[keep_out]):
                raise ValueError("keep-out pixels must have zero increment and lie outside the film")
            object.__setattr__(self, "keep_out_mask", keep_out)

    @property
    def keep_out(self) -> np.ndarray:
        """Boolean keep-out map (all False if none was given)."""
        return np.zeros(self.shape, bool) if self.keep_out_mask is None else self.keep_out_mask

    def input_upper_bound_um(self, f_max_um: float) -> np.ndarray:
        """Per-pixel input upper bound: ``f_max`` everywhere, 0 in keep-out regions."""
        return np.where(self.keep_out, 0.0, float(f_max_um))


@dataclass(frozen=True, eq=False)
class ScheduledReference(PatternReference):
    """Regions that stop growing: ``g_d(l) = min(l, stop_layer) · Δg_d`` per pixel.

    ``stop_layer`` is a per-pixel layer count (``np.inf`` = grows every layer).
    ``increment_nm`` is the increment of layer 1; see the module docstring for
    how the constant-increment controller treats it.
    """

    stop_layer: np.ndarray | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        stop = np.full(self.shape, np.inf) if self.stop_layer is None else np.asarray(self.stop_layer, float)
        if stop.shape != self.shape or np.any(np.isnan(stop)) or np.any(stop < 0):
            raise ValueError("stop_layer must be a nonnegative map of the reference's shape (inf = never stops)")
        object.__setattr__(self, "stop_layer", stop)

    def total_nm(self, layer: int) -> np.ndarray:
        """Desired height after ``layer`` layers: ``min(layer, stop_layer) · Δg_d``."""
        return np.minimum(float(layer), self.stop_layer) * self.increment_nm

    def increment_at(self, layer: int) -> np.ndarray:
        """Desired increment of layer ``layer`` (≥ 1): ``Δg_d`` where ``layer <= stop_layer``, else 0."""
        return np.where(layer <= self.stop_layer, self.increment_nm, 0.0)

    @property
    def layer_dependent(self) -> bool:
        return bool(np.any(np.isfinite(self.stop_layer) & (self.increment_nm > 0)))


def with_keep_out(reference: Reference, keep_out_mask: np.ndarray, name: str | None = None) -> PatternReference:
    """``reference`` with nothing to be printed in ``keep_out_mask`` (increment 0, not film there)."""
    keep_out = np.asarray(keep_out_mask, dtype=bool)
    if keep_out.shape != reference.shape:
        raise ValueError(f"keep-out mask {keep_out.shape} does not match the reference {reference.shape}")
    previous = getattr(reference, "keep_out_mask", None)
    if previous is not None:
        keep_out = keep_out | previous
    increment = np.where(keep_out, 0.0, reference.increment_nm)
    film = reference.film_mask & ~keep_out
    return PatternReference(increment, film, keep_out,
                            name or f"{getattr(reference, 'name', 'reference')} + keep-out")


def square_pad(shape: tuple[int, int], margin_px: int | None = None, increment_nm: float = DEFAULT_INCREMENT_NM
               ) -> PatternReference:
    """Centred square (or rectangle) pad of ``increment_nm`` per layer with a zero margin of ``margin_px``.

    The default margin is a quarter of the shorter side. The film is the pad.
    """
    rows, cols = _check_shape(shape)
    increment_nm = _check_increment(increment_nm)
    margin = min(rows, cols) // 4 if margin_px is None else int(margin_px)
    if margin < 0 or 2 * margin >= min(rows, cols):
        raise ValueError(f"margin {margin_px} px leaves no pad on a {rows}x{cols} grid")
    film = np.zeros((rows, cols), bool)
    film[margin:rows - margin, margin:cols - margin] = True
    return PatternReference(np.where(film, increment_nm, 0.0), film, name=f"square pad (margin {margin} px)")


def _radius_px(shape: tuple[int, int]) -> np.ndarray:
    rows, cols = shape
    y, x = np.mgrid[:rows, :cols].astype(float)
    return np.hypot(y - (rows - 1) / 2, x - (cols - 1) / 2)


def ring(shape: tuple[int, int], inner_radius_px: float | None = None, outer_radius_px: float | None = None,
         increment_nm: float = DEFAULT_INCREMENT_NM) -> PatternReference:
    """Centred annulus ``inner ≤ radius < outer`` (defaults: 0.15 and 0.35 of the shorter side)."""
    rows, cols = _check_shape(shape)
    increment_nm = _check_increment(increment_nm)
    side = min(rows, cols)
    inner = 0.15 * side if inner_radius_px is None else float(inner_radius_px)
    outer = 0.35 * side if outer_radius_px is None else float(outer_radius_px)
    if not (0 <= inner < outer):
        raise ValueError(f"ring radii must satisfy 0 <= inner < outer, got {inner}, {outer}")
    radius = _radius_px((rows, cols))
    film = (radius >= inner) & (radius < outer)
    return PatternReference(np.where(film, increment_nm, 0.0), film, name=f"ring r={inner:g}..{outer:g} px")


def _bands(cols: int, steps: int) -> np.ndarray:
    """Band index ``0..steps-1`` of every column (equal widths, remainder spread)."""
    if steps < 1 or steps > cols:
        raise ValueError(f"a staircase needs 1 <= steps <= {cols} columns, got {steps}")
    return (np.arange(cols) * steps) // cols


def staircase(shape: tuple[int, int], steps: int = 4, increment_nm: float = DEFAULT_INCREMENT_NM
              ) -> PatternReference:
    """``steps`` column bands with constant per-layer increments ``increment_nm · k / steps``, ``k = 1..steps``."""
    rows, cols = _check_shape(shape)
    increment_nm = _check_increment(increment_nm)
    band = _bands(cols, steps)
    increment = np.broadcast_to(increment_nm * (band + 1) / steps, (rows, cols)).copy()
    return PatternReference(increment, np.ones((rows, cols), bool), name=f"staircase ({steps} steps)")


def stopping_staircase(shape: tuple[int, int], steps: int = 4, layers_per_step: int = 5,
                       increment_nm: float = DEFAULT_INCREMENT_NM) -> ScheduledReference:
    """Staircase of layers: band ``k`` (``1..steps``) grows ``increment_nm`` per layer for ``k · layers_per_step``
    layers."""
    rows, cols = _check_shape(shape)
    increment_nm = _check_increment(increment_nm)
    if layers_per_step < 1:
        raise ValueError(f"layers_per_step must be at least 1, got {layers_per_step}")
    band = _bands(cols, steps)
    stop = np.broadcast_to((band + 1.0) * layers_per_step, (rows, cols)).copy()
    return ScheduledReference(np.full((rows, cols), increment_nm), np.ones((rows, cols), bool),
                              name=f"stopping staircase ({steps} x {layers_per_step} layers)", stop_layer=stop)


def _resample_nearest(image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    rows = (np.arange(shape[0]) * image.shape[0]) // shape[0]
    cols = (np.arange(shape[1]) * image.shape[1]) // shape[1]
    return image[np.ix_(rows, cols)]


def heightmap_reference(heightmap: np.ndarray, increment_nm: float | None = None,
                        shape: tuple[int, int] | None = None, full_scale: float | None = None,
                        keep_out_mask: np.ndarray | None = None, name: str = "heightmap") -> PatternReference:
    """Reference whose per-layer increment follows ``heightmap``.

    Parameters
    ----------
    heightmap : ndarray
        2-D nonnegative map.
    increment_nm : float, optional
        Height per layer that ``full_scale`` maps to. ``None`` takes the
        values as nm per layer.
    shape : tuple of int, optional
        Grid to resample to (nearest neighbour) if it differs.
    full_scale : float, optional
        Map value that means ``increment_nm`` (default: the map's maximum).
    keep_out_mask : ndarray of bool, optional
        Keep-out region (on the output grid).

    The film is where the increment is positive.
    """
    height = np.asarray(heightmap, dtype=float)
    if height.ndim != 2 or not np.all(np.isfinite(height)) or np.any(height < 0):
        raise ValueError("a heightmap must be a finite, nonnegative 2-D array")
    if shape is not None and tuple(shape) != height.shape:
        height = _resample_nearest(height, _check_shape(shape))
    if increment_nm is not None:
        scale = float(height.max() if full_scale is None else full_scale)
        if not scale > 0:
            raise ValueError("the heightmap is all zero (nothing to print)")
        height = height * (_check_increment(increment_nm) / scale)
    reference = PatternReference(height, height > 0, name=name)
    return reference if keep_out_mask is None else with_keep_out(reference, keep_out_mask, name)


def read_gray_image(path: str | Path) -> tuple[np.ndarray, float]:
    """Grayscale ``.png`` (or ``.npy``) as a float array and its full-scale (white) value.

    PNG is read with ``matplotlib.image.imread`` (floats in [0, 1], white = 1);
    RGB(A) is converted with the Rec. 601 luma weights, alpha ignored. For
    ``.npy`` the full scale is the array's maximum.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        image = np.load(path, allow_pickle=False).astype(float)
        return image, float(np.max(image)) if image.size else 0.0
    if suffix != ".png":
        raise ValueError(f"heightmaps are read from .npy or .png files, got {path.name}")
    import matplotlib.image  # noqa: PLC0415 (only needed for PNG)

    raw = matplotlib.image.imread(path)
    full_scale = float(np.iinfo(raw.dtype).max) if np.issubdtype(raw.dtype, np.integer) else 1.0
    image = np.asarray(raw, dtype=float)
    if image.ndim == 3:
        image = image[..., :3] @ np.array([0.299, 0.587, 0.114]) if image.shape[-1] >= 3 else image[..., 0]
    return image, full_scale


def load_heightmap(path: str | Path, increment_nm: float = DEFAULT_INCREMENT_NM,
                   shape: tuple[int, int] | None = None, keep_out_path: str | Path | None = None
                   ) -> PatternReference:
    """Reference from a ``.npy`` or grayscale ``.png`` heightmap file.

    Scale: the full-scale value (white = 1.0 in a PNG, the maximum of a
    ``.npy`` array) is ``increment_nm`` per layer; gray levels scale linearly,
    black is no film. ``keep_out_path`` is an optional image/array of the same
    kind whose nonzero pixels are keep-out.
    """
    image, full_scale = read_gray_image(path)
    keep_out = None
    if keep_out_path is not None:
        mask_image, _ = read_gray_image(keep_out_path)
        keep_out = mask_image > 0
        target = tuple(shape) if shape is not None else image.shape
        if keep_out.shape != target:
            keep_out = _resample_nearest(keep_out, target)
        if shape is None:
            shape = target
    reference = heightmap_reference(np.clip(image, 0.0, None), increment_nm, shape, full_scale or None,
                                    name=Path(path).stem)
    if keep_out is None:
        return reference
    return with_keep_out(reference, keep_out, f"{Path(path).stem} + keep-out")


def pattern_reference(name: str, shape: tuple[int, int], increment_nm: float = DEFAULT_INCREMENT_NM,
                      **options) -> Reference:
    """Built-in pattern by name (one of :data:`PATTERNS`); ``options`` go to its builder."""
    builders = {"pad": square_pad, "ring": ring, "staircase": staircase, "stopping_staircase": stopping_staircase}
    if name == "flat":
        film = np.ones(_check_shape(shape), bool)
        return PatternReference(np.full(film.shape, _check_increment(increment_nm)), film, name="flat film")
    if name not in builders:
        raise ValueError(f"unknown pattern {name!r}; choose one of {PATTERNS}")
    return builders[name](shape, increment_nm=increment_nm, **options)


def film_error_weights(reference: Reference, margin_weight: float, film_weight: float = 1.0) -> np.ndarray:
    """Spatial error weight ``W(x, y)`` of the weighted constrained SILC-MPC (``docs/constrained.md``, eq. W1).

    Parameters
    ----------
    reference : Reference
        Its ``film_mask`` says where the film is.
    margin_weight : float
        Weight of the predicted height errors off the film (zero-target margin
        and keep-out regions), in [0, 1]: 1 is cost (8) itself (every pixel
        alike), 0 ignores over-print into the margin. Keep-out pixels are
        off-film; their input is pinned to 0 by the bounds, not by ``W``.
    film_weight : float
        Weight on the film (default 1).

    Returns
    -------
    ndarray
        ``film_weight`` on the film, ``margin_weight`` elsewhere (dimensionless).
    """
    if not (0.0 <= margin_weight <= 1.0) or not (film_weight > 0 and np.isfinite(film_weight)):
        raise ValueError(f"margin weight must lie in [0, 1] and the film weight be positive, "
                         f"got {margin_weight}, {film_weight}")
    return np.where(reference.film_mask, float(film_weight), float(margin_weight))


def erode_periodic(mask: np.ndarray, pixels: int) -> np.ndarray:
    """``mask`` shrunk by ``pixels`` (4-neighbour steps) on the periodic grid."""
    mask = np.asarray(mask, dtype=bool).copy()
    for _ in range(int(pixels)):
        mask &= (np.roll(mask, 1, 0) & np.roll(mask, -1, 0) & np.roll(mask, 1, 1) & np.roll(mask, -1, 1))
    return mask


def pattern_errors(reference: Reference, layer: int, scan_nm: np.ndarray, interior_px: int = 3
                   ) -> dict[str, float]:
    """Pattern metrics after ``layer`` layers from the scan (nm).

    - ``total_error``: ``‖e_l‖₂ / ‖g_d(l)‖₂`` over the whole grid, ``e_l = g_d(l) - s_l``
      (as :func:`silc_ros.model.metrics.compute_layer_metrics`, but with ``total_nm(layer)``);
    - ``roughness_nm``: standard deviation of ``e_l`` over the film (for a flat
      film this is the std of the scan; for a pattern it discounts the intended
      shape);
    - ``interior_roughness_nm``: the same over the film shrunk by
      ``interior_px`` pixels (edges excluded; the whole film if that empties it);
    - ``outside_rms_nm``: RMS height outside the film (margin and keep-out),
      where the target is 0: material that was not asked for.
    """
    target = reference.total_nm(layer)
    error = target - np.asarray(scan_nm, dtype=float)
    film = reference.film_mask
    interior = erode_periodic(film, interior_px)
    interior = interior if interior.any() else film
    outside = ~film
    return {"total_error": float(np.linalg.norm(error) / np.linalg.norm(target)),
            "roughness_nm": float(np.std(error[film])),
            "interior_roughness_nm": float(np.std(error[interior])),
            "outside_rms_nm": float(np.sqrt(np.mean(error[outside] ** 2))) if outside.any() else 0.0}


# -- a job's reference: built from a pattern spec, stored as planes (file, bag message) ------------
#: Planes of a stored reference, in order (``stop_layer`` is ``inf`` where a pixel never stops growing).
REFERENCE_PLANES = ("increment_nm", "film", "keep_out", "stop_layer")
#: Optional plane: the spatial error weight ``W(x, y)`` of the constrained law (eq. W1), when the job has one.
ERROR_WEIGHT_PLANE = "error_weight"
REFERENCE_SUFFIX = ".npz"


def pattern_name(pattern: str) -> str:
    """The canonical name of a built-in pattern (``stopping-staircase`` = ``stopping_staircase``) or a file."""
    return pattern if pattern.lower().endswith((".npy", ".png", REFERENCE_SUFFIX)) else pattern.replace("-", "_")


def read_error_weights(path: str | Path) -> np.ndarray:
    """Spatial error weight ``W(x, y)`` from a ``.npy`` (as stored) or grayscale ``.png`` (white = 1) file."""
    image, full_scale = read_gray_image(path)
    weights = image if Path(path).suffix.lower() == ".npy" else image / full_scale
    if weights.ndim != 2 or not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError(f"error weights {path} must be a finite, nonnegative 2-D map")
    return weights


def job_reference(pattern: str, shape: tuple[int, int], increment_nm: float = DEFAULT_INCREMENT_NM,
                  keep_out: str | Path | None = None) -> Reference:
    """The desired topography of a job, as ``silc-sim --pattern P --keep-out M`` and ``silc-cell`` build it.

    Parameters
    ----------
    pattern : str
        A built-in pattern (:data:`PATTERNS`; ``-`` and ``_`` alike), a ``.npy`` / grayscale ``.png``
        heightmap (full scale = ``increment_nm`` per layer, black = no film), or a ``.npz`` reference
        written by :func:`save_reference` (taken as stored; ``increment_nm`` is then not used).
    shape : tuple of int
        The grid ``(rows, cols)``.
    increment_nm : float
        Desired increment per layer at full scale (nm).
    keep_out : path, optional
        ``.npy`` / ``.png`` mask, nonzero = nothing may be printed; like a heightmap, a mask of
        another size than the grid is resampled to it (nearest neighbour).
    """
    name = pattern_name(pattern)
    if name.lower().endswith(REFERENCE_SUFFIX):
        reference = load_reference(name)
        if reference.shape != tuple(shape):
            raise ValueError(f"reference {name} is {reference.shape[0]}x{reference.shape[1]}, the grid is "
                             f"{shape[0]}x{shape[1]}")
    elif name.lower().endswith((".npy", ".png")):
        reference = load_heightmap(name, increment_nm, shape)
    else:
        reference = pattern_reference(name, shape, increment_nm)
    if keep_out:
        mask = read_gray_image(keep_out)[0] > 0
        if mask.shape != tuple(shape):      # as a heightmap of another size: nearest neighbour
            mask = _resample_nearest(mask, _check_shape(shape))
        reference = with_keep_out(reference, mask)
    return reference


def reference_planes(reference: Reference, error_weight: np.ndarray | None = None) -> tuple[tuple[str, ...],
                                                                                              np.ndarray]:
    """``(names, planes)``: the reference as float64 planes :data:`REFERENCE_PLANES` (+ the error weight).

    Together with the name (:func:`reference_from_planes`) they rebuild a reference that gives the same
    ``increment_at``, ``total_nm``, film, keep-out and input bounds as ``reference``, bit for bit.
    """
    shape = reference.shape
    keep_out = getattr(reference, "keep_out_mask", None)
    stop = getattr(reference, "stop_layer", None)
    planes = [np.asarray(reference.increment_nm, float), reference.film_mask.astype(float),
              np.zeros(shape) if keep_out is None else np.asarray(keep_out, float),
              np.full(shape, np.inf) if stop is None else np.asarray(stop, float)]
    names = REFERENCE_PLANES
    if error_weight is not None:
        weight = np.asarray(error_weight, float)
        if weight.shape != shape:
            raise ValueError(f"error weight map {weight.shape} does not match the reference {shape}")
        planes.append(weight)
        names = names + (ERROR_WEIGHT_PLANE,)
    return names, np.stack(planes)


def reference_from_planes(names: tuple[str, ...] | list[str], planes: np.ndarray, name: str = "reference"
                          ) -> tuple[PatternReference, np.ndarray | None]:
    """Inverse of :func:`reference_planes`: ``(reference, error_weight or None)``; ``ValueError`` if malformed."""
    names = tuple(names)
    planes = np.asarray(planes, dtype=float)
    if names[:len(REFERENCE_PLANES)] != REFERENCE_PLANES or len(names) not in (4, 5) \
            or (len(names) == 5 and names[4] != ERROR_WEIGHT_PLANE):
        raise ValueError(f"reference planes {list(names)} are not {list(REFERENCE_PLANES)} "
                         f"(+ {ERROR_WEIGHT_PLANE})")
    if planes.ndim != 3 or planes.shape[0] != len(names):
        raise ValueError(f"reference planes have shape {planes.shape}, expected ({len(names)}, rows, cols)")
    increment, film, keep_out, stop = planes[:4]
    keep = keep_out > 0
    common = dict(increment_nm=increment, film_mask=film > 0, keep_out_mask=keep if keep.any() else None, name=name)
    reference = ScheduledReference(**common, stop_layer=stop) if np.isfinite(stop).any() \
        else PatternReference(**common)
    return reference, (planes[4] if len(names) == 5 else None)


def save_reference(path: str | Path, reference: Reference, error_weight: np.ndarray | None = None) -> Path:
    """Write the reference (and an error weight map) to a ``.npz`` file that :func:`job_reference` reads."""
    names, planes = reference_planes(reference, error_weight)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        np.savez(f, planes=planes, names=np.array(names), name=np.array(getattr(reference, "name", "reference")))
    return path


def load_reference(path: str | Path) -> PatternReference:
    """The reference stored by :func:`save_reference` (``allow_pickle=False``); ``ValueError`` if unreadable."""
    reference, _weight = load_reference_and_weights(path)
    return reference


def load_reference_and_weights(path: str | Path) -> tuple[PatternReference, np.ndarray | None]:
    """``(reference, error weight or None)`` stored by :func:`save_reference`."""
    try:
        with np.load(path, allow_pickle=False) as data:
            names, planes, name = [str(v) for v in data["names"]], data["planes"], str(data["name"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"cannot read reference {path}: {exc}") from None
    return reference_from_planes(names, planes, name)
