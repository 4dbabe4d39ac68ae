"""Droplet impulse responses (kernels) and their 2-D DFT on the print grid.

A kernel ``h(a, b)`` is the height (nm) added at pixel offset ``(a, b)`` from a
droplet of unit input ``f = 1 µm`` (cube root of droplet volume, Afkhami et al. eq. 1).
It has odd support ``(2P+1) x (2Q+1)`` centred on the droplet, as in Altın et al.
Sec. II-A (``Z_n`` index sets).

On an ``M x N`` grid with periodic boundary (the BCCB assumption of Altın et al.
Sec. II-C), printing is the circular convolution ``Δg = h ⊛ f`` and, with
``H = DFT2(h embedded at the origin)``, ``ΔG(u, v) = H(u, v) F(u, v)``
(Altın et al. eq. 3). We use the real FFT (``scipy.fft.rfft2``): all filters are
real-coefficient rational functions of ``H`` and ``conj(H)``, so Hermitian
symmetry holds and the half spectrum suffices.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Default nominal layer increment (nm) produced by f = 1 µm on a flat film.
DEFAULT_KERNEL_SUM_NM_PER_UM = 150.0


def gaussian_kernel(size: int = 5, sigma_x_px: float = 0.75, sigma_y_px: float = 0.7,
                    total_nm_per_um: float = DEFAULT_KERNEL_SUM_NM_PER_UM,
                    skew: float = 0.0) -> np.ndarray:
    """Nonnegative droplet kernel of odd ``size``, normalised to ``total_nm_per_um``.

    Parameters
    ----------
    size : int
        Odd side length in pixels.
    sigma_x_px, sigma_y_px : float
        Gaussian spread along columns (x) and rows (y), in pixels.
    total_nm_per_um : float
        Sum of all taps: the height increment of a flat film printed with
        ``f = 1 µm`` everywhere (the DC gain ``H(0, 0)``).
    skew : float
        Asymmetry in ``[0, 1)``: taps on the +x side are scaled by ``1 + skew``
        and on the -x side by ``1 - skew`` (material dragged along the stage
        motion). Nonzero skew gives a complex ``H``.

    Returns
    -------
    numpy.ndarray
        ``(size, size)`` float64 kernel, rows = y offsets, columns = x offsets.
    """
    if size < 1 or size % 2 == 0:
        raise ValueError(f"kernel size must be a positive odd integer, got {size}")
    half = size // 2
    y, x = np.mgrid[-half:half + 1, -half:half + 1].astype(float)
    kernel = np.exp(-0.5 * ((x / sigma_x_px) ** 2 + (y / sigma_y_px) ** 2))
    kernel *= 1.0 + skew * np.sign(x)
    return kernel * (total_nm_per_um / kernel.sum())


def validate_kernel(kernel: np.ndarray, name: str = "kernel") -> np.ndarray:
    """Return ``kernel`` as float64 after checking odd 2-D shape and finite, nonnegative taps."""
    kernel = np.asarray(kernel, dtype=float)
    if kernel.ndim != 2 or kernel.shape[0] % 2 == 0 or kernel.shape[1] % 2 == 0:
        raise ValueError(f"{name} must be a 2-D array with odd sides, got shape {kernel.shape}")
    if not np.all(np.isfinite(kernel)):
        raise ValueError(f"{name} has non-finite taps")
    if np.any(kernel < 0):
        raise ValueError(f"{name} has negative taps (material can only be added, Altın et al. Sec. III-D)")
    if kernel.sum() <= 0:
        raise ValueError(f"{name} must have a positive sum")
    return kernel


def embed_kernel(kernel: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Place a centred kernel on an ``M x N`` periodic grid with its centre at index (0, 0)."""
    rows, cols = shape
    kr, kc = kernel.shape
    if kr > rows or kc > cols:
        raise ValueError(f"kernel {kernel.shape} larger than grid {shape}")
    grid = np.zeros(shape)
    grid[:kr, :kc] = kernel
    return np.roll(grid, (-(kr // 2), -(kc // 2)), axis=(0, 1))


def kernel_transfer(kernel: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Half-spectrum DFT ``H(u, v)`` (``rfft2``) of the kernel embedded on the grid."""
    import scipy.fft  # at first use: the supervisor and silc-cell import this module but never transform
    return scipy.fft.rfft2(embed_kernel(kernel, shape))


def kernel_offsets(kernel: np.ndarray) -> list[tuple[int, int]]:
    """Row/column offsets ``(a, b)`` of every tap, in ``kernel.ravel()`` order."""
    kr, kc = kernel.shape
    return [(a - kr // 2, b - kc // 2) for a in range(kr) for b in range(kc)]


@dataclass(frozen=True)
class SpectralGrid:
    """Forward/inverse real 2-D DFT on a fixed ``M x N`` grid.

    One place for the transforms every law uses, so that the FFT workers
    setting and the inverse's output shape are consistent.
    """

    shape: tuple[int, int]
    workers: int = 1

    def forward(self, x: np.ndarray) -> np.ndarray:
        """``rfft2`` over the last two axes (a stack of maps is transformed in one call)."""
        import scipy.fft
        return scipy.fft.rfft2(x, axes=(-2, -1), workers=self.workers)

    def inverse(self, x: np.ndarray) -> np.ndarray:
        """``irfft2`` back to real ``M x N`` maps."""
        import scipy.fft
        return scipy.fft.irfft2(x, s=self.shape, axes=(-2, -1), workers=self.workers)
