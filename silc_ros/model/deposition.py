"""Compiled LPV deposition of one printer layer, in row blocks (the kernel behind :meth:`EjetPrinter.deposit`).

Computes, for the model of :mod:`silc_ros.model.plant` (Afkhami et al. eq. 1, BCCB grid of Altın et al. Sec. II-C),

    w_k(y)   = h0_k exp(clip(-κ ρ tanh((g(y + o_k) - g(y)) / ρ), ±50))          (L1)
    h_k(y)   = w_k(y) Σ_k h0_k / Σ_k w_k(y)                                      (L2)
    Δg(x)    = Σ_k (h_k(y) + Δh_k(y) + Δh_rep,k) f(y),   y = x - o_k              (L3)
    u        = mean_y ‖h(y) - h0‖ / ‖h0‖                                          (L4)

with the same floating-point operations, in the same order, as the array
formulation it replaces (``lpv_kernels`` plus one ``np.roll`` per tap), so the
result is identical bit for bit; ``tests/test_plant.py`` checks that against
that formulation, kept as :meth:`EjetPrinter.deposit_by_stack`. What changes
is the schedule:

- rows are processed in blocks of about 1 MB of exponents (no ``K x M x N``
  stack: at 1024 × 1024 the stack and its temporaries peaked at 620 MB), on
  a grid padded once with its periodic images, so no index wraps in the
  inner loops;
- ``tanh`` and ``exp`` are the C library's, called element by element from
  compiled loops (:func:`tanh_in_place`, :func:`exp_in_place`, which the array
  formulation uses too): numpy's own ufuncs pick a SIMD implementation by CPU
  (its ``tanh`` on AVX2 differs from its scalar one in the last bit for about
  4 in 10 arguments, its ``exp`` on AVX-512 from the others), the C library
  picks the same code on every x86-64 CPU with AVX2, with or without AVX-512;
  everything else — rises, the exponent, the normalisation (L2), the
  deviation (L4) and the gather (L3) — runs in ``numba``-compiled loops
  without temporaries;
- the two reductions of (L4) have a fixed order, so the uncertainty does not
  depend on the CPU's SIMD width either: ``‖h0‖`` is :func:`kernel_norm`
  (``math.fsum`` of the squares, correctly rounded) and the mean is
  :func:`fixed_order_mean` (row by row, left to right, compiled without
  reassociation) -- ``np.linalg.norm`` is a BLAS dot product whose kernel,
  and so its summation order, depends on the CPU;
- the row blocks are split into contiguous bands, one per thread (2 where
  the process may use 2 CPUs): the compiled loops and numpy's ufuncs release
  the GIL, and every pixel is computed the same way in any band;
- opposite taps share one ``tanh``: the rise of tap ``-o`` at ``y`` is exactly
  minus the rise of tap ``o`` at ``y - o`` (IEEE subtraction and division are
  sign-symmetric), ``tanh`` is odd in the C library's implementation (it works on
  ``|x|`` and restores the sign), and the clip bounds are symmetric, so tap
  ``-o`` uses ``exp(-A_o(y - o))`` for the exponent ``A_o`` of tap ``o``;
  the centre tap has rise 0, exponent ``-0`` and weight ``h0`` exactly.

The kernels are compiled on first use and cached on disk (``cache=True``: in
``__pycache__`` beside this file, or ``NUMBA_CACHE_DIR``), so only the first
process after an install or a change of this file pays the compilation;
:func:`warm_up` triggers it: every :class:`EjetPrinter` calls it when it is
built, the printer job when the node is configured, ``make setup`` for the
installed package and the test session for the repository's modules.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

#: Target size (bytes) of one block's exponent window; blocks have at least :data:`MIN_BLOCK_ROWS` rows.
BLOCK_BYTES = 1 << 20
MIN_BLOCK_ROWS = 8
_CLIP = 50.0


@njit(cache=True, nogil=True, error_model="numpy")
def tanh_in_place(values):
    """``values[i] = tanh(values[i])`` with the C library's ``tanh`` (odd: it works on ``|x|``), 1-D."""
    for i in range(values.size):
        values[i] = math.tanh(values[i])


@njit(cache=True, nogil=True, error_model="numpy")
def exp_in_place(values):
    """``values[i] = exp(values[i])`` with the C library's ``exp``, 1-D."""
    for i in range(values.size):
        values[i] = math.exp(values[i])


