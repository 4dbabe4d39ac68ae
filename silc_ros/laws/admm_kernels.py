"""Compiled inner loops of the constrained SILC-MPC ADMM solvers (:mod:`silc_ros.laws.constrained_mpc`).

One ADMM iteration of :class:`~silc_ros.laws.constrained_mpc.HorizonBoxSolver` is a forward FFT of
``z - u``, the per-frequency ``N x N`` product (A1), an inverse FFT and the elementwise clip and dual
update (A2-A3) with the screen (K2). :class:`~silc_ros.laws.constrained_mpc.WeightedHorizonSolver`
adds the split predictions: the adjoint and the cumulative sums of (W2), the shrink (W4, R2) and the
error map of the gradient (W5). The FFTs stay ``scipy.fft``'s; everything between two FFT calls is one
compiled loop here (in numpy it was some fifty array operations per iteration, each with its own
temporary, which cost more than the FFTs themselves at 100 × 100).

Arrays are flattened: spectra ``(maps, F)`` with ``F`` the half-spectrum size, matrices ``(N, N, F)``,
spatial maps ``(maps, P)`` with ``P = M·N``, bounds and weights ``(P,)``. The arithmetic is that of
the numpy formulation, term by term; sums over pixels (the norms of the screen, the film means of
eq. R2) run in pixel order instead of numpy's pairwise order, so results agree to rounding, not bit
for bit. Compiled on first use and cached on disk (``cache=True``).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def frequency_matvec(matrices, spectra, base, out):
    """``out[i] = base[i] + Σ_k matrices[i, k] spectra[k]`` at every frequency (A1 with ``ρ(X + ρI)^{-1}``,
    ∇J of K1 with ``X``).

    ``matrices`` is real and frequency-major, ``(F, N, N)``: one contiguous ``N x N`` matrix per frequency.
    """
    n, size = spectra.shape
    for q in range(size):
        m = matrices[q]
        for i in range(n):
            row = m[i]
            acc = row[0] * spectra[0, q]
            for k in range(1, n):
                acc += row[k] * spectra[k, q]
            out[i, q] = base[i, q] + acc


@njit(cache=True, nogil=True, error_model="numpy")
def _clip(x, low, high):
    return low if x < low else (high if x > high else x)


@njit(cache=True, nogil=True, error_model="numpy")
def box_update(f, z, u, target, lower, upper, relaxation, penalty, lipschitz):
    """(A2)-(A3) in place and the screen (K2); returns ``(‖gap‖², ‖z‖²)``.

    ``target`` holds ``z - u`` of the iterate the f-update used and receives ``z - u`` of the new one
    (the next forward FFT's input); the screen's gradient is ``ρ (target - f)``.
    """
    n, size = z.shape
    gap2 = 0.0
    z2 = 0.0
    for k in range(n):
        fk, zk, uk, tk = f[k], z[k], u[k], target[k]
        for p in range(size):
            low, high = lower[p], upper[p]
            relaxed = zk[p] + relaxation * (fk[p] - zk[p])
            z_new = _clip(relaxed + uk[p], low, high)
            u_new = uk[p] + (relaxed - z_new)
            gradient = penalty * (tk[p] - fk[p])
            gap = z_new - _clip(z_new - gradient / lipschitz, low, high)
            gap2 += gap * gap
            z2 += z_new * z_new
            zk[p], uk[p], tk[p] = z_new, u_new, z_new - u_new
    return gap2, z2


@njit(cache=True, nogil=True, error_model="numpy")
def weighted_f_update(f_inverse, both, transfer, omega_row, active_of_row, penalty, error_penalty, linear, out):
    """(W2) at every frequency, with the adjoint and the predictions of the split (``f_inverse``: real ``(F, N, N)``).

    ``both = [FFT(z - u) (N maps), FFT(y - v) (n_active maps)]``; ``out = [F (N maps), H Σ_{n<=j_a} F_n
    (n_active maps)]``. Row ``i`` of the horizon is active when ``active_of_row[i] >= 0`` (its split
    map index) with weight ``omega_row[i]``; the adjoint of row ``i`` is ``H* Σ_{a: j_a >= i} ω_a S_a``.
    """
    size, n, _ = f_inverse.shape
    rhs = np.empty(n, dtype=np.complex128)
    for q in range(size):
        h = transfer[q]
        h_conj = np.conj(h)
        acc = 0j
        for i in range(n - 1, -1, -1):
            a = active_of_row[i]
            if a >= 0:
                acc += omega_row[i] * both[n + a, q]
            rhs[i] = penalty * both[i, q] + error_penalty * (h_conj * acc) + linear[i, q]
        cumulative = 0j
        m = f_inverse[q]
        for i in range(n):
            row = m[i]
            s = row[0] * rhs[0]
            for k in range(1, n):
                s += row[k] * rhs[k]
            out[i, q] = s
            cumulative += s
            a = active_of_row[i]
            if a >= 0:
                out[n + a, q] = h * cumulative


@njit(cache=True, nogil=True, error_model="numpy")
def weighted_gradient_spectrum(spectra, errors, transfer, omega_row, active_of_row, effort_diagonal, effort_off,
                               linear, out):
    """(W5): ``out = E F - b + Σ_a ω_a A_aᴴ FFT(Q(A_a f - m_a))`` at every frequency (``E`` tridiagonal)."""
    n, size = spectra.shape
    for q in range(size):
        h_conj = np.conj(transfer[q])
        acc = 0j
        for i in range(n - 1, -1, -1):
            a = active_of_row[i]
            if a >= 0:
                acc += omega_row[i] * errors[a, q]
            value = effort_diagonal[i] * spectra[i, q]
            if i < n - 1:
                value += effort_off[i] * spectra[i + 1, q]
            if i > 0:
                value += effort_off[i - 1] * spectra[i - 1, q]
            out[i, q] = (value - linear[i, q]) + h_conj * acc


@njit(cache=True, nogil=True, error_model="numpy")
def weighted_update(spatial, z, u, y, v, lower, upper, relaxation, error_penalty, penalty, lipschitz, film,
                    roughness, shrink, film_scaled, rank_one, denominator, weighted_targets, forward_in):
    """(A2)-(A3) for ``z, u`` and (W4) for ``y, v`` in place, the next forward input and the screen (W7).

    ``spatial = [f (N maps), A f (n_active maps)]``; ``forward_in`` holds ``[z - u, y - v]`` of the
    iterate the f-update used and receives those of the new one. The shrink is
    ``y = (Q + κI)^{-1} (Q m + κ (relaxed + v))``: ``b · shrink`` (``shrink = 1 / (W + κ)``) when
    ``λ_ρ = 0``, Sherman–Morrison (R2) with ``shrink = W + λ_ρ 1_film + κ`` otherwise. Returns
    ``(‖gap‖², ‖z‖²)`` of the screen with the f-block's gradient ``ρ (z - u - f)``.
    """
    n, size = z.shape
    n_active = y.shape[0]
    gap2 = 0.0
    z2 = 0.0
    for k in range(n):
        fk, zk, uk, tk = spatial[k], z[k], u[k], forward_in[k]
        for p in range(size):
            low, high = lower[p], upper[p]
            relaxed = zk[p] + relaxation * (fk[p] - zk[p])
            z_new = _clip(relaxed + uk[p], low, high)
            u_new = uk[p] + (relaxed - z_new)
            gap = z_new - _clip(z_new - penalty * (tk[p] - fk[p]) / lipschitz, low, high)
            gap2 += gap * gap
            z2 += z_new * z_new
            zk[p], uk[p], tk[p] = z_new, u_new, z_new - u_new
    for a in range(n_active):
        pred, ya, va, wt, out = spatial[n + a], y[a], v[a], weighted_targets[a], forward_in[n + a]
        if roughness == 0:
            for p in range(size):
                relaxed = ya[p] + relaxation * (pred[p] - ya[p])
                y_new = (wt[p] + error_penalty * (relaxed + va[p])) * shrink[p]
                v_new = va[p] + (relaxed - y_new)
                ya[p], va[p], out[p] = y_new, v_new, y_new - v_new
            continue
        scaled_sum = 0.0
        for p in range(size):
            relaxed = ya[p] + relaxation * (pred[p] - ya[p])
            scaled = (wt[p] + error_penalty * (relaxed + va[p])) / shrink[p]
            out[p] = scaled                                 # (R2) first term, completed below
            scaled_sum += film[p] * scaled
        correction = scaled_sum / denominator
        for p in range(size):
            relaxed = ya[p] + relaxation * (pred[p] - ya[p])
            y_new = out[p] + rank_one * film_scaled[p] * correction
            v_new = va[p] + (relaxed - y_new)
            ya[p], va[p], out[p] = y_new, v_new, y_new - v_new
    return gap2, z2


def warm_up() -> None:
    """Compile every kernel here, or load it from the on-disk cache, on a tiny problem (once per process).

    :class:`~silc_ros.laws.constrained_mpc.ConstrainedSilcMpcLaw` calls it when it is built, so that a
    controller's first layer update does not pay it. The argument types are those of the solvers' calls.
    """
    global _WARM
    if _WARM:
        return
    n, size = 2, 3
    real, spectra = np.zeros((n, size)), np.zeros((n, size), dtype=np.complex128)
    matrices = np.zeros((size, n, n))                    # real symmetric N x N per frequency
    rows, index = np.zeros(n), np.arange(n, dtype=np.int64)
    frequency_matvec(matrices, spectra, spectra, spectra.copy())
    box_update(real, real.copy(), real.copy(), real.copy(), real[0], real[0] + 1.0, 1.0, 1.0, 1.0)
    both = np.zeros((2 * n, size), dtype=np.complex128)
    weighted_f_update(matrices, both, spectra[0], rows, index, 1.0, 1.0, spectra, both.copy())
    weighted_gradient_spectrum(spectra, spectra, spectra[0], rows, index, rows, rows[:1], spectra, spectra.copy())
    for roughness in (0.0, 1.0):
        weighted_update(np.zeros((2 * n, size)), real.copy(), real.copy(), real.copy(), real.copy(), real[0],
                        real[0] + 1.0, 1.0, 1.0, 1.0, 1.0, real[0], roughness, real[0] + 1.0, real[0], 0.0, 1.0,
                        real, np.zeros((2 * n, size)))
    _WARM = True


_WARM = False
