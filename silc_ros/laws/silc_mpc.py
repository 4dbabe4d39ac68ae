"""Receding-horizon SILC-MPC with terminal cost, solved per spatial frequency.

Cost (Afkhami et al. eq. 8), horizon ``N = N_mpc``, inputs ``f_1..f_N`` standing for
``f_{l+1}..f_{l+N}``, known ``f_0 = f_l``, ``e_l``, ``Δe_l`` and the desired
increment ``r = Δg_d``:

    J = q_Δe |Δe_{l+1}|² + q_1 |e_{l+1}|²                      (J^ILC, eq. 4)
      + Σ_{j=2..N} q_j |e_{l+j}|² + P_N |e_{l+N}|²              (J^MPC, eq. 8b)
      + Σ_{j=1..N} s_j |f_j|² + r_j |f_j - f_{j-1}|²

with the predictions the paper uses: eq. (5) for the ILC part,
``Δe_{l+1} = d - H0 f_1`` and ``e_{l+1} = e_l + d - H0 f_1`` where
``d = Δe_l + H0 f_l``, and eq. (13) for the MPC part,
``e_{l+j} = e_l + j r - H0 Σ_{n<=j} f_n``. ``q = [q_Δe, q_1, ..., q_N]``,
``s = [s_1..s_N]``, ``r = [r_1..r_N]`` as in Afkhami et al. Table 1.

Setting the gradient to zero gives ``X f + Z u_ILC + Y = 0`` (eq. 9). Every
block of X, Z, Y is BCCB, so per spatial frequency ``(u, v)`` this is an
``N x N`` *real* symmetric system in ``|H0|²`` (derived from the cost):

    X_ik = |H0|² (δ_i1 δ_k1 (q_Δe + q_1) + Σ_{j>=max(i,k), j>=2} q_j + P_N)
           + δ_ik (s_i + r_i + r_{i+1}) - δ_|i-k|=1 r_max(i,k)      (r_{N+1} = 0)
    Z_i,e  = -H0* (Σ_{j>=i} q_j + P_N)
    Z_1,f  = -(q_Δe + q_1)|H0|² - r_1,   Z_1,Δe = -(q_Δe + q_1) H0*   (zero for i > 1)
    Y_i    = -H0* (Σ_{j>=max(i,2)} j q_j + N P_N) R

Differences from the printed equations, where the cost wins:

- eq. (10): the off-diagonal blocks are printed as ``-H0ᵀ(P_N I + Σ Q_n) H0``;
  the cost gives ``+H0ᵀ(P_N I + Σ_{n>=max(i,j)} Q_n) H0`` (both predicted
  errors carry ``-H0``, so their product is positive). With the printed sign
  the solve is not the minimiser of (8) (see ``tests/test_update_laws.py``).
- eq. (12): ``Y(i)`` for ``i > 1`` is printed with the sum from ``n = 2``; the
  cost gives the sum from ``n = i`` (only ``e_{l+j}`` with ``j >= i`` depend on
  ``f_{l+i}``).
- eq. (11): the index of ``Q`` in ``Z_{i,1}`` is printed as ``Q_j``; it is
  ``Σ_{n>=i} Q_n``.

Only ``f_{l+1}`` is applied and all is recomputed each layer (receding
horizon), so the law collapses to four precomputed filters on the half
spectrum: ``F_{l+1} = L_f F_l + L_e E_l + L_Δe ΔE_l + L_r R``, with
``[w_1..w_N]`` the first row of ``X^{-1}``:

    L_f = w_1 ((q_Δe + q_1)|H0|² + r_1),   L_Δe = w_1 (q_Δe + q_1) H0*,
    L_e = Σ_i w_i H0* (Σ_{j>=i} q_j + P_N),
    L_r = Σ_i w_i H0* (Σ_{j>=max(i,2)} j q_j + N P_N).

This is the DFT reformulation that Afkhami et al. name as future work: a layer update
costs a few FFTs instead of inverting an ``MN·N_mpc`` square matrix.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .no_silc import check_weights
from .spectral_law import SpectralLaw


@dataclass(frozen=True)
class MpcWeights:
    """Weights of Afkhami et al. eq. (8): ``q`` (N+1 values), ``s`` and ``r`` (N each), terminal ``P_N``."""

    q: tuple[float, ...]
    s: tuple[float, ...]
    r: tuple[float, ...]
    terminal: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "q", tuple(float(v) for v in np.atleast_1d(self.q)))
        object.__setattr__(self, "s", tuple(float(v) for v in np.atleast_1d(self.s)))
        object.__setattr__(self, "r", tuple(float(v) for v in np.atleast_1d(self.r)))
        horizon = len(self.s)
        if horizon < 1:
            raise ValueError("the horizon N_mpc must be at least 1 (s and r need one weight per layer)")
        if len(self.r) != horizon or len(self.q) != horizon + 1:
            raise ValueError(
                f"weights do not match one horizon: len(q) must be N_mpc+1, len(s) = len(r) = N_mpc; "
                f"got len(q)={len(self.q)}, len(s)={len(self.s)}, len(r)={len(self.r)}")
        check_weights(q=self.q, s=self.s, r=self.r, terminal=self.terminal)
        if min(np.add(self.s, self.r)) <= 0 and not (self.q[0] + self.q[1] > 0):
            raise ValueError("every layer needs s_j + r_j > 0 or a positive error weight")

    @property
    def horizon(self) -> int:
        """``N_mpc``."""
        return len(self.s)

    def as_dict(self) -> dict:
        return {"q": list(self.q), "s": list(self.s), "r": list(self.r), "terminal": self.terminal,
                "horizon": self.horizon}


def horizon_gains(weights: MpcWeights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three weight sums of the horizon, for layers ``i = 1..N`` (arrays of length ``N``).

    - ``tail_i = Σ_{j>=max(i,2)} q_j + P_N``: error weight of the Hessian blocks ``X_ik``, ``i = max(i, k)``;
    - ``total_i = Σ_{j>=i} q_j + P_N``: gain of ``e_l`` in row ``i`` (``Z_{i,e}``);
    - ``reference_i = Σ_{j>=max(i,2)} j q_j + N P_N``: gain of ``r`` in row ``i`` (``Y_i``).

    ``q`` is indexed as in Afkhami et al.: ``q[0] = q_Δe``, ``q[j] = q_j``.
    """
    q = np.asarray(weights.q)
    n = weights.horizon
    layers = range(1, n + 1)
    tail = np.array([q[max(i, 2):].sum() for i in layers]) + weights.terminal
    total = np.array([q[i:].sum() for i in layers]) + weights.terminal
    reference = np.array([sum(j * q[j] for j in range(max(i, 2), n + 1)) for i in layers]) + n * weights.terminal
    return tail, total, reference


