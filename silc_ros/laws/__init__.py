"""Update laws: NO-SILC, HO-SILC, SILC-MPC (fast and dense), constrained SILC-MPC, Afkhami et al. presets.

:mod:`silc_ros.laws.protocols` says what a law is (:class:`~silc_ros.laws.protocols.UpdateLaw`,
:class:`~silc_ros.laws.protocols.StatefulLaw`); :mod:`silc_ros.laws.design` builds one from options.
"""

from .. import lazy_exports

#: What the docs' examples use: ``from silc_ros.laws import NAME``.
_WHERE = {name: module for module, names in {
    "protocols": ("UpdateLaw", "StatefulLaw", "LawDesign"),
    "presets": ("ALGORITHMS", "PRESETS", "ControllerDesign", "preset"),
    "design": ("DesignOptions", "build_design"),
    "silc_mpc": ("MpcWeights",),
    "constrained_mpc": ("ConstrainedDesign", "ConstrainedSilcMpcLaw", "ClippedDesign", "constrained_design"),
    "build_to_build": ("BuildToBuildOptions",),
    "build_to_build_lpv": ("LpvBuildToBuildOptions",),
}.items() for name in names}
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
