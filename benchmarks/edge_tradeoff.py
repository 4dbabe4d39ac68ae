"""Edge patterns: what inputs can achieve at all, against where the closed-loop laws end.

On a pad with a zero margin, total error (over the whole grid) and film roughness
(std of the error over the film) pull the pad edge in opposite directions: a
full edge spills material into the margin. This script asks whether the clipped
``silc_mpc`` law sits on the best trade-off that *any* input sequence reaches,
and where the constrained laws (cost (8), and cost (8) with the roughness weight
``λ_ρ`` of eq. R1) sit.

Open-loop reference points (constructive: each is printed and measured):

    F(λ) = argmin_{0 <= F <= L f_max}  ‖g_d(L) − g_0 − H F‖² + λ ‖C_film (g_d(L) − g_0 − H F)‖²      (S1)

``F`` is the total input of all ``L`` layers, ``g_0`` the substrate, ``C_film``
the film-mean-removing projector (so the second term is ``n_film`` × squared
film roughness); solved by ``scipy.optimize.lsq_linear`` (trf, stacked
operator). ``F/L`` is then printed every layer, open loop, and the final scan
is measured with :func:`silc_ros.model.patterns.pattern_errors`: a point that is
achievable by construction, whether or not (S1) converged.

- **exact LTI plant** (no spreading, noise or repetitive error): ``H = H0``, and
  the printed result equals (S1)'s prediction up to the scan noise. Every
  law's final layer is one such ``F``, so this is the trade-off front.
- **default printer** (LPV spreading, layer noise, 10 % repetitive error):
  ``H`` = the per-droplet kernels frozen at the clipped law's final scan
  (plus the repetitive error). The printed result shows how far a frozen
  model is from the real plant. Then ``--refine K`` Gauss–Newton passes on the
  printer itself (S2): print ``F_k/L``, freeze the kernels at the printed
  topography ``g_k`` and solve (S1) for the affine model
  ``g ≈ g_k + H_k (F − F_k)`` (target ``g_d − g_k + H_k F_k``). This is
  learning over whole builds (build to build, same seed), not a law of one
  build; the refined input is then printed on the other seeds too.

Closed loop on the same plant: (a) ``silc_mpc`` clipped, (b) constrained, and
constrained with ``λ_ρ`` (test 4 weights, 25 layers, seed 0).

Run: ``.venv/bin/python benchmarks/edge_tradeoff.py [--pattern pad] [--seed 0]``  (about 5 min)
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import scipy.optimize
import scipy.sparse.linalg

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from silc_ros.laws.constrained_mpc import ClippedDesign, constrained_design  # noqa: E402
from silc_ros.laws.presets import preset  # noqa: E402
from silc_ros.loop.simulator import simulate  # noqa: E402
from silc_ros.model.kernels import SpectralGrid, kernel_offsets, kernel_transfer  # noqa: E402
from silc_ros.model.patterns import pattern_errors, pattern_reference  # noqa: E402
from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402

LTI = {"spreading_per_nm": 0.0, "noise_variance": 0.0, "repetitive_error": 0.0}


def lti_operator(config: PrinterConfig):
    """``H0 x`` and ``H0ᵀ x`` on the periodic grid (by FFT)."""
    grid = SpectralGrid(config.shape)
    transfer = kernel_transfer(config.kernel, config.shape)
    return (lambda x: grid.inverse(transfer * grid.forward(x)),
            lambda x: grid.inverse(np.conj(transfer) * grid.forward(x)))


def frozen_operator(config: PrinterConfig, topography_nm: np.ndarray):
    """The printer's per-droplet kernels at ``topography_nm`` (plus the repetitive error), frozen: ``H x``, ``Hᵀ x``."""
    printer = EjetPrinter(config)
    taps = np.asarray(config.kernel, dtype=float).ravel()
    kernels = printer.lpv_kernels(topography_nm) + config.repetitive_error * taps[:, None, None]
    offsets = kernel_offsets(config.kernel)

    def forward(x):
        return sum(np.roll(k * x, (a, b), axis=(0, 1)) for (a, b), k in zip(offsets, kernels))

    def adjoint(x):
        return sum(k * np.roll(x, (-a, -b), axis=(0, 1)) for (a, b), k in zip(offsets, kernels))
    return forward, adjoint


