"""Higher-order SILC (HO-SILC) on layer and total error, Afkhami et al. Sec. 3.1.

Cost (Afkhami et al. eq. 4), with ``Q_Δe = q_Δe I``, ``Q_1 = q_1 I``, ``S_1 = s_1 I``,
``R_1 = r_1 I``:

    J = q_Δe |Δe_{l+1}|² + q_1 |e_{l+1}|² + s_1 |f_{l+1}|² + r_1 |f_{l+1} - f_l|²

with the prediction of Afkhami et al. eq. (5): the next layer sees the same
disturbance as the last one, ``Δe_{l+1} = Δe_l + H0 f_l - H0 f_{l+1}`` and
``e_{l+1} = e_l + Δe_{l+1}``. Setting the gradient to zero gives
``F_{l+1} = L_f F_l + L_e E_l + L_Δe ΔE_l`` (eq. 6b) with (eq. 7)

    L_f  = ((q_1 + q_Δe)|H0|² + r_1) / D
    L_e  = q_1 H0* / D
    L_Δe = (q_1 + q_Δe) H0* / D,          D = (q_1 + q_Δe)|H0|² + s_1 + r_1.

Eq. (7) agrees with the minimiser of cost (4); the tests check it against a
brute-force lifted least-squares solve.
"""
from __future__ import annotations

import numpy as np

from .no_silc import check_weights
from .spectral_law import SpectralLaw


def ho_silc_filters(transfer: np.ndarray, q_layer: float, q_total: float, s: float, r: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """HO-SILC filters ``(L_f, L_e, L_Δe)`` of Afkhami et al. eq. (7).

    Parameters
    ----------
    transfer : ndarray
        Nominal ``H0(u, v)``.
    q_layer, q_total : float
        ``q_Δe`` (layer-error weight) and ``q_1`` (total-error weight).
    s, r : float
        ``s_1`` (input weight) and ``r_1`` (input-change weight).
    """
    check_weights(q_layer=q_layer, q_total=q_total, s=s, r=r)
    power = np.abs(transfer) ** 2
    q_sum = q_layer + q_total
    denominator = q_sum * power + s + r
    conj = np.conj(transfer)
    return (q_sum * power + r) / denominator, q_total * conj / denominator, q_sum * conj / denominator


def ho_silc_law(transfer: np.ndarray, q_layer: float, q_total: float, s: float, r: float) -> SpectralLaw:
    """HO-SILC as a :class:`SpectralLaw`."""
    input_filter, total_filter, layer_filter = ho_silc_filters(transfer, q_layer, q_total, s, r)
    return SpectralLaw("ho_silc", input_filter, total_filter, layer_filter, np.zeros_like(total_filter),
                       {"q": [float(q_layer), float(q_total)], "s": [float(s)], "r": [float(r)]})