@njit(cache=True, nogil=True, error_model="numpy")
def fixed_order_mean(grid):
    """Mean of a 2-D array summed row by row, each row left to right, then the row sums in order.

    The order is fixed (compiled without reassociation, so never vectorised into SIMD-width partial
    sums): the result is the same bit for bit on every CPU.
    """
    total = 0.0
    for i in range(grid.shape[0]):
        row = 0.0
        for j in range(grid.shape[1]):
            row += grid[i, j]
        total += row
    return total / grid.size


def kernel_norm(taps: np.ndarray) -> float:
    """``‖h0‖_F``: the square root of ``math.fsum`` of the squared taps (correctly rounded, order-free)."""
    return math.sqrt(math.fsum(float(t) * float(t) for t in np.ravel(taps)))


@njit(cache=True, nogil=True, error_model="numpy")
def _exponents(padded, first, last, pad_row, pos_rows, pos_cols, saturation, negative_kappa, plus, minus):
    """Rows ``first .. last`` of the window: ``plus[t, p] = g(y + o_p) - g(y)`` (``/ ρ`` when ``ρ > 0``).

    Window row ``t`` is grid row ``pad_row + t - 2hr``, window column ``u`` grid column ``u - hc``;
    ``padded`` holds the topography with ``2hr`` rows and ``2hc`` columns of periodic images each side.
    With ``ρ = 0`` there is no ``tanh`` and this also applies (L1)'s ``-κ`` and clip, see :func:`_exponent`.
    """
    width = plus.shape[2]
    hc = (padded.shape[1] - width) // 2
    for t in range(first, last):
        here = padded[pad_row + t, hc:hc + width]
        for p in range(pos_rows.size):
            there = padded[pad_row + t + pos_rows[p], hc + pos_cols[p]:hc + pos_cols[p] + width]
            out = plus[t, p]
            if saturation > 0:
                for u in range(width):
                    out[u] = (there[u] - here[u]) / saturation
            else:
                for u in range(width):
                    out[u] = there[u] - here[u]
    if saturation == 0:
        _exponent(plus, first, last, negative_kappa, 0.0, minus)


@njit(cache=True, nogil=True, error_model="numpy")
def _exponent(values, first, last, negative_kappa, saturation, negated):
    """Window rows ``first .. last``: ``A = clip(-κ (ρ tanh), ±50)`` of (L1) in place (``clip(-κ rise)``
    when ``ρ = 0``) and ``negated = -A``."""
    for t in range(first, last):
        for p in range(values.shape[1]):
            row, neg = values[t, p], negated[t, p]
            if saturation > 0:
                for u in range(row.size):
                    v = negative_kappa * (saturation * row[u])
                    v = -_CLIP if v < -_CLIP else (_CLIP if v > _CLIP else v)
                    row[u] = v
                    neg[u] = -v
            else:
                for u in range(row.size):
                    v = negative_kappa * row[u]
                    v = -_CLIP if v < -_CLIP else (_CLIP if v > _CLIP else v)
                    row[u] = v
                    neg[u] = -v


@njit(cache=True, nogil=True, error_model="numpy")
def _scale_rows(plus, minus, first, last, taps, rows_of, cols_of, centre, taps_sum, hr, hc, scale, acc):
    """(L2) on scale rows ``first .. last``: ``s(y) = Σh0 / Σ_k w_k(y)``, the sum in tap order.

    Scale row ``q`` is window row ``q + hr``; ``w_k(y) = h0_k exp(A_p(y))`` for the taps after the
    centre (``p = k - centre - 1``), ``h0_k exp(-A_p(y + o_k))`` for the taps before it (``p`` the
    partner ``-o_k``), ``h0_centre`` for the centre. Columns ``-hc .. 0`` and ``N .. N + hc`` are
    filled periodically.
    """
    n_taps = taps.size
    n_cols = acc.size
    for q in range(first, last):
        for k in range(n_taps):
            h = taps[k]
            if k == centre:
                if k == 0:
                    for j in range(n_cols):
                        acc[j] = h
                else:
                    for j in range(n_cols):
                        acc[j] += h
                continue
            if k < centre:
                shift = hc + cols_of[k]
                src = minus[q + hr + rows_of[k], n_taps - 2 - k - centre, shift:shift + n_cols]
            else:
                src = plus[q + hr, k - centre - 1, hc:hc + n_cols]
            if k == 0:
                for j in range(n_cols):
                    acc[j] = h * src[j]
            else:
                for j in range(n_cols):
                    acc[j] += h * src[j]
        row = scale[q]
        inner = row[hc:hc + n_cols]
        for j in range(n_cols):
            inner[j] = taps_sum / acc[j]
        for j in range(hc):
            row[j] = row[n_cols + j]
            row[n_cols + hc + j] = row[hc + j]


