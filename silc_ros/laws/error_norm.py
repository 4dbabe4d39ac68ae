"""Error norm of the weighted constrained SILC-MPC: a spatial weight plus a film-roughness term.

Every predicted error ``e`` of cost (8) (Afkhami et al. eq. 8) is measured in

    ‖e‖²_Q = Σ_{x,y} W(x, y) e(x, y)²  +  λ_ρ Σ_{(x,y) ∈ film} (e(x, y) − ē_film)²,
    Q = diag(W) + λ_ρ C_film,     C_film = diag(1_film) − 1_film 1_filmᵀ / n_film          (R1)

- ``W(x, y) >= 0`` is the spatial error weight of eq. (W0) (dimensionless;
  ``W ≡ 1`` and ``λ_ρ = 0`` is cost (8));
- ``ē_film`` is the mean of ``e`` over the film (the pixels where material is
  wanted), so the second term is ``n_film`` times the squared film roughness
  of :func:`silc_ros.model.patterns.pattern_errors` (the standard deviation of the
  error over the film): ``λ_ρ`` (the *roughness weight*, dimensionless) puts
  the roughness figure itself into the cost;
- ``C_film`` is the orthogonal projector that removes the film mean, so
  ``0 ⪯ C_film ⪯ I`` and ``W_min I ⪯ Q ⪯ (W_max + λ_ρ) I``.

The y-block of the split ADMM (eq. W4) needs ``(Q + κI)^{-1} b``. With
``s = 1_film`` and ``d = W + λ_ρ s + κ`` (elementwise), ``Q + κI = diag(d) −
(λ_ρ/n) s sᵀ`` and Sherman–Morrison gives, map by map,

    (Q + κI)^{-1} b = b/d + (λ_ρ/n) (s/d) · sᵀ(b/d) / (1 − (λ_ρ/n) sᵀ(s/d))          (R2)

(the denominator is ``≥ κ / (W_max + λ_ρ + κ) > 0``). With ``λ_ρ = 0`` both
operations are the elementwise ``W e`` and ``b / (W + κ)`` of eq. (W4).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def check_error_weight_map(error_weight_map: np.ndarray, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A spatial error weight ``W(x, y)``: finite, ``>= 0``, not all zero (and of ``shape`` if given)."""
    weight = np.asarray(error_weight_map, dtype=float)
    if weight.ndim != 2 or (shape is not None and weight.shape != tuple(shape)):
        raise ValueError(f"error weight map has shape {weight.shape}, the grid is {shape}")
    if not np.all(np.isfinite(weight)) or np.any(weight < 0) or not weight.max() > 0:
        raise ValueError("error weight map must be finite, nonnegative and positive somewhere")
    return weight


def check_roughness_weight(roughness_weight: float, film_mask: np.ndarray | None,
                           shape: tuple[int, int] | None = None) -> tuple[float, np.ndarray | None]:
    """``λ_ρ`` finite and ``>= 0``; for ``λ_ρ > 0`` a boolean film mask (of ``shape``) with at least 2 pixels."""
    value = float(roughness_weight)
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"roughness weight must be finite and >= 0, got {roughness_weight!r}")
    if value == 0:
        return 0.0, None
    if film_mask is None:
        raise ValueError("a roughness weight needs the film mask (the pixels whose roughness it weighs)")
    mask = np.asarray(film_mask)
    if mask.dtype != bool or mask.ndim != 2 or (shape is not None and mask.shape != tuple(shape)):
        raise ValueError(f"film mask must be a boolean map of the grid {shape}, got {mask.dtype} {mask.shape}")
    if np.count_nonzero(mask) < 2:
        raise ValueError("the film needs at least 2 pixels to have a roughness")
    return value, mask


@dataclass(frozen=True, eq=False)
class ErrorNorm:
    """``Q = diag(W) + λ_ρ C_film`` of eq. (R1), applied map by map to arrays ``(..., M, N)``.

    Attributes
    ----------
    weight : ndarray
        ``W(x, y) >= 0``.
    roughness_weight : float
        ``λ_ρ >= 0``.
    film_mask : ndarray or None
        Boolean film map (needed when ``λ_ρ > 0``).
    """

    weight: np.ndarray
    roughness_weight: float = 0.0
    film_mask: np.ndarray | None = None
    _film: np.ndarray | None = field(init=False, repr=False, default=None)      # 1_film as floats
    _film_pixels: int = field(init=False, repr=False, default=0)                 # n_film

    def __post_init__(self) -> None:
        weight = check_error_weight_map(self.weight)
        value, mask = check_roughness_weight(self.roughness_weight, self.film_mask, weight.shape)
        object.__setattr__(self, "weight", weight)
        object.__setattr__(self, "roughness_weight", value)
        object.__setattr__(self, "film_mask", mask)
        if mask is not None:
            object.__setattr__(self, "_film", mask.astype(float))
            object.__setattr__(self, "_film_pixels", int(np.count_nonzero(mask)))

    @property
    def eigenvalue_bounds(self) -> tuple[float, float]:
        """``(W_min, W_max + λ_ρ)``: bounds of the eigenvalues of ``Q``."""
        return float(self.weight.min()), float(self.weight.max()) + self.roughness_weight

    def _film_mean(self, maps: np.ndarray) -> np.ndarray:
        return np.sum(maps * self._film, axis=(-2, -1), keepdims=True) / self._film_pixels

    def apply(self, maps: np.ndarray) -> np.ndarray:
        """``Q e`` (eq. R1)."""
        if self.roughness_weight == 0:
            return self.weight * maps
        return self.weight * maps + self.roughness_weight * self._film * (maps - self._film_mean(maps))

    @property
    def film_weights(self) -> np.ndarray | None:
        """``1_film`` as floats (``None`` when ``λ_ρ = 0``)."""
        return self._film

    def shrink_operator(self, shift: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The parts of ``(Q + κI)^{-1}`` (eq. R2) for ``κ = shift > 0``, computed once per shift.

        Returns ``(1 / (W + κ), W, 0, 1)`` when ``λ_ρ = 0``; otherwise ``(d, s / d, λ_ρ / n, 1 - (λ_ρ / n) sᵀ(s / d))``
        with ``d = W + λ_ρ s + κ``, ``s = 1_film``: the diagonal, the scaled film, the rank-one factor and
        the denominator of (R2).
        """
        if self.roughness_weight == 0:
            return 1.0 / (self.weight + shift), self.weight, 0.0, 1.0
        diagonal = self.weight + self.roughness_weight * self._film + shift
        film_scaled = self._film / diagonal
        rank_one = self.roughness_weight / self._film_pixels
        return diagonal, film_scaled, rank_one, 1.0 - rank_one * float(np.sum(self._film * film_scaled))

    def shifted_solve(self, maps: np.ndarray, shift: float) -> np.ndarray:
        """``(Q + κI)^{-1} b`` for ``κ = shift > 0`` (eq. R2)."""
        diagonal, film_scaled, rank_one, denominator = self.shrink_operator(shift)
        if self.roughness_weight == 0:
            return maps * diagonal
        scaled = maps / diagonal
        return scaled + rank_one * film_scaled * (np.sum(self._film * scaled, axis=(-2, -1), keepdims=True)
                                                  / denominator)
