"""Update laws: NO-SILC, HO-SILC, SILC-MPC (fast and dense), constrained SILC-MPC, seed A presets.

:mod:`silc_ros.laws.protocols` says what a law is (:class:`~silc_ros.laws.protocols.UpdateLaw`,
:class:`~silc_ros.laws.protocols.StatefulLaw`); :mod:`silc_ros.laws.design` builds one from options.
"""
