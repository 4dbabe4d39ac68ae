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

    Every array is a C-contiguous half spectrum ``(M, N // 2 + 1)``, ``input_filter`` real, the rest
    complex. All four terms are computed, as numpy does (a zero filter's ``±0`` products included), and
    the loop has no branch.
    """
    rows, cols = out.shape
    for u in range(rows):
        for v in range(cols):
            s, f, g = scan[u, v], input_spectrum[u, v], input_filter[u, v]
            # E = scale·G - S: numpy's ``layer * G`` (an integer times a complex array) is exact componentwise
            t, p, i = total_reference[u, v], previous_scan[u, v], increment[u, v]
            er, ei = t.real * total_scale - s.real, t.imag * total_scale - s.imag
            dr, di = i.real - (s.real - p.real), i.imag - (s.imag - p.imag)
            acc_r, acc_i = g * f.real, g * f.imag          # real L_f times F: componentwise in numpy
            a = total_filter[u, v]
            acc_r = acc_r + fma(a.real, er, -(a.imag * ei))
            acc_i = acc_i + fma(a.real, ei, a.imag * er)
            a = layer_filter[u, v]
            acc_r = acc_r + fma(a.real, dr, -(a.imag * di))
            acc_i = acc_i + fma(a.real, di, a.imag * dr)
            a, n = reference_filter[u, v], next_reference[u, v]
            out[u, v] = complex(acc_r + fma(a.real, n.real, -(a.imag * n.imag)),
                                acc_i + fma(a.real, n.imag, a.imag * n.real))


_WARM = False


def warm_up() -> None:
    """Compile :func:`layer_spectrum`, or load it from the on-disk cache, on a tiny problem (once per process)."""
    global _WARM
    if _WARM:
        return
    real, spectrum = np.zeros((2, 2)), np.zeros((2, 2), dtype=np.complex128)
    layer_spectrum(real, spectrum, spectrum, spectrum, spectrum, spectrum, spectrum, spectrum, spectrum, spectrum,
                   1.0, spectrum.copy())
    _WARM = True
