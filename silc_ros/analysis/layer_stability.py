"""Layer-to-layer closed-loop stability of HO-SILC and SILC-MPC, per spatial frequency (beyond Altın et al.).

Altın et al. (Sec. VIII) leaves the layer-to-layer problem open; Afkhami et al.'s laws are
all of the form (Afkhami et al. eq. 6b, :mod:`silc_ros.laws.spectral_law`)

    F_{l+1} = L_f F_l + L_e E_l + L_Δe ΔE_l + L_r R.

Closing the loop. Layer ``l`` prints ``F_l`` on the plant ``H`` (nm/µm, BCCB,
possibly ``H = H0 + ΔH``), so at every spatial frequency

    ΔE_l = R - H F_l,            E_l = E_{l-1} + ΔE_l = E_{l-1} + R - H F_l.

Substituting both into the law eliminates ``E_l`` and ``ΔE_l``:

    F_{l+1} = (L_f - (L_e + L_Δe) H) F_l + L_e E_{l-1} + (L_e + L_Δe + L_r) R.

With the state ``x_l = (F_l, E_{l-1})`` this is ``x_{l+1} = A x_l + b R``,

    A = [[L_f - (L_e + L_Δe) H,  L_e],        b = [L_e + L_Δe + L_r,
         [-H,                     1 ]],             1               ],

a 2x2 companion-like matrix per frequency (the state is minimal: ``F`` and
``E`` are independent, and ``ΔE_l`` is a function of them). Its eigenvalues
solve ``λ² - tr A λ + det A = 0`` with ``tr A = 1 + L_f - (L_e + L_Δe) H`` and
``det A = L_f - L_Δe H``. NO-SILC (``L_e = 0``) has the eigenvalues
``T_o = L_f - L_Δe H`` and ``1``: its layer error converges but the total error
integrates (the drift Afkhami et al. Sec. 3 describes).

Rates. For ``ρ(A) < 1`` the layer error ``ΔE_l`` converges to 0 and ``E_l`` to
``E* = ((1 - L_f) F* - L_r R)/L_e`` with ``F* = R/H`` geometrically, as
``ρ(A)^l`` (the slowest excited bin dominates). A nonzero ``E*`` (the price of
``s > 0``) makes the normalised total error ``‖e_l‖/‖g_d(l)‖`` decay as ``1/l``.

Worst case over a plant-error disc. A BCCB plant error with
``‖ΔH‖₁ ≤ r_int`` has ``|ΔH(u, v)| ≤ r_int`` at every bin. ``A`` depends
affinely (so holomorphically) on ``H``, hence ``ΔH ↦ ρ(A(H0 + ΔH))`` is
subharmonic (Vesentini 1968), and the maximum over the closed disc
``|ΔH| ≤ r`` is attained on its boundary circle: sampling the circle suffices
(``tests/test_layer_stability.py`` checks it against interior samples). Per-bin
discs are a superset of the realisable BCCB errors (DC and Nyquist bins are
real for real kernels), so the worst case is an upper bound; spatially
varying plant errors couple frequencies and are not covered.

Units: filters as the controller applies them (``design.build_law``, errors in
nm, inputs in µm), plant in nm/µm; the spectral radius does not depend on
the scaling of the state.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..laws.presets import ControllerDesign
from ..laws.spectral_law import SpectralLaw
from ..model.kernels import kernel_transfer
from .rmc import spectral_norm_of_map

#: Points on the boundary circle ``|ΔH| = r`` sampled per bin by the worst-case analysis.
DEFAULT_CIRCLE_POINTS = 64


def closed_loop_matrices(law: SpectralLaw, plant_transfer: np.ndarray) -> np.ndarray:
    """Per-bin closed-loop matrices ``A(u, v)`` on the state ``(F_l, E_{l-1})``, shape ``(..., 2, 2)``."""
    h = np.asarray(plant_transfer, dtype=complex)
    lf, le, lde = law.input_filter, law.total_error_filter, law.layer_error_filter
    a = np.empty(np.broadcast(h, lf).shape + (2, 2), dtype=complex)
    a[..., 0, 0] = lf - (le + lde) * h
    a[..., 0, 1] = le
    a[..., 1, 0] = -h
    a[..., 1, 1] = 1.0
    return a


def _trace_and_determinant(law: SpectralLaw, plant_transfer: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = np.asarray(plant_transfer, dtype=complex)
    lf, le, lde = law.input_filter, law.total_error_filter, law.layer_error_filter
    return 1.0 + lf - (le + lde) * h, lf - lde * h


def eigenvalues(trace: np.ndarray, determinant: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both roots of ``λ² - trace λ + determinant = 0``, elementwise (numerically stable form)."""
    trace = np.asarray(trace, dtype=complex)
    determinant = np.asarray(determinant, dtype=complex)
    root = np.sqrt(trace * trace - 4.0 * determinant)
    # pick the sign that avoids cancellation, then use λ1 λ2 = det
    big = 0.5 * (trace + np.where(np.real(np.conj(trace) * root) >= 0, root, -root))
    with np.errstate(divide="ignore", invalid="ignore"):
        small = np.where(big != 0, determinant / big, 0.5 * (trace - root))
    return big, small


