"""The closed loop: the between-layer controller state and the headless simulator."""

from .. import lazy_exports

#: What the docs' examples use: ``from silc_ros.loop import NAME``.
_WHERE = {name: module for module, names in {
    "controller": ("LayerController", "UpdateInfo"),
    "simulator": ("SimulationResult", "design_law", "simulate"),
    "campaign": ("CampaignResult", "learner_options", "run_campaign"),
}.items() for name in names}
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
