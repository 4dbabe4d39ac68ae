"""Seed B's run-to-run experiment (Sec. VII-C, Fig. 4b) on the emulated printer.

Every iteration prints one layer on a fresh substrate
(``PrinterConfig(run_to_run=True)``), every droplet's kernel drawn uniformly
within the interval bounds ``h0 ± aσ``, independently over space and iteration
(``noise_mode="interval"``, ``interval_halfwidth = aσ``), and the controller
runs first-order NO-SILC on the iteration's error with the pulse widths
saturated to the printer limits (seed B eq. 8, Prop. 2).

So that the printed kernel really lies within the bounds, the experiment
turns off the model errors that would leave them: the repetitive gain error
(``repetitive_error = 0``) and the topography-dependent spreading
(``spreading_per_nm = 0``). The substrate roughness and the AFM scan noise stay:
they are the iteration-invariant and iteration-varying disturbances ``d`` of
seed B eq. (6). Designs are built exactly as the simulator builds them
(:meth:`~silc_ros.presets.ControllerDesign.build_law`), so the weights act on
the cost-normalised plant.

For each design the table gives the RMC figures of :mod:`silc_ros.rmc` (at
the bound levels asked for), the mean-square gain ``G`` of the i.i.d. interval
noise (:func:`~silc_ros.rmc.iid_interval_mean_square_gain`, evaluated at the
run's half-width), and over the seeds the final, peak (after the first
iteration) and late-slope figures of the normalised error norm
``‖e_j‖/‖Δg_d‖`` (:mod:`silc_ros.metrics` ``layer_error``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .layer_stability import fitted_rate
from .plant import PrinterConfig
from .presets import no_silc_design
from .rmc import (DEFAULT_TAP_SIGMA_NM_PER_UM, SIGMA_LEVELS, IntervalKernel, design_rmc,
                  iid_interval_mean_square_gain)
from .simulator import simulate

#: Seed B Fig. 4b style design set for the default kernel and σ (q = 1): (label, s, r). At 1σ
#: (r_int = 25 nm/µm) two are well inside the RMC region, three just inside (r_max 26-53 nm/µm),
#: three just outside (r_max 16-19 nm/µm) and the last is seed B's far-outside design (r_max 2.2).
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


def run_to_run_config(halfwidth_nm_per_um: float, seed: int = 0, base: PrinterConfig | None = None
                      ) -> PrinterConfig:
    """Printer of the experiment: run-to-run, interval kernels ``h0 ± halfwidth``, no out-of-bound model error."""
    base = base or PrinterConfig()
    return base.with_(run_to_run=True, noise_mode="interval", interval_halfwidth=float(halfwidth_nm_per_um),
                      repetitive_error=0.0, spreading_per_nm=0.0, seed=int(seed))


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
    errors: np.ndarray             # (seeds, iterations) normalised error norms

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

    def as_dict(self) -> dict:
        mean, std = self.final_error
        return {"label": self.label, "q": self.q, "s": self.s, "r": self.r, "r_max_nm_per_um": self.r_max,
                "bccb_radius_nm_per_um": self.bccb_radius,
                "rmc": {f"{k:g}sigma": v for k, v in self.verdicts.items()},
                "mean_square_gain": self.mean_square_gain, "final_error_mean": mean, "final_error_std": std,
                "peak_error": self.peak_error, "late_growth_factor": self.growth,
                "errors": self.errors.tolist()}


@dataclass
class RunToRunResult:
    """The whole experiment."""

    sigma: float
    level: float
    iterations: int
    seeds: tuple[int, ...]
    rows: list[RunToRunRow] = field(default_factory=list)

    @property
    def halfwidth(self) -> float:
        return self.level * self.sigma

    def as_dict(self) -> dict:
        return {"sigma_nm_per_um": self.sigma, "level": self.level, "halfwidth_nm_per_um": self.halfwidth,
                "iterations": self.iterations, "seeds": list(self.seeds), "designs": [r.as_dict() for r in self.rows]}


def run_experiment(designs: tuple[tuple[str, float, float], ...] = DEFAULT_DESIGNS, q: float = 1.0,
                   sigma: float = DEFAULT_TAP_SIGMA_NM_PER_UM, level: float = 1.0, iterations: int = 30,
                   seeds: tuple[int, ...] = (0, 1, 2), verdict_levels: tuple[float, ...] = SIGMA_LEVELS,
                   base: PrinterConfig | None = None) -> RunToRunResult:
    """Run every ``(label, s, r)`` NO-SILC design for ``iterations`` iterations on each seed.

    The printed kernels are drawn within ``h0 ± level·σ``; the RMC verdicts are
    reported for every level in ``verdict_levels``.
    """
    base = base or PrinterConfig()
    shape = base.shape
    kernel = np.asarray(base.kernel, dtype=float)
    result = RunToRunResult(float(sigma), float(level), int(iterations), tuple(int(s) for s in seeds))
    for label, s, r in designs:
        design = no_silc_design(q, s, r)
        analyses = {a: design_rmc(design, IntervalKernel.from_sigma(kernel, sigma, a), shape) for a in verdict_levels}
        first = next(iter(analyses.values()))
        gain = iid_interval_mean_square_gain(first.closed_loop, first.error_filter, shape, level * sigma,
                                             kernel.size)
        errors = []
        for seed in seeds:
            run = simulate(design, run_to_run_config(level * sigma, seed, base), layers=iterations)
            errors.append(run.series("layer_error"))
        result.rows.append(RunToRunRow(label, float(s), float(r), float(q), first.r_max, first.bccb_radius,
                                       {a: an.rmc for a, an in analyses.items()}, gain, np.array(errors)))
    return result


def format_table(result: RunToRunResult) -> str:
    """Markdown table of the experiment."""
    levels = list(result.rows[0].verdicts) if result.rows else []
    head = ("| design | q | s | r | r_max (nm/µm) | " + " | ".join(f"RMC {a:g}σ" for a in levels)
            + " | G | final ‖e‖/‖Δg_d‖ | peak | late growth /it |")
    lines = [head, "|" + "---|" * (9 + len(levels))]
    for row in result.rows:
        mean, std = row.final_error
        verdicts = " | ".join("yes" if row.verdicts[a] else "no" for a in levels)
        lines.append(f"| {row.label} | {row.q:g} | {row.s:g} | {row.r:g} | {row.r_max:.3g} | {verdicts} | "
                     f"{row.mean_square_gain:.3g} | {mean:.4f} ± {std:.4f} | {row.peak_error:.4f} | "
                     f"{row.growth:.4f} |")
    return "\n".join(lines)


def plot_run_to_run(result: RunToRunResult, path: str | Path, title: str = "") -> Path:
    """Seed B Fig. 4b: normalised error norm vs iteration, one line per design (seed mean, band = min..max)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 5.5), constrained_layout=True)
    iterations = np.arange(1, result.iterations + 1)
    for row in result.rows:
        verdict = "RMC" if row.verdicts.get(result.level, next(iter(row.verdicts.values()))) else "not RMC"
        line, = ax.plot(iterations, row.errors.mean(axis=0), marker=".",
                        label=f"{row.label} ({verdict} at {result.level:g}σ)")
        ax.fill_between(iterations, row.errors.min(axis=0), row.errors.max(axis=0), color=line.get_color(),
                        alpha=0.15)
    ax.set_yscale("log")
    ax.set_xlabel("iteration j (one layer on a fresh substrate)")
    ax.set_ylabel("normalised error norm ‖e_j‖ / ‖Δg_d‖")
    ax.set_title(title or f"Run-to-run NO-SILC, kernels within h0 ± {result.level:g}σ "
                          f"(σ = {result.sigma:g} nm/µm), {len(result.seeds)} seeds", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["DEFAULT_DESIGNS", "run_to_run_config", "run_experiment", "RunToRunResult", "RunToRunRow",
           "format_table", "plot_run_to_run", "late_growth_factor"]
