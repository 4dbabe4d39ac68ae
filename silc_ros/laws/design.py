"""One place that turns a user's choice of update law into a design.

``silc-sim`` (flags), ``controller_node`` (parameters) and ``silc-cell`` (flags,
passed on as node parameters) all describe the law with the same
:class:`DesignOptions` and build it with :func:`build_design`, so the three
front ends accept the same combinations and refuse the same mistakes with the
same words.

Rules
-----
* A preset (Afkhami et al. Table 1, ``test1`` … ``test6``) or explicit weights
  ``q, s, r`` (all three), not both; with neither, ``test4``.
* ``algorithm`` chooses the law for explicit weights. With a preset it may
  only restate the preset's law, or ask for the constrained variant of a
  SILC-MPC preset (``silc_mpc_constrained`` with the same weights and ``P_N``).
* ``terminal`` (``P_N``): with a preset, replaces the preset's; with explicit
  weights, defaults to 0.
* ``n_mpc``, when given, must equal the horizon of the weights (``len(s)``).
* A keep-out region of the reference bounds the input: inside the constrained
  solve, or by clipping the unconstrained SILC-MPC (:class:`ClippedDesign`).
* ``margin_weight`` / ``error_weight_map`` / ``roughness_weight`` (eq. W1, R1 of
  docs/constrained.md) exist only for ``silc_mpc_constrained``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..model.calibration import PulseCalibration
from ..model.references import Reference
from .constrained_mpc import ALGORITHM as CONSTRAINED
from .constrained_mpc import ClippedDesign, ConstrainedDesign, constrained_design
from .presets import ALGORITHMS, PRESETS, ControllerDesign, preset, preset_key
from .silc_mpc import MpcWeights

DEFAULT_PRESET = "test4"


def _floats(name: str, values) -> tuple[float, ...] | None:
    if values is None:
        return None
    out = tuple(float(v) for v in np.atleast_1d(np.asarray(values, dtype=float)))
    if not out:
        raise ValueError(f"{name} needs at least one value")
    return out


@dataclass(frozen=True, kw_only=True, eq=False)
class DesignOptions:
    """A user's choice of update law (dimensionless weights of Afkhami et al. eq. 8; see the module docstring).

    Attributes
    ----------
    preset : str or int, optional
        ``"test1"`` … ``"test6"`` (or ``1`` … ``6``).
    algorithm : str, optional
        One of :data:`~silc_ros.laws.presets.ALGORITHMS`.
    q, s, r : sequence of float, optional
        ``[q_Δe, q_1, ..., q_N]`` (``no_silc``: ``[q]``), ``[s_1..s_N]``, ``[r_1..r_N]``.
    terminal : float, optional
        Terminal weight ``P_N >= 0``.
    n_mpc : int, optional
        Horizon ``N_mpc`` (a check on the weights).
    margin_weight : float, optional
        Weight in [0, 1] of predicted errors off the film (eq. W1 with the pattern's film).
    error_weight_map : ndarray, optional
        Explicit ``W(x, y) >= 0`` (eq. W1), one value per pixel.
    roughness_weight : float
        ``λ_ρ >= 0`` of eq. (R1).
    """

    preset: str | int | None = None
    algorithm: str | None = None
    q: tuple[float, ...] | None = None
    s: tuple[float, ...] | None = None
    r: tuple[float, ...] | None = None
    terminal: float | None = None
    n_mpc: int | None = None
    margin_weight: float | None = None
    error_weight_map: np.ndarray | None = None
    roughness_weight: float = 0.0

    def __post_init__(self) -> None:
        for name in ("q", "s", "r"):
            object.__setattr__(self, name, _floats(name, getattr(self, name)))
        if self.preset is not None:
            key = preset_key(self.preset)
            if key not in PRESETS:
                raise ValueError(f"unknown preset {self.preset!r}; choose one of {', '.join(PRESETS)} (or 1..6)")
            object.__setattr__(self, "preset", key)
        if self.algorithm is not None and self.algorithm not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {self.algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
        explicit = [v is not None for v in (self.q, self.s, self.r)]
        if any(explicit) and not all(explicit):
            raise ValueError("explicit weights need all of q, s and r")
        if all(explicit) and self.preset is not None:
            raise ValueError(f"give either a preset ({self.preset}) or explicit weights q, s, r, not both")
        if all(explicit) and self.algorithm is None:
            raise ValueError("explicit weights q, s, r need an algorithm")
        if self.terminal is not None and not (np.isfinite(self.terminal) and self.terminal >= 0):
            raise ValueError(f"terminal weight P_N must be >= 0, got {self.terminal!r}")
        if self.n_mpc is not None and self.n_mpc < 1:
            raise ValueError(f"n_mpc must be at least 1, got {self.n_mpc}")
        if self.margin_weight is not None and self.error_weight_map is not None:
            raise ValueError("give a margin weight or an error weight map, not both")
        if self.margin_weight is not None and not 0 <= self.margin_weight <= 1:
            raise ValueError(f"margin weight must be in [0, 1], got {self.margin_weight!r}")
        if not (np.isfinite(self.roughness_weight) and self.roughness_weight >= 0):
            raise ValueError(f"roughness weight must be >= 0, got {self.roughness_weight!r}")

    @property
    def explicit_weights(self) -> bool:
        return self.q is not None

    @property
    def weighted(self) -> bool:
        """Whether a spatial or roughness weight is asked for (constrained law only)."""
        return self.margin_weight is not None or self.error_weight_map is not None or self.roughness_weight > 0


def _base_design(options: DesignOptions) -> ControllerDesign | ConstrainedDesign:
    if options.explicit_weights:
        q = options.q
        if options.algorithm == "no_silc":
            if len(q) != 1:
                raise ValueError(f"no_silc takes one error weight q, got {len(q)}")
            q = (q[0], 0.0)
        terminal = options.terminal or 0.0
        weights = MpcWeights(q=q, s=options.s, r=options.r, terminal=terminal)
        label = f"{options.algorithm} q={list(options.q)} s={list(options.s)} r={list(options.r)}" + \
            (f" P_N={terminal:g}" if terminal else "")
        if options.algorithm == CONSTRAINED:
            return ConstrainedDesign(weights=weights, label=label)
        return ControllerDesign(options.algorithm, weights, label)
    base = preset(options.preset or DEFAULT_PRESET)
    if options.terminal is not None and options.terminal != base.weights.terminal:
        base = replace(base, weights=replace(base.weights, terminal=options.terminal),
                       label=f"{base.label}, P_N={options.terminal:g}")
    if options.algorithm in (None, base.algorithm):
        return base
    if options.algorithm == CONSTRAINED and base.algorithm == "silc_mpc":
        return ConstrainedDesign(weights=base.weights, label=f"{base.label}, constrained")
    raise ValueError(f"algorithm {options.algorithm} differs from preset {options.preset or DEFAULT_PRESET} "
                     f"({base.algorithm}): give weights q, s, r")


def build_design(options: DesignOptions, *, calibration: PulseCalibration | None = None,
                 reference: Reference | None = None) -> ControllerDesign:
    """The controller design of ``options`` for a printer's ``calibration`` and a ``reference``.

    Parameters
    ----------
    options : DesignOptions
        The user's choice.
    calibration : PulseCalibration, optional
        Input bounds ``(f_min, f_max)`` of constrained and clipped laws (default ``PulseCalibration()``).
    reference : Reference, optional
        The desired topography: its keep-out mask bounds the input, its film defines
        margin and roughness weights.

    Raises
    ------
    ValueError
        With one sentence naming the conflicting options.
    """
    calibration = calibration or PulseCalibration()
    design = _base_design(options)
    if options.n_mpc is not None and options.n_mpc != design.weights.horizon:
        raise ValueError(f"n_mpc={options.n_mpc} but the weights have horizon {design.weights.horizon}")
    design = _with_keep_out(design, reference, calibration)
    if options.weighted:
        design = _with_error_weights(design, options, reference, calibration)
    return design


def _with_keep_out(design: ControllerDesign, reference: Reference | None,
                   calibration: PulseCalibration) -> ControllerDesign:
    keep_out = getattr(reference, "keep_out_mask", None)
    if keep_out is None or not np.any(keep_out):
        if isinstance(design, ConstrainedDesign):   # the printer's own limits
            return replace(design, input_limits_um=calibration.input_limits_um)
        return design
    upper = reference.input_upper_bound_um(calibration.input_limits_um[1])
    if design.algorithm == CONSTRAINED:
        return constrained_design(design.weights, calibration, upper_bound_um=upper, label=design.label)
    if design.algorithm == "silc_mpc":
        return ClippedDesign(weights=design.weights, label=design.label + " (clipped)",
                             input_limits_um=calibration.input_limits_um, upper_bound_um=upper)
    raise ValueError("keep-out regions need silc_mpc or silc_mpc_constrained (or presets test4..test6)")


def _with_error_weights(design: ControllerDesign, options: DesignOptions, reference: Reference | None,
                        calibration: PulseCalibration) -> ConstrainedDesign:
    if design.algorithm != CONSTRAINED:
        raise ValueError("margin weight, error weight map and roughness weight need the silc_mpc_constrained law")
    if reference is None:
        raise ValueError("margin and roughness weights need the reference (its film)")
    weight_map = options.error_weight_map
    if weight_map is not None:
        weight_map = np.asarray(weight_map, dtype=float)
        if weight_map.shape != reference.shape:
            raise ValueError(f"error weight map {weight_map.shape} does not match the grid {reference.shape}")
    elif options.margin_weight is not None:
        from ..model.patterns import film_error_weights
        weight_map = film_error_weights(reference, options.margin_weight)
    label = design.label
    if options.margin_weight is not None:
        label += f" margin weight {options.margin_weight:g}"
    elif weight_map is not None:
        label += " weighted"
    if options.roughness_weight:
        label += f" roughness weight {options.roughness_weight:g}"
    film = np.asarray(reference.film_mask, dtype=bool) if options.roughness_weight else None
    if not isinstance(design, ConstrainedDesign):
        design = constrained_design(design.weights, calibration, label=design.label)
    return replace(design, error_weight_map=weight_map if weight_map is not None else design.error_weight_map,
                   roughness_weight=float(options.roughness_weight), film_mask=film, label=label)
