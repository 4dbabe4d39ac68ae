"""Brute-force minimisers of the SILC costs, built term by term in the lifted domain.

Independent of the X, Z, Y blocks and of the per-frequency solver: each cost
term ``w ‖A f - b‖²`` becomes rows ``sqrt(w) A``, ``sqrt(w) b`` of one
least-squares problem over the stacked horizon, solved by numpy's lstsq.
"""
from __future__ import annotations

import numpy as np


def minimise_mpc_cost(plant: np.ndarray, q, s, r, terminal, input_um, total_error, layer_error, increment):
    """Minimiser of Afkhami et al. cost (8) with the predictions of eq. (5) and eq. (13)."""
    n = len(s)
    size = plant.shape[0]
    eye = np.eye(size)
    f0, e0, d0, ref = (np.ravel(v) for v in (input_um, total_error, layer_error, increment))
    d = d0 + plant @ f0                     # next-layer disturbance estimate of eq. (5)
    rows, rhs = [], []

    def term(weight, blocks, target):
        if weight == 0:
            return
        a = np.zeros((size, size * n))
        for j, block in blocks:
            a[:, j * size:(j + 1) * size] += block
        rows.append(np.sqrt(weight) * a)
        rhs.append(np.sqrt(weight) * target)

    # Δe_{l+1} = d - H f_1 ;  e_{l+1} = e_l + d - H f_1
    term(q[0], [(0, -plant)], -d)
    term(q[1], [(0, -plant)], -(e0 + d))
    # e_{l+j} = e_l + j r - H Σ_{k<=j} f_k   (j >= 2), terminal on e_{l+N} (eq. 13 prediction)
    for j in range(2, n + 1):
        term(q[j], [(k, -plant) for k in range(j)], -(e0 + j * ref))
    term(terminal, [(k, -plant) for k in range(n)], -(e0 + n * ref))
    for j in range(n):
        term(s[j], [(j, eye)], np.zeros(size))
        term(r[j], [(j, eye)] + ([(j - 1, -eye)] if j else []), f0 if j == 0 else np.zeros(size))
    solution, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return solution.reshape(n, size)