def static_input(forward, adjoint, target_nm, film, roughness_weight, upper_um, max_iter):
    """(S1) by ``scipy.optimize.lsq_linear``: the total input map F (µm) and the solver's status line."""
    shape, n = target_nm.shape, target_nm.size
    mask = film.ravel()
    scale = np.sqrt(roughness_weight)

    def centre(v):
        out = np.zeros_like(v)
        out[mask] = v[mask] - v[mask].mean()
        return out

    def matvec(f):
        h = forward(np.reshape(f, shape)).ravel()
        return np.concatenate([h, scale * centre(h)])

    def rmatvec(r):
        return adjoint(np.reshape(r[:n] + scale * centre(r[n:]), shape)).ravel()

    operator = scipy.sparse.linalg.LinearOperator((2 * n, n), matvec=matvec, rmatvec=rmatvec)
    rhs = np.concatenate([target_nm.ravel(), scale * centre(target_nm.ravel())])
    result = scipy.optimize.lsq_linear(operator, rhs, bounds=(0.0, upper_um), method="trf", lsmr_tol="auto",
                                       max_iter=max_iter)
    return np.reshape(result.x, shape), f"{result.nit} it, status {result.status}"


def print_open_loop(config: PrinterConfig, total_input_um: np.ndarray, layers: int, reference):
    """Print ``F / L`` every layer on the printer and measure the final scan."""
    printer = EjetPrinter(config)
    f_min, f_max = config.calibration.input_limits_um
    pulse = config.calibration.pulse_width_us(np.clip(total_input_um / layers, max(f_min, 0.0), f_max))
    for _ in range(layers):
        printer.print_layer(pulse)
    return pattern_errors(reference, layers, printer.scan())


def closed_loop(config, reference, layers, roughness_weights):
    """Final-layer figures of the laws (a), (b) and (b) with each roughness weight; and (a)'s final scan."""
    weights = preset("test4").weights
    laws = {"(a) silc_mpc clipped": ClippedDesign(weights=weights, label="clipped",
                                                  input_limits_um=config.calibration.input_limits_um),
            "(b) constrained": constrained_design(weights, config.calibration)}
    for rho in roughness_weights:
        laws[f"(e) constrained rho={rho:g}"] = constrained_design(weights, config.calibration, roughness_weight=rho,
                                                                  reference=reference)
    out, clipped_scan = {}, None
    for label, design in laws.items():
        result = simulate(design, config, layers, reference=reference, keep_maps=True)
        out[label] = pattern_errors(reference, layers, result.scans_nm[-1])
        if clipped_scan is None:
            clipped_scan = np.asarray(result.scans_nm[-1], dtype=float)
    return out, clipped_scan


def refine_on_printer(config, reference, layers, total_input_um, roughness_weight, passes, upper_um, max_iter):
    """(S2): ``passes`` Gauss–Newton refinements of ``F`` on the printer; the figures after each pass."""
    film = np.asarray(reference.film_mask, dtype=bool)
    target = reference.total_nm(layers)
    history = []
    for _ in range(passes):
        printer = EjetPrinter(config)
        pulse = config.calibration.pulse_width_us(np.clip(total_input_um / layers, 0.0,
                                                          config.calibration.input_limits_um[1]))
        for _ in range(layers):
            printer.print_layer(pulse)
        topography = printer.topography_nm.copy()
        forward, adjoint = frozen_operator(config, topography)
        total_input_um, _ = static_input(forward, adjoint, target - topography + forward(total_input_um), film,
                                         roughness_weight, upper_um, max_iter)
        history.append(print_open_loop(config, total_input_um, layers, reference))
    return total_input_um, history


def dominates(point, other):
    """Lower on both total error and roughness."""
    return point["total_error"] < other["total_error"] and point["roughness_nm"] < other["roughness_nm"]


