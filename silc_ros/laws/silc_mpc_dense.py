"""Dense lifted SILC-MPC reference solver (Afkhami et al. eq. 9-12), for small grids only.

Builds the lifted plant matrix ``H0`` (BCCB, ``MN x MN``, row-major
vectorisation ``V(p) = vec(pᵀ)`` as in Altın et al. Sec. II-A) and the block
matrices ``X`` (``MN·N x MN·N``), ``Z`` (``MN·N x 3MN``) and ``Y`` of eq. (9)
with the blocks derived from cost (8) (see :mod:`silc_ros.laws.silc_mpc` for the
blocks and where they differ from the printed eq. 10-12), then solves
``X f* = -(Z u_ILC + Y)`` with ``u_ILC = [e_l, f_l, Δe_l]``.

This is what Afkhami et al. computes (1.22 s to 20.9 s per layer at 100 x 100 in
Table 1). It exists to check the per-frequency fast path; it refuses grids
whose lifted system would not fit comfortably in memory.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

from ..model.kernels import embed_kernel
from .silc_mpc import MpcWeights, horizon_gains

#: Largest lifted dimension ``M·N·N_mpc`` the dense solver accepts (X is then 8·n² bytes ≈ 0.6 GB).
MAX_LIFTED_DIMENSION = 9000


def lifted_plant(kernel: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """BCCB matrix ``H`` with ``vec(h ⊛ f) = H vec(f)`` on the periodic ``M x N`` grid."""
    rows, cols = shape
    impulse = embed_kernel(kernel, shape)
    y, x = np.divmod(np.arange(rows * cols), cols)
    return impulse[(y[:, None] - y[None, :]) % rows, (x[:, None] - x[None, :]) % cols]


def check_dense_size(shape: tuple[int, int], horizon: int) -> None:
    """Raise ``ValueError`` with the reason when the lifted system is too large to build."""
    dimension = shape[0] * shape[1] * horizon
    if dimension > MAX_LIFTED_DIMENSION:
        gigabytes = 8.0 * dimension ** 2 / 2 ** 30
        raise ValueError(
            f"dense SILC-MPC refuses a {shape[0]}x{shape[1]} grid with N_mpc={horizon}: X would be "
            f"{dimension}x{dimension} ({gigabytes:.1f} GiB) and its solve O(n^3); "
            f"the limit is M*N*N_mpc <= {MAX_LIFTED_DIMENSION}. Use the fast per-frequency solver.")


class DenseSilcMpc:
    """Lifted ``X, Z, Y`` of Afkhami et al. eq. (9) on a small grid, solved densely.

    Parameters
    ----------
    kernel : ndarray
        Nominal droplet kernel ``h0`` (odd support).
    shape : tuple of int
        Grid ``(M, N)``.
    weights : MpcWeights
        ``q, s, r, P_N``.
    """

    def __init__(self, kernel: np.ndarray, shape: tuple[int, int], weights: MpcWeights) -> None:
        check_dense_size(shape, weights.horizon)
        self.shape = shape
        self.weights = weights
        n = weights.horizon
        size = shape[0] * shape[1]
        plant = lifted_plant(kernel, shape)
        gram = plant.T @ plant
        eye = np.eye(size)
        q = np.asarray(weights.q)
        r = np.append(np.asarray(weights.r), 0.0)
        tail, total_gain, self._reference_gain = horizon_gains(weights)

        blocks = [[None] * n for _ in range(n)]
        for i in range(1, n + 1):
            for k in range(1, n + 1):
                block = tail[max(i, k) - 1] * gram
                if i == k == 1:
                    block = block + (q[0] + q[1]) * gram
                if i == k:
                    block = block + (weights.s[i - 1] + r[i - 1] + r[i]) * eye
                elif abs(i - k) == 1:
                    block = block - r[max(i, k) - 1] * eye
                blocks[i - 1][k - 1] = block
        self.X = np.block(blocks)

        zero = np.zeros((size, size))
        z_rows = []
        for i in range(1, n + 1):
            z_e = -total_gain[i - 1] * plant.T
            if i == 1:
                z_f = -(q[0] + q[1]) * gram - r[0] * eye
                z_d = -(q[0] + q[1]) * plant.T
            else:
                z_f = z_d = zero
            z_rows.append([z_e, z_f, z_d])
        self.Z = np.block(z_rows)
        self._plant_transpose = plant.T
        self._factor = scipy.linalg.cho_factor(self.X)

    def y_vector(self, increment_nm: np.ndarray) -> np.ndarray:
        """``Y`` of eq. (9) for the desired increment map ``r``."""
        projected = self._plant_transpose @ np.ravel(increment_nm)
        return -np.concatenate([gain * projected for gain in self._reference_gain])

    def plan(self, input_um: np.ndarray, total_error_nm: np.ndarray, layer_error_nm: np.ndarray,
             increment_nm: np.ndarray) -> np.ndarray:
        """Optimal horizon ``(N, M, N)``: ``f* = -X^{-1}(Z u_ILC + Y)``."""
        u_ilc = np.concatenate([np.ravel(total_error_nm), np.ravel(input_um), np.ravel(layer_error_nm)])
        rhs = -(self.Z @ u_ilc + self.y_vector(increment_nm))
        plan = scipy.linalg.cho_solve(self._factor, rhs)
        return plan.reshape((self.weights.horizon,) + self.shape)

    def next_input(self, input_um: np.ndarray, total_error_nm: np.ndarray, layer_error_nm: np.ndarray,
                   increment_nm: np.ndarray) -> np.ndarray:
        """Receding horizon: only ``f_{l+1}`` is applied."""
        return self.plan(input_um, total_error_nm, layer_error_nm, increment_nm)[0]
