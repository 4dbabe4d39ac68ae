"""Compiled loop of the linear laws' layer update (:meth:`SpectralLaw.apply_to_scan`).

One pass over the half spectrum forms the total and the layer error from the scan's spectrum
(Afkhami et al. 2022, eq. 3) and applies the four filters (eq. 6b). In numpy that was eleven array
operations, each with its own temporary, which cost more than the FFTs at 1024 × 1024.

The arithmetic is that of the numpy formulation, term by term and in its order
(:meth:`SpectralLaw.apply` is the reference, and ``tests/test_update_laws.py`` compares the two bit for
bit). One detail fixes it: numpy multiplies complex arrays on x86-64 with AVX2/FMA (and on AVX-512)
with fused multiply-adds, ``re = fma(a_r, b_r, -a_i b_i)``, ``im = fma(a_r, b_i, a_i b_r)``; the loop
here does the same with the ``llvm.fma`` intrinsic, so its result does not depend on the CPU (a
machine without FMA computes the same fused products, only slower; numpy there rounds the products
apart, and the reference bags recorded with FMA would not replay there).
"""
from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (IEEE 754 fused multiply-add, ``llvm.fma.f64``)."""
    signature = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, sig, args):
        return builder.fma(*args)

    return signature, codegen


@njit(cache=True, nogil=True, error_model="numpy")
def layer_spectrum(input_filter, total_filter, layer_filter, reference_filter, input_spectrum, scan, previous_scan,
                   increment, total_reference, next_reference, total_scale, out):
    """``out = L_f F + L_e E + L_Δe ΔE + L_r R`` with ``E = total_scale · G - S`` and ``ΔE = I - (S - S_prev)``.

    The half spectrum in ``rfft2`` order, flat, complex arrays viewed as float64 pairs (re, im):
    ``input_filter`` real (length ``F``), every other array ``2F``. All four terms are computed, as numpy
    does (a zero filter's ``±0`` products included), and the loop has no branch, so that it is vectorised.
    """
    for q in range(input_filter.size):
        re, im = 2 * q, 2 * q + 1
        sr, si = scan[re], scan[im]
        # E = scale·G - S: numpy's ``layer * G`` (an integer times a complex array) is exact componentwise
        er = total_reference[re] * total_scale - sr
        ei = total_reference[im] * total_scale - si
        dr = increment[re] - (sr - previous_scan[re])
        di = increment[im] - (si - previous_scan[im])
        g = input_filter[q]
        acc_r, acc_i = g * input_spectrum[re], g * input_spectrum[im]     # real L_f times F: componentwise
        ar, ai = total_filter[re], total_filter[im]
        acc_r = acc_r + fma(ar, er, -(ai * ei))
        acc_i = acc_i + fma(ar, ei, ai * er)
        ar, ai = layer_filter[re], layer_filter[im]
        acc_r = acc_r + fma(ar, dr, -(ai * di))
        acc_i = acc_i + fma(ar, di, ai * dr)
        ar, ai = reference_filter[re], reference_filter[im]
        nr, ni = next_reference[re], next_reference[im]
        out[re] = acc_r + fma(ar, nr, -(ai * ni))
        out[im] = acc_i + fma(ar, ni, ai * nr)


_WARM = False


def warm_up() -> None:
    """Compile :func:`layer_spectrum`, or load it from the on-disk cache, on a tiny problem (once per process)."""
    global _WARM
    if _WARM:
        return
    real, spectrum = np.zeros(2), np.zeros(4)
    layer_spectrum(real, spectrum, spectrum, spectrum, spectrum, spectrum, spectrum, spectrum, spectrum, spectrum,
                   1.0, spectrum.copy())
    _WARM = True
