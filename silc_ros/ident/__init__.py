"""System identification: from a lab's calibration prints (maps and scans) to a model file.

One concept per module: :mod:`.layers` (the data), :mod:`.kernel_fit` (least squares over the
kernel's support, variable projection for the exponent), :mod:`.statistics` (repeatable kernel,
variation, bounds), :mod:`.calibration_fit` (the calibration law), :mod:`.identify` (the steps),
:mod:`.model_file` (the versioned file), :mod:`.plan` (what to print). docs/identification.md
gives the method with its equations.
"""
from .errors import IdentificationError
from .identify import identify
from .layers import CalibrationLayer
from .model_file import IdentifiedModel, load_model, save_model
from .plan import CalibrationPlan, load_plan, make_plan, save_plan

__all__ = ["IdentificationError", "identify", "CalibrationLayer", "IdentifiedModel", "load_model", "save_model",
           "CalibrationPlan", "load_plan", "make_plan", "save_plan"]
