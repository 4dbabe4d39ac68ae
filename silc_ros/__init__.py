"""silc_ros: spatial iterative learning control for micro-additive manufacturing.

The numerical core (plant, update laws, analysis, metrics) lives in plain
numpy/scipy modules that never import rclpy; the ROS 2 nodes are thin shells
over it.

Symbols used throughout (Afkhami et al. = Afkhami, Hoelzle, Barton, IFAC 2022;
Altın et al. = Altin, Wang, Hoelzle, Barton, RMC SILC via the DFT):

- ``f`` (``f_l``): the input of layer ``l``: cube root of droplet volume, in µm
  (Afkhami et al. eq. 1). The printer is commanded in pulse width (µs); see
  :mod:`silc_ros.model.calibration`.
- ``g`` (``g_l``): topography (height map) after layer ``l``, in nm;
  ``Δg_l = g_l - g_{l-1}`` is the increment printed by layer ``l``.
- ``g_d``: desired topography, ``Δg_d`` its per-layer increment (150 nm).
- ``Δe_l = Δg_d - Δg_l`` the layer error and ``e_l = g_d(l) - g_l`` the total
  error (Afkhami et al. eq. 3), in nm.
- ``h0`` / ``H0``: nominal droplet impulse response (nm per µm of f) and its
  2-D DFT; every controller is designed on ``H0``.
- ``L_f, L_e, L_Δe``: learning filters (Afkhami et al. eq. 6-7, Altın et al. Sec. VII-B).
"""

__version__ = "0.1.0"


def lazy_exports(package: str, where: dict[str, str]):
    """``(__getattr__, __dir__)`` of a package whose ``__all__`` names live in its modules (``where``: name →
    module), imported on first use, so ``import silc_ros.model.calibration`` does not import the whole package."""
    import importlib

    def __getattr__(name: str):
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{where[name]}"), name)

    def __dir__() -> list[str]:
        return sorted(where)
    return __getattr__, __dir__