def horizon_matrices(power: np.ndarray, weights: MpcWeights) -> np.ndarray:
    """Per-frequency Hessians ``X(u, v)``, shape ``power.shape + (N, N)``, real symmetric.

    ``power`` is ``|H0(u, v)|²``.
    """
    n = weights.horizon
    q = np.asarray(weights.q)
    s = np.asarray(weights.s)
    r = np.append(np.asarray(weights.r), 0.0)
    tail = horizon_gains(weights)[0]
    idx = np.arange(1, n + 1)
    error_weight = tail[np.maximum.outer(idx, idx) - 1]
    error_weight[0, 0] += q[0] + q[1]
    constant = np.diag(s + r[:-1] + r[1:])
    for i in range(n - 1):
        constant[i, i + 1] = constant[i + 1, i] = -r[i + 1]
    return power[..., None, None] * error_weight + constant


def _first_row_of_inverse(hessians: np.ndarray) -> np.ndarray:
    """``[X^{-1}]_{1,:}`` for each frequency (X symmetric, so it is the first column)."""
    unit = np.zeros(hessians.shape[:-1])
    unit[..., 0] = 1.0
    return np.linalg.solve(hessians, unit[..., None])[..., 0]


def silc_mpc_law(transfer: np.ndarray, weights: MpcWeights) -> SpectralLaw:
    """Receding-horizon SILC-MPC filters (fast path), precomputed once per design.

    Parameters
    ----------
    transfer : ndarray
        Nominal ``H0(u, v)`` (half spectrum).
    weights : MpcWeights
        ``q, s, r, P_N`` of Afkhami et al. eq. (8).
    """
    q = np.asarray(weights.q)
    power = np.abs(transfer) ** 2
    row = _first_row_of_inverse(horizon_matrices(power, weights))
    conj = np.conj(transfer)
    _, total_gain, reference_gain = horizon_gains(weights)
    w1 = row[..., 0]
    q_first = q[0] + q[1]
    return SpectralLaw(
        "silc_mpc",
        input_filter=w1 * (q_first * power + weights.r[0]),
        total_error_filter=conj * (row @ total_gain),
        layer_error_filter=w1 * q_first * conj,
        reference_filter=conj * (row @ reference_gain),
        parameters=weights.as_dict(),
    )


def silc_mpc_plan(transfer: np.ndarray, weights: MpcWeights, input_spectrum: np.ndarray,
                  total_error_spectrum: np.ndarray, layer_error_spectrum: np.ndarray,
                  reference_spectrum: np.ndarray) -> np.ndarray:
    """Whole optimal horizon ``[F_{l+1}, ..., F_{l+N}]`` (shape ``(N,) + spectrum shape``).

    Solves ``X f = -(Z u_ILC + Y)`` at every frequency; used by tests and by the
    constrained solver. The receding-horizon law applies only the first block.
    """
    q = np.asarray(weights.q)
    n = weights.horizon
    power = np.abs(transfer) ** 2
    conj = np.conj(transfer)
    hessians = horizon_matrices(power, weights)
    _, total_gain, reference_gain = horizon_gains(weights)
    rhs = np.zeros(power.shape + (n,), dtype=complex)
    for i in range(n):
        rhs[..., i] = conj * (total_gain[i] * total_error_spectrum + reference_gain[i] * reference_spectrum)
    q_first = q[0] + q[1]
    rhs[..., 0] += (q_first * power + weights.r[0]) * input_spectrum + q_first * conj * layer_error_spectrum
    plan = np.linalg.solve(hessians.astype(complex), rhs[..., None])[..., 0]
    return np.moveaxis(plan, -1, 0)
