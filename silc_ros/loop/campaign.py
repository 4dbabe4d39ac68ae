"""Headless print campaigns: K builds of the same part, learning from build to build.

Each build is one :func:`~silc_ros.loop.simulator.simulate` job, message for
message (float32 maps and scans, the same controller), on the printer of
``config.with_(build=b)``: a fresh substrate and fresh per-layer noise every
build, the repeatable model error the same. The layer-to-layer law is wrapped
by the learner that keeps the build-to-build memory:

- default, :class:`~silc_ros.laws.build_to_build_lpv.LpvBuildToBuildOptions`: the
  nominal LPV learner (eq. L1-L11 of ``docs/build_to_build.md``); from build 2 on a
  learned feed-forward with the law acting on the deviation from its expected trajectory, its
  step from build to build limited to the frequencies the convergence certificate (C1-C6) allows;
- :class:`~silc_ros.laws.build_to_build.BuildToBuildOptions`: the ``h0`` learner
  (eq. B1-B8), a correction added to the law's proposal before its bounds.

Build 1 of a campaign is a lone job's build, bit for bit.

The cell's campaign (``silc-cell --builds K``, :mod:`silc_ros.cell.campaign`) reproduces
these per-build maps, scans and metrics: its controller holds the same learner and
checkpoints :meth:`~silc_ros.laws.build_to_build.BuildToBuildLearner.state`.

Example
-------
>>> from silc_ros.laws.design import DesignOptions, build_design
>>> from silc_ros.model.patterns import square_pad
>>> reference = square_pad((100, 100))
>>> design = build_design(DesignOptions(preset="test4"), reference=reference)
>>> campaign = run_campaign(design, PrinterConfig(seed=0), layers=25, builds=5, reference=reference)
>>> [round(run.metrics[-1].total_error, 3) for run in campaign.builds]   # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..laws.build_to_build import BuildToBuildLearner, BuildToBuildOptions, CorrectedLaw, law_bounds
from ..laws.build_to_build_lpv import FeedForwardLaw, LpvBuildToBuildLearner, LpvBuildToBuildOptions
from ..laws.presets import ControllerDesign
from ..model.kernels import kernel_transfer
from ..model.metrics import LayerMetrics
from ..model.plant import PrinterConfig
from ..model.references import Reference, flat_film
from .controller import UpdateInfo
from .simulator import SimulationResult, preprint_pulse_width_us, simulate

#: The build-to-build learners: the nominal LPV learner (eq. L1-L11, default) and the ``h0`` learner (eq. B1-B8).
B2B_MODELS = ("lpv", "h0")


def b2b_flag(option: str) -> str:
    """``--b2b-<option>``: how ``silc-sim`` and ``silc-cell`` name a learner option."""
    return f"--b2b-{option.replace('_', '-')}"


def learner_options(model: str = "lpv", *, input_weight: float | None = None, roughness_weight: float | None = None,
                    iterations: int | None = None, gain: float | None = None,
                    name: Callable[[str], str] = b2b_flag) -> LpvBuildToBuildOptions | BuildToBuildOptions:
    """The learner ``model`` (one of :data:`B2B_MODELS`) with the weights given (``None``: the model's default).

    ``ValueError`` (options named by ``name``, e.g. ``--b2b-iterations``) for a value the learner
    refuses or does not take (``roughness_weight`` and ``iterations`` are the LPV learner's).
    """
    if model not in B2B_MODELS:
        raise ValueError(f"{name('model')} must be one of {', '.join(B2B_MODELS)}, got {model!r}")
    given = {"input_weight": input_weight, "gain": gain}
    lpv_only = {"roughness_weight": roughness_weight, "iterations": iterations}
    if model == "h0":
        extra = [name(option) for option, value in lpv_only.items() if value is not None]
        if extra:
            raise ValueError(f"{', '.join(extra)} needs {name('model')} lpv")
        return BuildToBuildOptions(**{k: v for k, v in given.items() if v is not None})
    return LpvBuildToBuildOptions(**{k: v for k, v in {**given, **lpv_only}.items() if v is not None})


class CampaignLaw:
    """The design ``simulate`` builds every build: always the same wrapped law (the memory lives in it).

    Parameters
    ----------
    design : ControllerDesign
        The layer-to-layer law.
    config : PrinterConfig
        Grid, nominal kernel ``h0`` and calibration (the learner's model).
    reference : Reference
        Part of every build.
    layers : int
        Layers per build.
    options : LpvBuildToBuildOptions or BuildToBuildOptions, optional
        The learner and the weights of its build-domain cost (default: the LPV learner's defaults).

    Attributes
    ----------
    learner : LpvBuildToBuildLearner or BuildToBuildLearner
        The memory: ``state()`` / ``restore()`` (plain arrays), ``builds_done``, ``layer``.
    law : FeedForwardLaw or CorrectedLaw
        The :class:`~silc_ros.laws.protocols.UpdateLaw` the controller calls.
    """

    def __init__(self, design: ControllerDesign, config: PrinterConfig, reference: Reference, layers: int,
                 options: LpvBuildToBuildOptions | BuildToBuildOptions | None = None) -> None:
        if config.run_to_run:
            raise ValueError("build-to-build campaigns print whole builds; run_to_run is Altın et al.'s one-layer mode")
        transfer = kernel_transfer(config.kernel, config.shape)
        inner = design.build_law(transfer)
        self.design = design
        self.algorithm = design.algorithm
        self.label = f"{design.label or design.algorithm} + build-to-build"
        bounds = law_bounds(inner, config.shape, config.calibration)
        options = LpvBuildToBuildOptions() if options is None else options
        if isinstance(options, BuildToBuildOptions):
            self.learner = BuildToBuildLearner(inner, transfer, config.shape, layers, options)
            self.law = CorrectedLaw(inner, self.learner, bounds)
        else:
            self.learner = LpvBuildToBuildLearner(inner, config, reference, layers, bounds, options)
            self.law = FeedForwardLaw(self.learner)

    def build_law(self, transfer: np.ndarray) -> CorrectedLaw:
        return self.law

    def as_dict(self) -> dict:
        return {**self.design.as_dict(), "build_to_build": self.learner.options.as_dict()}

    def first_pulse_width_us(self, config: PrinterConfig, reference: Reference) -> np.ndarray:
        """Begin a build: layer 1's pulse widths (µs), the pre-print in build 1, then what the learner learned."""
        calibration = config.calibration
        preprint = np.broadcast_to(preprint_pulse_width_us(config, reference.increment_at(1)), config.shape)
        return calibration.pulse_width_us(self.law.first_input(calibration.input_um(preprint)))


@dataclass
class CampaignResult:
    """Per-build results of one campaign (``builds[b]`` is build ``b``, 0-based as ``PrinterConfig.build``)."""

    config: dict
    builds: list[SimulationResult] = field(default_factory=list)

    def final(self, name: str) -> np.ndarray:
        """``name`` of the last layer of every build."""
        return np.array([run.series(name)[-1] for run in self.builds])

    def mean_over_layers(self, name: str) -> np.ndarray:
        """``name`` averaged over the layers of every build."""
        return np.array([run.series(name).mean() for run in self.builds])

    def as_dict(self) -> dict:
        return {"config": self.config, "builds": [run.as_dict() for run in self.builds]}


def run_campaign(design: ControllerDesign, config: PrinterConfig | None = None, layers: int = 25, builds: int = 5,
                 reference: Reference | None = None,
                 options: LpvBuildToBuildOptions | BuildToBuildOptions | None = None,
                 keep_maps: bool = False,
                 progress: Callable[[int, LayerMetrics, UpdateInfo], None] | None = None,
                 design_config: PrinterConfig | None = None) -> CampaignResult:
    """Print ``builds`` builds of ``reference`` under ``design`` with build-to-build learning.

    Parameters
    ----------
    design : ControllerDesign
        The layer-to-layer law (any of :func:`silc_ros.laws.design.build_design`).
    config : PrinterConfig, optional
        The printer; build ``b`` prints on ``config.with_(build=config.build + b)``.
    layers, builds : int
        Layers per build, builds.
    reference : Reference, optional
        Default: the flat film.
    options : LpvBuildToBuildOptions or BuildToBuildOptions, optional
        The learner and its weights (default: the LPV learner).
    keep_maps : bool
        Keep every build's pulse-width maps and scans.
    progress : callable, optional
        ``progress(build, metrics, update_info)`` after every layer.
    design_config : PrinterConfig, optional
        The printer the law and the learner believe in (kernel, calibration: an identified model's
        :meth:`~silc_ros.ident.IdentifiedModel.nominal_config`); default ``config``'s nominal one.
        As the controller node with ``model_file`` does.
    """
    if builds < 1:
        raise ValueError("a campaign needs at least one build")
    if layers < 1:
        raise ValueError("layers must be at least 1")
    config = config or PrinterConfig()
    reference = reference or flat_film(config.shape)
    believed = config if design_config is None else design_config
    campaign = CampaignLaw(design, believed, reference, layers, options)
    result = CampaignResult({"design": campaign.as_dict(), "printer": config.as_dict(), "layers": layers,
                             "builds": builds, "seed": config.seed,
                             **({"design_printer": design_config.as_dict()} if design_config else {})})
    for offset in range(builds):
        build_config = config.with_(build=config.build + offset)
        believed_build = believed.with_(build=believed.build + offset)
        show = None if progress is None else (lambda m, i, b=build_config.build: progress(b, m, i))
        result.builds.append(simulate(campaign, build_config, layers, reference=reference,
                                      first_pulse_width_us=campaign.first_pulse_width_us(believed_build, reference),
                                      keep_maps=keep_maps, progress=show,
                                      design_config=None if design_config is None else believed_build))
    return result