@njit(cache=True, nogil=True, error_model="numpy")
def _wrap_row(row, hc, out):
    """``out[u] = row[(u - hc) mod N]`` for ``u = 0 .. N + 2hc``."""
    n = row.size
    for u in range(out.size):
        out[u] = row[(u - hc) % n]


@njit(cache=True, nogil=True, error_model="numpy")
def _core_rows(plus, minus, taps, rows_of, cols_of, centre, flat, noise, per_pixel_noise, repetitive, offset,
               has_offset, f_padded, r0, hr, hc, scale, increment, deviation, noise_row):
    """(L4) and (L3) on the core rows ``r0 .. r0 + rows`` of a block (window row ``i + 2hr``, scale row ``i + hr``).

    ``deviation[i] = ‖h(x) - h0‖`` with ``h_k(x) = (h0_k E_k(x)) s(x)``; ``increment`` row ``r0 + i`` =
    ``Σ_k (((h_k(y) + Δh_k(y)) + Δh_rep,k) [+ offset_k]) f(y)``, ``y = x - o_k``, in tap order from 0.
    ``f_padded`` has ``hr`` / ``hc`` periodic rows / columns each side; ``noise_row`` is a work row.
    """
    n_taps = taps.size
    rows, n_cols = deviation.shape
    m_rows = noise.shape[1]
    src = noise_row                             # typed placeholder: rebound for every tap but the centre
    for i in range(rows):
        dev = deviation[i]
        for j in range(n_cols):
            dev[j] = 0.0
        if not flat:
            s_here = scale[i + hr, hc:hc + n_cols]
            for k in range(n_taps):
                h = taps[k]
                if k == centre:
                    for j in range(n_cols):
                        d = h * s_here[j] - h
                        dev[j] += d * d
                    continue
                if k < centre:
                    shift = hc + cols_of[k]
                    src = minus[i + 2 * hr + rows_of[k], n_taps - 2 - k - centre, shift:shift + n_cols]
                else:
                    src = plus[i + 2 * hr, k - centre - 1, hc:hc + n_cols]
                for j in range(n_cols):
                    d = h * src[j] * s_here[j] - h
                    dev[j] += d * d
            for j in range(n_cols):
                dev[j] = np.sqrt(dev[j])
        out = increment[i]
        for j in range(n_cols):
            out[j] = 0.0
        for k in range(n_taps):
            a, b = rows_of[k], cols_of[k]
            h, rep, off = taps[k], repetitive[k], offset[k]
            y_shift = hc - b                    # column j - b of the periodic maps
            f_y = f_padded[r0 + i - a + hr, y_shift:y_shift + n_cols]
            s_y = scale[i + hr - a, y_shift:y_shift + n_cols]
            if k < centre:                      # E_k(x - o_k) = exp(-A_p(x))
                src = minus[i + 2 * hr, n_taps - 2 - k - centre, hc:hc + n_cols]
            elif k > centre:                    # E_k(x - o_k) = exp(A_p(x - o_k))
                src = plus[i + 2 * hr - a, k - centre - 1, y_shift:y_shift + n_cols]
            if per_pixel_noise:
                _wrap_row(noise[k, (r0 + i - a) % m_rows], hc, noise_row)
                n_y = noise_row[y_shift:y_shift + n_cols]
                for j in range(n_cols):
                    if flat:
                        lpv = h
                    elif k == centre:
                        lpv = h * s_y[j]
                    else:
                        lpv = h * src[j] * s_y[j]
                    kernel = (lpv + n_y[j]) + rep
                    if has_offset:
                        kernel = kernel + off
                    out[j] += kernel * f_y[j]
                continue
            n_k = noise[k, 0, 0]
            if flat:
                kernel = (h + n_k) + rep
                if has_offset:
                    kernel = kernel + off
                for j in range(n_cols):
                    out[j] += kernel * f_y[j]
            elif k == centre and has_offset:
                for j in range(n_cols):
                    out[j] += (((h * s_y[j] + n_k) + rep) + off) * f_y[j]
            elif k == centre:
                for j in range(n_cols):
                    out[j] += ((h * s_y[j] + n_k) + rep) * f_y[j]
            elif has_offset:
                for j in range(n_cols):
                    out[j] += (((h * src[j] * s_y[j] + n_k) + rep) + off) * f_y[j]
            else:
                for j in range(n_cols):
                    out[j] += ((h * src[j] * s_y[j] + n_k) + rep) * f_y[j]