def spectral_radius_map(law: SpectralLaw, plant_transfer: np.ndarray) -> np.ndarray:
    """``ρ(A(u, v))`` on the half spectrum, for the plant ``plant_transfer`` (nm/µm)."""
    first, second = eigenvalues(*_trace_and_determinant(law, plant_transfer))
    return np.maximum(np.abs(first), np.abs(second))


def worst_case_spectral_radius_map(law: SpectralLaw, plant_transfer: np.ndarray, radius: float,
                                   points: int = DEFAULT_CIRCLE_POINTS) -> np.ndarray:
    """``max_{|ΔH| = radius} ρ(A(H + ΔH))`` per bin (= the max over the disc, see the module docstring)."""
    if radius < 0:
        raise ValueError("radius must be nonnegative")
    if radius == 0:
        return spectral_radius_map(law, plant_transfer)
    circle = radius * np.exp(2j * np.pi * np.arange(points) / points)
    h = np.asarray(plant_transfer, dtype=complex)
    worst = np.zeros(h.shape)
    for delta in circle:
        worst = np.maximum(worst, spectral_radius_map(law, h + delta))
    return worst


def stability_radius(law: SpectralLaw, plant_transfer: np.ndarray, points: int = DEFAULT_CIRCLE_POINTS,
                     upper: float | None = None, tolerance: float = 1e-3) -> float:
    """Largest ``r`` (nm/µm) with ``max_bins max_{|ΔH| ≤ r} ρ(A) < 1``, by bisection (relative ``tolerance``).

    0 if the nominal loop is not stable; ``upper`` (default 10·max|H|) if stable up to it.
    """
    h = np.asarray(plant_transfer, dtype=complex)
    if spectral_radius_map(law, h).max() >= 1:
        return 0.0
    high = float(upper if upper is not None else 10.0 * np.abs(h).max())
    if worst_case_spectral_radius_map(law, h, high, points).max() < 1:
        return high
    low = 0.0
    while high - low > tolerance * high:
        mid = 0.5 * (low + high)
        if worst_case_spectral_radius_map(law, h, mid, points).max() < 1:
            low = mid
        else:
            high = mid
    return low


