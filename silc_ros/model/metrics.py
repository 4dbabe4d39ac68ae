"""Per-layer quality metrics (Afkhami et al. Fig. 4), computed from the AFM scans.

With ``s_l`` the scan after layer ``l`` (``s_0`` the substrate) and the
reference ``Δg_d``, ``g_d(l) = l Δg_d``:

- ``layer_error``  = ‖Δe_l‖₂ / ‖Δg_d‖₂,  ``Δe_l = Δg_d - (s_l - s_{l-1})``  (Fig. 4a)
- ``total_error``  = ‖e_l‖₂ / ‖g_d(l)‖₂, ``e_l = g_d(l) - s_l``           (Fig. 4b)
- ``roughness_nm`` = standard deviation over the film of the total height
  ``s_l`` (Fig. 4c); for a patterned reference, of ``s_l - g_d(l)``, i.e.
  the height with the desired pattern taken out (the same on a flat film)
- layer-dependent references (:class:`~silc_ros.model.patterns.ScheduledReference`)
  use ``Δg_d(l)`` and ``g_d(l) = Σ_{k<=l} Δg_d(k)``; the layer error is then
  relative to ``‖Δg_d(l)‖`` (to the layer-1 increment once nothing grows)
- ``model_uncertainty`` = mean over droplets of ‖h(g_{l-1}) - h0‖_F/‖h0‖_F,
  reported by the printer                                                (Fig. 4d)
- ``update_ms``    = wall time of the controller update after layer ``l``.

Metrics use the scan, not the hidden true topography: it is what a real cell
measures, and it makes metrics recomputable from a recorded bag.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .references import Reference


@dataclass(frozen=True)
class LayerMetrics:
    """Metrics of one printed layer."""

    layer: int
    layer_error: float
    total_error: float
    roughness_nm: float
    model_uncertainty: float
    update_ms: float

    def as_dict(self) -> dict:
        return asdict(self)


def layer_errors(reference: Reference, layer: int, previous_scan_nm: np.ndarray, scan_nm: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``(Δe_l, e_l)`` in nm from two consecutive scans (Afkhami et al. eq. 3)."""
    scan = np.asarray(scan_nm, dtype=float)
    layer_error = reference.increment_at(layer) - (scan - np.asarray(previous_scan_nm, dtype=float))
    total_error = reference.total_nm(layer) - scan
    return layer_error, total_error


def _increment_norm(reference: Reference, layer: int) -> float:
    """``‖Δg_d(l)‖``, or the layer-1 increment's norm once nothing is left to grow (stopped references)."""
    norm = float(np.linalg.norm(reference.increment_at(layer)))
    return norm if norm > 0 else float(np.linalg.norm(reference.increment_nm))


def compute_layer_metrics(reference: Reference, layer: int, previous_scan_nm: np.ndarray, scan_nm: np.ndarray,
                          model_uncertainty: float = float("nan"), update_ms: float = float("nan"),
                          run_to_run: bool = False) -> LayerMetrics:
    """All metrics of layer ``layer`` (≥ 1).

    In Altın et al.'s run-to-run mode every iteration ``layer`` is one layer on the
    substrate: ``previous_scan_nm`` is the substrate's and the desired total is
    one increment. The simulator, the supervisor and the bag report all call this.
    """
    if layer < 1:
        raise ValueError("metrics are defined for printed layers (layer >= 1)")
    desired_layer = 1 if run_to_run else layer
    layer_error, total_error = layer_errors(reference, desired_layer, previous_scan_nm, scan_nm)
    film = reference.film_mask
    return LayerMetrics(
        layer=int(layer),
        layer_error=float(np.linalg.norm(layer_error) / _increment_norm(reference, desired_layer)),
        total_error=float(np.linalg.norm(total_error) / np.linalg.norm(reference.total_nm(desired_layer))),
        roughness_nm=float(np.std(total_error[film])),
        model_uncertainty=float(model_uncertainty),
        update_ms=float(update_ms),
    )
