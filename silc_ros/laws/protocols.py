"""What an update law is: the interfaces the controller, the nodes and the designs rely on.

Every law maps the last layer's data to the next input (Afkhami et al. eq. 6b and its
constrained variant)::

    f_{l+1} = law(F_l, E_l, ΔE_l, R)        F, E, ΔE, R: rfft2 spectra of f_l (µm), e_l, Δe_l, Δg_d (nm)

* :class:`UpdateLaw`: any law (the linear :class:`~silc_ros.laws.spectral_law.SpectralLaw`,
  the clipped baseline, the constrained law).
* :class:`StatefulLaw`: a law that carries state from layer to layer (the
  constrained SILC-MPC's warm start) and so must be reset for a new job and
  checkpointed with the controller to continue bit for bit.
* :class:`LawDesign`: a design (algorithm, weights, label) that builds its law
  on the nominal plant.

These replace checks by attribute name (``hasattr(law, "reset")``).
"""
from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class UpdateLaw(Protocol):
    """A layer-to-layer update law on the ``rfft2`` half spectrum.

    Attributes
    ----------
    name : str
        Algorithm name, e.g. ``"silc_mpc"``.
    input_filter : ndarray
        ``L_f`` (or the unconstrained one), on the half spectrum; its shape
        tells the grid the law was designed for.
    """

    name: str
    input_filter: np.ndarray

    @property
    def parameters(self) -> dict:
        """The weights and settings the law was built from (recorded in bags and JSON)."""

    def with_error_units(self, error_unit_nm: float) -> "UpdateLaw":
        """The same law fed with nm errors when designed for errors in units of ``error_unit_nm``."""

    def next_input(self, grid: Any, input_spectrum: np.ndarray, total_error_spectrum: np.ndarray,
                   layer_error_spectrum: np.ndarray, reference_spectrum: np.ndarray) -> np.ndarray:
        """``f_{l+1}`` (µm, spatial domain) on ``grid`` (a :class:`~silc_ros.model.kernels.SpectralGrid`)."""


@runtime_checkable
class StatefulLaw(UpdateLaw, Protocol):
    """An update law with state between layers (warm start) and solver diagnostics.

    Attributes
    ----------
    last_iterations : int
        Iterations of the last solve.
    last_residual : float
        Stopping residual of the last solve.
    """

    last_iterations: int
    last_residual: float

    def reset(self) -> None:
        """Forget the state (a new job)."""

    def warm_start_state(self) -> dict | None:
        """Plain arrays to checkpoint (``None`` before the first update)."""

    def restore_warm_start(self, state: dict | None) -> None:
        """Continue from :meth:`warm_start_state` (``None`` forgets)."""


@runtime_checkable
class LawDesign(Protocol):
    """A controller design: algorithm, weights and label; builds its law on a plant."""

    algorithm: str
    label: str

    def build_law(self, transfer: np.ndarray) -> UpdateLaw:
        """The law for nm errors on the nominal half-spectrum transfer ``H0`` (nm per µm)."""

    def as_dict(self) -> dict:
        """JSON-able description (recorded with the job)."""