def steady_state(law: SpectralLaw, plant_transfer: np.ndarray, reference_spectrum: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Fixed point ``(F*, E*)`` of the loop: ``H F* = R`` and ``E* = ((1 - L_f) F* - L_r R)/L_e``.

    Bins where ``R = 0`` have ``F* = E* = 0``; bins with ``L_e = 0`` (NO-SILC) have no
    fixed total error (``nan``): the total error integrates there.
    """
    h = np.asarray(plant_transfer, dtype=complex)
    r = np.asarray(reference_spectrum, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        f_star = np.where(r != 0, r / h, 0.0)
        e_star = np.where(r != 0, ((1.0 - law.input_filter) * f_star - law.reference_filter * r)
                          / law.total_error_filter, 0.0)
    return f_star, e_star


@dataclass(frozen=True)
class ErrorPrediction:
    """Per-layer normalised errors predicted by the linear loop (as :mod:`silc_ros.model.metrics` defines them)."""

    layer_error: np.ndarray
    total_error: np.ndarray
    layer_error_spectra: np.ndarray   # ΔE_l, shape (layers,) + half spectrum


def predict_errors(law: SpectralLaw, plant_transfer: np.ndarray, first_input_spectrum: np.ndarray,
                   initial_total_error_spectrum: np.ndarray, reference_spectrum: np.ndarray,
                   shape: tuple[int, int], layers: int) -> ErrorPrediction:
    """Iterate ``x_{l+1} = A x_l + b R`` from ``x_1 = (F_1, E_0)`` and report ``‖Δe_l‖/‖Δg_d‖``, ``‖e_l‖/‖g_d(l)‖``.

    ``E_0`` is minus the substrate's spectrum (``e_0 = g_d(0) - g_0``). No
    saturation: valid while the input stays within the printer limits.
    """
    h = np.asarray(plant_transfer, dtype=complex)
    f = np.asarray(first_input_spectrum, dtype=complex)
    e = np.asarray(initial_total_error_spectrum, dtype=complex)
    r = np.asarray(reference_spectrum, dtype=complex)
    reference_norm = float(spectral_norm_of_map(r, shape))
    layer_errors, total_errors, spectra = [], [], []
    for layer in range(1, layers + 1):
        delta = r - h * f
        e = e + delta
        spectra.append(delta)
        layer_errors.append(float(spectral_norm_of_map(delta, shape)) / reference_norm)
        total_errors.append(float(spectral_norm_of_map(e, shape)) / (layer * reference_norm))
        f = law.apply(f, e, delta, r)
    return ErrorPrediction(np.array(layer_errors), np.array(total_errors), np.array(spectra))


def fitted_rate(values: np.ndarray, start: int = 0, stop: int | None = None) -> float:
    """Per-layer factor ``exp(slope)`` of a least-squares line through ``log values[start:stop]``."""
    values = np.asarray(values, dtype=float)[start:stop]
    layers = np.arange(values.size)
    slope = np.polyfit(layers, np.log(values), 1)[0]
    return float(np.exp(slope))


@dataclass(frozen=True)
class LayerStability:
    """Layer-to-layer stability figures of one design on a nominal kernel and grid."""

    name: str
    rho_nominal: float                     # max_k ρ(A(H0))
    worst_bin: tuple[int, int]             # half-spectrum index of that max
    rho_worst_case: dict                   # {r_int (nm/µm): max_k max_disc ρ}
    stability_radius: float                # nm/µm
    dc_rate: float                         # ρ(A) at DC (the flat-film reference lives there)
    total_error_offset: float              # |E*(0)| / |R(0)|: steady total error in layers of increment
    dc_gain: float

    @property
    def layers_per_decade(self) -> float:
        """Layers for the slowest mode to shrink tenfold, ``-1/log10 ρ`` (inf if ``ρ ≥ 1``)."""
        return float(-1.0 / np.log10(self.rho_nominal)) if self.rho_nominal < 1 else float("inf")

    def as_dict(self) -> dict:
        return {"name": self.name, "rho_nominal": self.rho_nominal, "worst_bin": list(self.worst_bin),
                "rho_worst_case": {f"{k:g}": v for k, v in self.rho_worst_case.items()},
                "stability_radius_nm_per_um": self.stability_radius,
                "stability_radius_relative": self.stability_radius / self.dc_gain,
                "dc_rate": self.dc_rate, "layers_per_decade": self.layers_per_decade,
                "total_error_offset_layers": self.total_error_offset}


def analyse_design(design: ControllerDesign, kernel: np.ndarray, shape: tuple[int, int],
                   radii: tuple[float, ...] = (), points: int = DEFAULT_CIRCLE_POINTS,
                   name: str | None = None) -> LayerStability:
    """:class:`LayerStability` of ``design`` built as the controller builds it on ``kernel`` (nm/µm)."""
    h0 = kernel_transfer(kernel, shape)
    law = design.build_law(h0)
    rho = spectral_radius_map(law, h0)
    worst = np.unravel_index(int(np.argmax(rho)), rho.shape)
    reference = np.zeros_like(h0)
    reference.ravel()[0] = 1.0
    _, e_star = steady_state(law, h0, reference)
    return LayerStability(
        name or design.label or design.algorithm, float(rho.max()), (int(worst[0]), int(worst[1])),
        {float(r): float(worst_case_spectral_radius_map(law, h0, r, points).max()) for r in radii},
        stability_radius(law, h0, points), float(rho.ravel()[0]), float(np.abs(e_star.ravel()[0])),
        float(np.real(h0.ravel()[0])))


def full_spectrum_image(half: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Full ``M x N`` map (``fftshift``-ed, DC in the centre) of a real-valued Hermitian half-spectrum quantity."""
    rows, cols = shape
    full = np.empty(shape)
    full[:, :half.shape[1]] = half
    k = np.arange(half.shape[1], cols)
    full[:, k] = half[(-np.arange(rows)) % rows][:, cols - k]
    return np.fft.fftshift(full)


def plot_spectral_radius_maps(maps: dict[str, np.ndarray], shape: tuple[int, int], path: str | Path,
                              title: str = "") -> Path:
    """One panel per design: ``ρ(A(u, v))`` over the full spectrum (DC in the centre)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    count = len(maps)
    columns = min(3, count)
    rows = int(np.ceil(count / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.6 * rows), constrained_layout=True,
                             squeeze=False)
    for ax, (name, rho) in zip(axes.ravel(), maps.items()):
        image = ax.imshow(full_spectrum_image(rho, shape), origin="lower", cmap="viridis",
                          extent=(-0.5, 0.5, -0.5, 0.5))
        ax.set_title(f"{name}: max ρ = {rho.max():.4f}", fontsize=9)
        ax.set_xlabel("v (cycles/px)")
        ax.set_ylabel("u (cycles/px)")
        fig.colorbar(image, ax=ax, shrink=0.85)
    for ax in axes.ravel()[count:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["closed_loop_matrices", "eigenvalues", "spectral_radius_map", "worst_case_spectral_radius_map",
           "stability_radius", "steady_state", "predict_errors", "ErrorPrediction", "fitted_rate",
           "LayerStability", "analyse_design", "full_spectrum_image", "plot_spectral_radius_maps"]
