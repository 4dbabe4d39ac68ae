"""Altın et al.'s run-to-run experiment (Sec. VII-C, Fig. 4b) on the emulated printer.

Every iteration prints one layer on a fresh substrate
(``PrinterConfig(run_to_run=True)``), every droplet's kernel drawn uniformly
within the interval bounds ``h0 ± aσ``, independently over space and iteration
(``noise_mode="interval"``, ``interval_halfwidth = aσ``), and the controller
runs first-order NO-SILC on the iteration's error with the pulse widths
saturated to the printer limits (Altın et al. eq. 8, Prop. 2).

So that the printed kernel really lies within the bounds, the experiment
turns off the model errors that would leave them: the repetitive gain error
(``repetitive_error = 0``) and the topography-dependent spreading
(``spreading_per_nm = 0``). The substrate roughness and the AFM scan noise stay:
they are the iteration-invariant and iteration-varying disturbances ``d`` of
Altın et al. eq. (6). Designs are built exactly as the simulator builds them
(:meth:`~silc_ros.laws.presets.ControllerDesign.build_law`), so the weights act on
the cost-normalised plant.

For each design the table gives the RMC figures of :mod:`silc_ros.analysis.rmc` (at
the bound levels asked for), the mean-square gain ``G`` of the i.i.d. interval
noise (:func:`~silc_ros.analysis.rmc.iid_interval_mean_square_gain`, evaluated at the
run's half-width), and over the seeds the final, peak (after the first
iteration) and late-slope figures of the normalised error norm
``‖e_j‖/‖Δg_d‖`` (:mod:`silc_ros.model.metrics` ``layer_error``).

Two plants (``plant=``):

- ``"iid"``: every droplet's taps i.i.d. uniform in ``h0 ± aσ`` at every
  iteration. The plant error is zero-mean and white; it acts as multiplicative
  noise with mean-square gain ``G`` and no design of the map grows on it.
- ``"vertex"``: a persistent (iteration-invariant, BCCB) error plus i.i.d.
  variation, ``h = h_v + U(±bσ)`` with ``h_v`` the worst vertex of
  ``h0 ± (a - b)σ`` (:func:`silc_ros.analysis.worst_vertex.worst_vertex`) for a target
  design (Altın et al.'s far design by default), so every printed kernel stays in
  ``h0 ± aσ``. One printer, the same ``h_v``, for every design. On it the
  unsaturated loop's error grows iff ``ρ(T_v) = max_k |T_o - L_e ΔH_v| > 1``
  (eq. V1), by ``ρ(T_v)`` per iteration; the table gives ``ρ(T_v)`` beside the
  measured growth. This is the plant Altın et al.'s Theorem 1 guards against: a real
  printer's kernel differs from the identified ``h0`` in a repeatable way.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.fft

from ..laws.presets import no_silc_design
from ..loop.simulator import SimulationResult, simulate
from ..model.plant import PrinterConfig
from ..model.references import DEFAULT_INCREMENT_NM
from .layer_stability import fitted_rate
from .rmc import DEFAULT_TAP_SIGMA_NM_PER_UM, SIGMA_LEVELS, IntervalKernel, design_rmc, iid_interval_mean_square_gain
from .worst_vertex import WorstVertex, iteration_map_moduli, worst_vertex

#: Altın et al. Fig. 4b style design set for the default kernel and σ (q = 1): (label, s, r). At 1σ
#: (r_int = 25 nm/µm) two are well inside the RMC region, three just inside (r_max 26-53 nm/µm),
#: three just outside (r_max 16-19 nm/µm) and the last is Altın et al.'s far-outside design (r_max 2.2).
DEFAULT_DESIGNS: tuple[tuple[str, float, float], ...] = (
    ("inside s=1e-1 r=1e-1", 1e-1, 1e-1),
    ("inside s=1e-2 r=1e-3", 1e-2, 1e-3),
    ("near-in s=3e-3 r=1e-2", 3e-3, 1e-2),
    ("near-in s=1e-3 r=1e-3", 1e-3, 1e-3),
    ("near-in s=5e-4 r=1e-3", 5e-4, 1e-3),
    ("near-out s=1e-3 r=1e-2", 1e-3, 1e-2),
    ("near-out s=2e-3 r=1e-1", 2e-3, 1e-1),
    ("near-out s=3e-4 r=1e-3", 3e-4, 1e-3),
    ("far s=1e-4 r=1e-2", 1e-4, 1e-2),
)

#: Altın et al.'s far-outside design ``(s, r)`` (q = 1), Sec. VII-C.
FAR_DESIGN = (1e-4, 1e-2)

#: The Fig. 4b set for the persistent-vertex plant, framed on the 3σ bounds (r_int = 75 nm/µm), as
#: Altın et al.'s: three designs inside the RMC region (r_max 741, 191, 95 nm/µm), six logarithmically near
#: its boundary (r_max 82, 73, 53, 41, 37, 34) and the far-outside design (r_max 2.2).
VERTEX_DESIGNS: tuple[tuple[str, float, float], ...] = (
    ("inside s=1e-1 r=1e-1", 1e-1, 1e-1),
    ("inside s=1e-2 r=1e-3", 1e-2, 1e-3),
    ("inside s=3e-3 r=1e-3", 3e-3, 1e-3),
    ("near s=5e-3 r=1e-2", 5e-3, 1e-2),
    ("near s=2e-3 r=1e-3", 2e-3, 1e-3),
    ("near s=3e-3 r=1e-2", 3e-3, 1e-2),
    ("near s=5e-3 r=1e-1", 5e-3, 1e-1),
    ("near s=2e-3 r=1e-2", 2e-3, 1e-2),
    ("near s=3e-3 r=3e-2", 3e-3, 3e-2),
    ("far s=1e-4 r=1e-2", *FAR_DESIGN),
)

PLANTS = ("iid", "vertex")


def run_to_run_config(halfwidth_nm_per_um: float, seed: int = 0, base: PrinterConfig | None = None,
                      kernel_offset: np.ndarray | None = None) -> PrinterConfig:
    """Printer of the experiment: run-to-run, kernels ``h0 + kernel_offset ± halfwidth``, no other model error."""
    base = base or PrinterConfig()
    return base.with_(run_to_run=True, noise_mode="interval", interval_halfwidth=float(halfwidth_nm_per_um),
                      repetitive_error=0.0, spreading_per_nm=0.0, kernel_offset=kernel_offset, seed=int(seed))


def persistent_vertex(kernel: np.ndarray, shape: tuple[int, int], sigma: float, level: float, q: float = 1.0,
                      target: tuple[float, float] = FAR_DESIGN) -> WorstVertex:
    """The worst vertex of ``h0 ± level·σ`` for the NO-SILC design ``(q, *target)`` (eq. V1-V2)."""
    interval = IntervalKernel.from_sigma(kernel, sigma, level)
    analysis = design_rmc(no_silc_design(q, *target), interval, shape)
    return worst_vertex(analysis.closed_loop, analysis.error_filter, interval, shape)


def mode_amplitudes(result: SimulationResult, reference_increment_nm: float, bin_index: tuple[int, int]) -> np.ndarray:
    """``|E_j(k)|`` per iteration at one half-spectrum bin, from the kept scans of a run-to-run simulation.

    ``e_j = Δg_d - (s_j - s_0)`` is the layer error the controller sees (every
    iteration starts from the same substrate scan ``s_0``, Altın et al. eq. 6).
    """
    scans = np.asarray(result.scans_nm, dtype=float)
    errors = reference_increment_nm - (scans - result.initial_scan_nm)
    return np.abs(scipy.fft.rfft2(errors, axes=(-2, -1))[(slice(None),) + tuple(bin_index)])


def turning_iteration(errors: np.ndarray) -> int:
    """Iteration (1-based) of the smallest error norm: after it the error only grows or dithers."""
    return int(np.argmin(np.asarray(errors, dtype=float))) + 1


def late_growth_factor(errors: np.ndarray) -> float:
    """Per-iteration factor ``exp(slope)`` of log error over the second half of the run (> 1: growing)."""
    errors = np.asarray(errors, dtype=float)
    if errors.size - errors.size // 2 < 2:
        return float("nan")
    return fitted_rate(errors, errors.size // 2)


@dataclass
class RunToRunRow:
    """One design of the experiment: RMC figures and error statistics over seeds."""

    label: str
    s: float
    r: float
    q: float
    r_max: float
    bccb_radius: float
    verdicts: dict                 # {level a: Theorem 1 verdict at h0 ± aσ}
    mean_square_gain: float
    persistent_radius: float       # ρ(T) on the persistent part of the plant (eq. V1; ‖T_o‖∞ for "iid")
    worst_bin: tuple[int, int]     # half-spectrum bin where |T| is largest
    errors: np.ndarray             # (seeds, iterations) normalised error norms
    mode_errors: np.ndarray        # (seeds, iterations) |E_j| at worst_bin

    @property
    def final_error(self) -> tuple[float, float]:
        """Mean and std over seeds of the last iteration's error norm."""
        last = self.errors[:, -1]
        return float(last.mean()), float(last.std())

    @property
    def peak_error(self) -> float:
        """Largest error norm after the first iteration, over all seeds."""
        return float(self.errors[:, 1:].max()) if self.errors.shape[1] > 1 else float(self.errors.max())

    @property
    def growth(self) -> float:
        """Median over seeds of :func:`late_growth_factor`."""
        return float(np.median([late_growth_factor(e) for e in self.errors]))

    @property
    def dither(self) -> float:
        """Median over seeds of std/mean of the error norm over the second half (iteration-to-iteration dither)."""
        late = self.errors[:, self.errors.shape[1] // 2:]
        return float(np.median(late.std(axis=1) / late.mean(axis=1)))

    @property
    def mode_growth(self) -> float:
        """Median over seeds of the fitted per-iteration factor of ``|E_j(worst_bin)|`` (second half)."""
        return float(np.median([late_growth_factor(e) for e in self.mode_errors]))

    @property
    def turning_iteration(self) -> int:
        """:func:`turning_iteration` of the seed-mean error norm."""
        return turning_iteration(self.errors.mean(axis=0))

    def as_dict(self) -> dict:
        mean, std = self.final_error
        return {"label": self.label, "q": self.q, "s": self.s, "r": self.r, "r_max_nm_per_um": self.r_max,
                "bccb_radius_nm_per_um": self.bccb_radius,
                "rmc": {f"{k:g}sigma": v for k, v in self.verdicts.items()},
                "mean_square_gain": self.mean_square_gain, "persistent_spectral_radius": self.persistent_radius,
                "final_error_mean": mean, "final_error_std": std, "peak_error": self.peak_error,
                "late_growth_factor": self.growth, "turning_iteration": self.turning_iteration,
                "late_dither": self.dither,
                "worst_bin": list(self.worst_bin), "worst_mode_growth_factor": self.mode_growth,
                "errors": self.errors.tolist()}


@dataclass
class RunToRunResult:
    """The whole experiment."""

    sigma: float
    level: float
    iterations: int
    seeds: tuple[int, ...]
    plant: str = "iid"
    iid_level: float = 0.0         # the i.i.d. part's half width, in σ (= level for "iid")
    vertex: WorstVertex | None = None
    rows: list[RunToRunRow] = field(default_factory=list)

    @property
    def halfwidth(self) -> float:
        """Half width of the bounds every printed kernel stays in, nm/µm."""
        return self.level * self.sigma

    def as_dict(self) -> dict:
        return {"sigma_nm_per_um": self.sigma, "level": self.level, "halfwidth_nm_per_um": self.halfwidth,
                "plant": self.plant, "iid_level": self.iid_level,
                "vertex": None if self.vertex is None else self.vertex.as_dict(),
                "iterations": self.iterations, "seeds": list(self.seeds), "designs": [r.as_dict() for r in self.rows]}


def run_experiment(designs: tuple[tuple[str, float, float], ...] | None = None, q: float = 1.0,
                   sigma: float = DEFAULT_TAP_SIGMA_NM_PER_UM, level: float = 1.0, iterations: int = 30,
                   seeds: tuple[int, ...] = (0, 1, 2), verdict_levels: tuple[float, ...] = SIGMA_LEVELS,
                   base: PrinterConfig | None = None, plant: str = "iid", iid_level: float = 0.5,
                   target: tuple[float, float] = FAR_DESIGN) -> RunToRunResult:
    """Run every ``(label, s, r)`` NO-SILC design for ``iterations`` iterations on each seed.

    Every printed kernel lies within ``h0 ± level·σ``. ``plant="iid"``: all of
    it i.i.d. per droplet and iteration (``designs`` default
    :data:`DEFAULT_DESIGNS`); ``plant="vertex"``: the worst vertex of
    ``h0 ± (level - iid_level)σ`` for ``target`` plus i.i.d. ``± iid_level·σ``
    (default :data:`VERTEX_DESIGNS`). The RMC verdicts are reported for every
    level in ``verdict_levels``.
    """
    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {PLANTS}, got {plant!r}")
    base = base or PrinterConfig()
    shape = base.shape
    kernel = np.asarray(base.kernel, dtype=float)
    vertex, offset = None, None
    if plant == "vertex":
        if not 0 <= iid_level <= level:
            raise ValueError(f"iid_level must be in [0, level = {level:g}], got {iid_level:g}")
        vertex = persistent_vertex(kernel, shape, sigma, level - iid_level, q, target)
        offset = vertex.offset
    else:
        iid_level = level
    designs = designs or (VERTEX_DESIGNS if plant == "vertex" else DEFAULT_DESIGNS)
    result = RunToRunResult(float(sigma), float(level), int(iterations), tuple(int(s) for s in seeds),
                            plant, float(iid_level), vertex)
    for label, s, r in designs:
        design = no_silc_design(q, s, r)
        analyses = {a: design_rmc(design, IntervalKernel.from_sigma(kernel, sigma, a), shape) for a in verdict_levels}
        first = next(iter(analyses.values()))
        gain = iid_interval_mean_square_gain(first.closed_loop, first.error_filter, shape, iid_level * sigma,
                                             kernel.size)
        moduli = iteration_map_moduli(first.closed_loop, first.error_filter,
                                      np.zeros_like(kernel) if offset is None else offset, shape)
        worst_bin = tuple(int(i) for i in np.unravel_index(int(np.argmax(moduli)), moduli.shape))
        errors, modes = [], []
        for seed in seeds:
            run = simulate(design, run_to_run_config(iid_level * sigma, seed, base, offset), layers=iterations,
                           keep_maps=True)
            errors.append(run.series("layer_error"))
            modes.append(mode_amplitudes(run, DEFAULT_INCREMENT_NM, worst_bin))
        result.rows.append(RunToRunRow(label, float(s), float(r), float(q), first.r_max, first.bccb_radius,
                                       {a: an.rmc for a, an in analyses.items()}, gain, float(moduli.max()),
                                       worst_bin, np.array(errors), np.array(modes)))
    return result


def format_table(result: RunToRunResult) -> str:
    """Markdown table of the experiment."""
    levels = list(result.rows[0].verdicts) if result.rows else []
    head = ("| design | q | s | r | r_max (nm/µm) | " + " | ".join(f"RMC {a:g}σ" for a in levels)
            + " | G | ρ(T) persistent | final ‖e‖/‖Δg_d‖ | peak | smallest at j | late dither "
            "| late growth /it | worst-mode growth /it |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for row in result.rows:
        mean, std = row.final_error
        verdicts = " | ".join("yes" if row.verdicts[a] else "no" for a in levels)
        lines.append(f"| {row.label} | {row.q:g} | {row.s:g} | {row.r:g} | {row.r_max:.3g} | {verdicts} | "
                     f"{row.mean_square_gain:.3g} | {row.persistent_radius:.4f} | {mean:.4f} ± {std:.4f} | "
                     f"{row.peak_error:.4f} | {row.turning_iteration} | {row.dither:.1e} | {row.growth:.4f} | "
                     f"{row.mode_growth:.4f} |")
    return "\n".join(lines)


def plot_run_to_run(result: RunToRunResult, path: str | Path, title: str = "") -> Path:
    """Altın et al. Fig. 4b: normalised error norm vs iteration, one line per design (seed mean, band = min..max)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(11.5, 5.5), constrained_layout=True)
    iterations = np.arange(1, result.iterations + 1)
    for row in result.rows:
        verdict = "RMC" if row.verdicts.get(result.level, next(iter(row.verdicts.values()))) else "not RMC"
        line, = ax.plot(iterations, row.errors.mean(axis=0), marker=".",
                        label=f"{row.label} ({verdict} at {result.level:g}σ, ρ(T) = {row.persistent_radius:.3f})")
        ax.fill_between(iterations, row.errors.min(axis=0), row.errors.max(axis=0), color=line.get_color(),
                        alpha=0.15)
    ax.set_yscale("log")
    ax.set_xlabel("iteration j (one layer on a fresh substrate)")
    ax.set_ylabel("normalised error norm ‖e_j‖ / ‖Δg_d‖")
    plant = ("i.i.d." if result.plant == "iid" else
             f"worst vertex of ± {result.level - result.iid_level:g}σ + i.i.d. ± {result.iid_level:g}σ")
    ax.set_title(title or f"Run-to-run NO-SILC, kernels within h0 ± {result.level:g}σ\n({plant}, "
                          f"σ = {result.sigma:g} nm/µm), {len(result.seeds)} seeds", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    # beside the axes, not over them: the curves fill the whole panel (the far design grows in a corner)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["DEFAULT_DESIGNS", "run_to_run_config", "run_experiment", "RunToRunResult", "RunToRunRow",
           "format_table", "plot_run_to_run", "late_growth_factor"]
