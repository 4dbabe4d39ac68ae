"""Controller designs: the three update laws and the presets of Afkhami et al. Table 1.

Every design is stored as SILC-MPC weights (Afkhami et al. Sec. 4 vectors
``q = [q_Δe, q_1, ..., q_N]``, ``s = [s_1..s_N]``, ``r = [r_1..r_N]`` and ``P_N``):

- ``no_silc``: first-order NO-SILC on the layer error (Altın et al. Sec. VII-B),
  ``q = [q, 0]``, ``s = [s]``, ``r = [r]``;
- ``ho_silc``: HO-SILC (Afkhami et al. eq. 4-7), ``q = [q_Δe, q_1]``;
- ``silc_mpc``: SILC-MPC (Afkhami et al. eq. 8-13), horizon ``N_mpc = len(s)``;
- ``silc_mpc_constrained``: the same cost minimised under the input bounds
  (:class:`silc_ros.laws.constrained_mpc.ConstrainedDesign`, a subclass).

Units of the weights. The costs are posed in micrometres: errors ``e``,
``Δe`` in µm of height (as an AFM heightmap reports them) and inputs ``f`` in
µm (cube root of the droplet volume in fL), so the nominal plant enters as
``H0 / 1000`` (µm per µm; 0.15 at DC with the default kernel). With these
units the weights of Table 1 (‖q‖ = 1, ‖s‖ = 0.03, ‖r‖ = 0.01) balance
tracking against input effort the way Afkhami et al. describes; in nm the error
weights would be 10⁶ times larger and every law would be an unregularised
plant inverse. :meth:`ControllerDesign.build_law` designs on ``H0`` in µm/µm
and converts the filters back to nm errors.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ho_silc import ho_silc_law
from .no_silc import no_silc_law
from .silc_mpc import MpcWeights, silc_mpc_law
from .spectral_law import SpectralLaw

ALGORITHMS = ("no_silc", "ho_silc", "silc_mpc", "silc_mpc_constrained")


#: Length unit of the design costs: errors are weighted in µm (1000 nm), see the module docstring.
COST_UNIT_NM = 1000.0


@dataclass(frozen=True)
class ControllerDesign:
    """An update law and its weights."""

    algorithm: str
    weights: MpcWeights
    label: str = ""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {self.algorithm!r}; choose one of {ALGORITHMS}")
        w = self.weights
        if self.algorithm in ("no_silc", "ho_silc") and (w.horizon != 1 or w.terminal != 0):
            raise ValueError(f"{self.algorithm} has one layer and no terminal cost (got N_mpc={w.horizon}, "
                             f"P_N={w.terminal}); use silc_mpc")
        if self.algorithm == "no_silc" and w.q[1] != 0:
            raise ValueError("no_silc weights only the layer error: q = [q, 0]")
        if self.algorithm == "silc_mpc_constrained" and type(self) is ControllerDesign:
            raise ValueError("the constrained law's design is silc_ros.laws.constrained_mpc.ConstrainedDesign "
                             "(or silc_ros.laws.design.build_design)")

    def build_law(self, transfer: np.ndarray) -> SpectralLaw:
        """Learning filters for nm errors, designed with errors in µm (``H0 / 1000``)."""
        return self.build_normalised_law(transfer / COST_UNIT_NM).with_error_units(COST_UNIT_NM)

    def build_normalised_law(self, transfer: np.ndarray) -> SpectralLaw:
        """Learning filters of this design on ``transfer`` as given, i.e. already in the cost's units."""
        w = self.weights
        if self.algorithm == "no_silc":
            return no_silc_law(transfer, w.q[0], w.s[0], w.r[0])
        if self.algorithm == "ho_silc":
            return ho_silc_law(transfer, w.q[0], w.q[1], w.s[0], w.r[0])
        return silc_mpc_law(transfer, w)

    def as_dict(self) -> dict:
        return {"algorithm": self.algorithm, "label": self.label, **self.weights.as_dict()}


def no_silc_design(q: float, s: float, r: float) -> ControllerDesign:
    return ControllerDesign("no_silc", MpcWeights(q=(q, 0.0), s=(s,), r=(r,)), f"NO-SILC q={q:g} s={s:g} r={r:g}")


def _table1(horizon: int, terminal: float) -> MpcWeights:
    return MpcWeights(q=np.ones(horizon + 1) / np.sqrt(horizon + 1), s=0.03 * np.ones(horizon) / np.sqrt(horizon),
                      r=0.01 * np.ones(horizon) / np.sqrt(horizon), terminal=terminal)


#: Afkhami et al. Table 1: ‖q‖ = 1, ‖s‖ = 0.03, ‖r‖ = 0.01.
PRESETS: dict[str, ControllerDesign] = {
    "test1": ControllerDesign("ho_silc", MpcWeights(q=np.array([1, 5]) / np.sqrt(26), s=(0.03,), r=(0.01,)),
                              "test 1: SILC q=[1,5]/sqrt(26)"),
    "test2": ControllerDesign("ho_silc", MpcWeights(q=np.array([1, 1]) / np.sqrt(2), s=(0.03,), r=(0.01,)),
                              "test 2: SILC q=[1,1]/sqrt(2)"),
    "test3": ControllerDesign("ho_silc", MpcWeights(q=np.array([5, 1]) / np.sqrt(26), s=(0.03,), r=(0.01,)),
                              "test 3: SILC q=[5,1]/sqrt(26)"),
    "test4": ControllerDesign("silc_mpc", _table1(2, 1.0), "test 4: SILC-MPC N=2 P_N=1"),
    "test5": ControllerDesign("silc_mpc", _table1(2, 0.0), "test 5: SILC-MPC N=2 P_N=0"),
    "test6": ControllerDesign("silc_mpc", _table1(5, 0.0), "test 6: SILC-MPC N=5 P_N=0"),
}


def preset_key(name: str | int) -> str:
    """``4``, ``"4"`` or ``"test4"`` → ``"test4"`` (unknown names pass through unchanged)."""
    text = str(name).strip()
    return f"test{text}" if text.isdigit() else text


def preset(name: str | int) -> ControllerDesign:
    """Design of ``test1`` … ``test6`` (also accepts 1 … 6)."""
    key = preset_key(name)
    if key not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[key]