def report(title, closed, open_loop):
    clipped = closed["(a) silc_mpc clipped"]
    print(f"\n## {title}\n")
    print("| point | total error | film roughness (nm) | outside RMS (nm) | lower than (a) on both | note |")
    print("|---|---|---|---|---|---|")
    for label, m in list(closed.items()) + list(open_loop.items()):
        note = m.get("note", "closed loop")
        both = "-" if label.startswith("(a)") else ("yes" if dominates(m, clipped) else "no")
        print(f"| {label} | {m['total_error']:.4f} | {m['roughness_nm']:.1f} | {m['outside_rms_nm']:.0f} "
              f"| {both} | {note} |")
    front = [m for m in open_loop.values()]
    better = [m for m in front if m["total_error"] <= clipped["total_error"]]
    if better:
        best = min(better, key=lambda m: m["roughness_nm"])
        print(f"\nratio: the smoothest open-loop point at no more total error than (a) has "
              f"{best['roughness_nm'] / clipped['roughness_nm']:.2f}x its roughness "
              f"({best['roughness_nm']:.1f} vs {clipped['roughness_nm']:.1f} nm)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pattern", default="pad", help="pad, ring or staircase (default pad)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--static-weights", default="0,0.5,1,1.5,2,3,10,30",
                        help="λ of (S1) for the open-loop points")
    parser.add_argument("--roughness-weights", default="1,3,10", help="λ_ρ of the closed-loop constrained laws")
    parser.add_argument("--max-iter", type=int, default=400, help="lsq_linear iterations per (S1) solve")
    parser.add_argument("--refine", type=int, default=3, help="(S2) passes on the default printer (0 = none)")
    parser.add_argument("--refine-weight", type=float, default=30.0, help="λ of the (S2) refinement")
    parser.add_argument("--check-seeds", default="1,2,3,4", help="seeds on which the refined input is printed too")
    args = parser.parse_args(argv)
    static_weights = [float(v) for v in args.static_weights.split(",") if v]
    roughness_weights = [float(v) for v in args.roughness_weights.split(",") if v]
    shape = (args.size, args.size)
    reference = pattern_reference(args.pattern, shape)
    film = np.asarray(reference.film_mask, dtype=bool)
    start = time.perf_counter()
    for title, changes in (("exact LTI plant (H = H0)", LTI), ("default printer (LPV, noise, repetitive error)", {})):
        config = PrinterConfig(rows=shape[0], cols=shape[1], seed=args.seed, **changes)
        closed, clipped_scan = closed_loop(config, reference, args.layers, roughness_weights)
        forward, adjoint = lti_operator(config) if changes else frozen_operator(config, clipped_scan)
        target = reference.total_nm(args.layers) - EjetPrinter(config).substrate_nm
        upper = args.layers * config.calibration.input_limits_um[1]
        open_loop = {}
        for lam in static_weights:
            total_input, status = static_input(forward, adjoint, target, film, lam, upper, args.max_iter)
            m = print_open_loop(config, total_input, args.layers, reference)
            predicted = target - forward(total_input)
            m["note"] = (f"open loop F(λ)/L; (S1) predicted {np.linalg.norm(predicted) / np.linalg.norm(target):.4f}"
                         f" / {predicted[film].std():.1f} nm; {status}")
            open_loop[f"open loop, (S1) λ={lam:g}"] = m
        refined_input = None
        if not changes and args.refine > 0:
            start_input = static_input(forward, adjoint, target, film, args.refine_weight, upper, args.max_iter)[0]
            refined_input, history = refine_on_printer(config, reference, args.layers, start_input,
                                                       args.refine_weight, args.refine, upper, args.max_iter)
            for k, m in enumerate(history, start=1):
                m["note"] = f"open loop, (S2) pass {k} of build-to-build refinement on this printer and seed"
                open_loop[f"refined (S2) λ={args.refine_weight:g}, pass {k}"] = m
        report(f"{title}, {args.pattern}, seed {args.seed}, layer {args.layers}", closed, open_loop)
        if refined_input is not None:
            print(f"\nthe (S2) input refined on seed {args.seed}, printed open loop on other seeds "
                  "(total error / roughness nm), against the clipped law there:\n")
            print("| seed | refined input | (a) silc_mpc clipped | lower on both |")
            print("|---|---|---|---|")
            for seed in [int(v) for v in args.check_seeds.split(",") if v]:
                other = config.with_(seed=seed)
                m = print_open_loop(other, refined_input, args.layers, reference)
                clipped = closed_loop(other, reference, args.layers, [])[0]["(a) silc_mpc clipped"]
                print(f"| {seed} | {m['total_error']:.4f} / {m['roughness_nm']:.1f} | {clipped['total_error']:.4f} / "
                      f"{clipped['roughness_nm']:.1f} | {'yes' if dominates(m, clipped) else 'no'} |")
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