@njit(cache=True, nogil=True, error_model="numpy")
def _pad_periodic(grid, out):
    """``out`` = ``grid`` with ``(out.rows - M) / 2`` rows and ``(out.cols - N) / 2`` columns of periodic images."""
    m, n = grid.shape
    pr, pc = (out.shape[0] - m) // 2, (out.shape[1] - n) // 2
    for i in range(out.shape[0]):
        src = grid[(i - pr) % m]
        row = out[i]
        inner = row[pc:pc + n]
        for u in range(n):
            inner[u] = src[u]
        for u in range(pc):                     # pc < n: the kernel fits the grid
            row[u] = src[(u - pc) % n]
            row[pc + n + u] = src[u % n]


def block_rows(rows: int, cols: int, positive_taps: int) -> int:
    """Core rows per block: about :data:`BLOCK_BYTES` of exponents, at least :data:`MIN_BLOCK_ROWS`."""
    per_row = 8 * max(positive_taps, 1) * cols
    return int(min(rows, max(MIN_BLOCK_ROWS, BLOCK_BYTES // per_row)))


def default_threads() -> int:
    """Threads of a deposition: 2 where the process may run on 2 or more CPUs, else 1."""
    return min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    """The worker threads of the bands after the first (shared by every deposition of the process)."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max(1, default_threads() - 1), thread_name_prefix="lpv-deposition")
    return _POOL


class LpvDeposition:
    """(L1)-(L4) on one ``M x N`` grid with one nominal kernel; holds the work arrays between layers.

    Parameters
    ----------
    kernel : ndarray
        Nominal kernel ``h0`` (odd sides, nm/µm).
    shape : tuple of int
        Grid ``(M, N)``.
    spreading_per_nm, saturation_nm : float
        ``κ`` and ``ρ`` of (L1); ``κ = 0`` gives ``h = h0`` exactly, ``ρ = 0`` no ``tanh``.
    rows_per_block : int, optional
        Override of :func:`block_rows` (tests use small blocks to cross block edges).
    threads : int, optional
        The rows are split into this many contiguous bands, one per thread (the compiled loops and
        numpy's ufuncs release the GIL); default :func:`default_threads`, at most one band per
        block. Every pixel is computed the same way in any band, so the result does not depend on it.
    """

    def __init__(self, kernel: np.ndarray, shape: tuple[int, int], spreading_per_nm: float, saturation_nm: float,
                 *, rows_per_block: int | None = None, threads: int | None = None) -> None:
        self.taps = np.ascontiguousarray(kernel, dtype=float).ravel()
        self.shape = m, n = tuple(int(v) for v in shape)
        kr, kc = np.shape(kernel)
        self.hr, self.hc = hr, hc = kr // 2, kc // 2
        self.centre = self.taps.size // 2
        self.rows_of = np.repeat(np.arange(kr) - hr, kc)
        self.cols_of = np.tile(np.arange(kc) - hc, kr)
        self.positive_rows = self.rows_of[self.centre + 1:].copy()
        self.positive_cols = self.cols_of[self.centre + 1:].copy()
        self.kappa, self.saturation = float(spreading_per_nm), float(saturation_nm)
        self.flat = self.kappa == 0
        self.taps_sum = self.taps.sum()
        self.taps_norm = kernel_norm(self.taps)
        self.block = int(rows_per_block or block_rows(m, n, self.centre))
        blocks = -(-m // self.block)
        bands = max(1, min(int(threads or default_threads()), blocks))
        # contiguous bands of whole blocks, as even as the block count allows
        edges = [self.block * (blocks * i // bands) for i in range(bands)] + [m]
        self.bands = list(zip(edges[:-1], edges[1:]))
        window = (min(self.block, m) + 3 * hr, self.centre, n + 2 * hc)
        self._work = [(np.empty(window), np.empty(window), np.empty((window[0] - hr, n + 2 * hc)), np.empty(n),
                       np.empty(n + 2 * hc)) for _ in self.bands]
        self._padded = np.empty((m + 4 * hr, n + 4 * hc))
        self._f_padded = np.empty((m + 2 * hr, n + 2 * hc))
        self._deviation = np.empty((m, n))
        self._no_offset = np.zeros(self.taps.size)

    @property
    def work_bytes(self) -> int:
        """Bytes of the work arrays held between layers (padded grids, exponent windows, deviation map)."""
        held = [self._padded, self._f_padded, self._deviation, self._no_offset] + [a for w in self._work for a in w]
        return sum(a.nbytes for a in held)

    def __call__(self, topography_nm: np.ndarray, input_um: np.ndarray, noise: np.ndarray,
                 repetitive: np.ndarray, offset: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Height increment (nm) of one layer and the model uncertainty.

        Parameters
        ----------
        topography_nm, input_um : ndarray
            ``g`` (nm) before the layer and ``f`` (µm), both ``M x N``.
        noise : ndarray
            ``Δh`` per tap, shape ``(K, 1, 1)`` (one draw per layer) or ``(K, M, N)`` (per droplet).
        repetitive : ndarray
            ``Δh_rep`` per tap, shape ``(K,)``.
        offset : ndarray, optional
            Per-tap kernel offset, shape ``(K,)``, added last.

        Returns
        -------
        increment : ndarray
            ``Δg`` (M x N, nm), a new array.
        uncertainty : float
            ``mean ‖h(g) - h0‖_F / ‖h0‖_F`` (L4, Afkhami et al. Fig. 4d).
        """
        noise = np.ascontiguousarray(noise, dtype=float)
        layer = (noise, noise.shape[1:] != (1, 1), np.ascontiguousarray(repetitive, dtype=float).ravel(),
                 self._no_offset if offset is None else np.ascontiguousarray(offset, dtype=float).ravel(),
                 offset is not None, np.empty(self.shape))
        _pad_periodic(np.ascontiguousarray(input_um, dtype=float), self._f_padded)
        if not self.flat:
            _pad_periodic(np.ascontiguousarray(topography_nm, dtype=float), self._padded)
        others = [_pool().submit(self._band, *band, work, layer) for band, work in zip(self.bands[1:], self._work[1:])]
        self._band(*self.bands[0], self._work[0], layer)
        for future in others:
            future.result()
        uncertainty = 0.0 if self.flat else float(fixed_order_mean(self._deviation) / self.taps_norm)
        return layer[-1], uncertainty

    def _band(self, begin: int, end: int, work: tuple, layer: tuple) -> None:
        """Rows ``begin .. end`` in blocks.

        Block ``b`` computes the exponents of its own rows only (window rows ``3hr ..``) and takes
        the ``3hr`` window rows and ``2hr`` scale rows it shares with block ``b - 1`` from there, so
        no row is computed twice except the halo of the band's first block.
        """
        hr, hc, block = self.hr, self.hc, self.block
        plus, minus, scale, acc, noise_row = work
        noise, per_pixel, repetitive, offset, has_offset, increment = layer
        previous = 0
        for r0 in range(begin, end, block):
            rows = min(block, end - r0)
            first_t = first_q = 0
            if r0 > begin:                      # rows shared with the previous block
                plus[:3 * hr] = plus[previous:previous + 3 * hr].copy()
                minus[:3 * hr] = minus[previous:previous + 3 * hr].copy()
                scale[:2 * hr] = scale[previous:previous + 2 * hr].copy()
                first_t, first_q = 3 * hr, 2 * hr
            last_t = rows + 3 * hr
            if not self.flat:
                _exponents(self._padded, first_t, last_t, r0, self.positive_rows, self.positive_cols,
                           self.saturation, -self.kappa, plus, minus)
                if self.saturation > 0:
                    tanh_in_place(plus[first_t:last_t].reshape(-1))
                    _exponent(plus, first_t, last_t, -self.kappa, self.saturation, minus)
                exp_in_place(plus[first_t:last_t].reshape(-1))
                exp_in_place(minus[first_t:last_t].reshape(-1))
                _scale_rows(plus, minus, first_q, rows + 2 * hr, self.taps, self.rows_of, self.cols_of,
                            self.centre, self.taps_sum, hr, hc, scale, acc)
            _core_rows(plus, minus, self.taps, self.rows_of, self.cols_of, self.centre, self.flat, noise,
                       per_pixel, repetitive, offset, has_offset, self._f_padded, r0, hr, hc, scale,
                       increment[r0:r0 + rows], self._deviation[r0:r0 + rows], noise_row)
            previous = rows


def warm_up() -> None:
    """Compile every kernel of this module, or load it from the on-disk cache (about 0.3 s), on a small grid.

    The first call of a process pays this anyway; calling it at start-up (the printer does, once per
    process) keeps it out of the first layer. All calls share one type signature, so one call covers them.
    """
    global _WARM
    if _WARM:
        return
    from .kernels import gaussian_kernel
    kernel = gaussian_kernel()
    grid = np.linspace(0.0, 1.0, 64).reshape(8, 8)
    LpvDeposition(kernel, grid.shape, 0.004, 250.0, rows_per_block=4)(
        grid, grid, np.zeros((kernel.size, 1, 1)), np.zeros(kernel.size))
    _WARM = True


_WARM = False
