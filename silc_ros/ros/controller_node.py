"""``controller_node``: the layer-to-layer learning controller, a managed node over its protocol.

Subscribes ``topography_scan`` and ``job_command``; publishes ``pulse_width_map``
and ``diagnostics``. Every rule (learn once per layer, duplicate scan → the map
already computed, stale / future / implausible scans refused, checkpoint,
re-offer after a restore, rebuild from the bag when the checkpoint is lost) is in
:class:`ControllerJob`; this node decodes, calls it and publishes what it returns.
Lifecycle: see :mod:`silc_ros.ros.cell_node` (configure designs the law).
"""
from __future__ import annotations

import hashlib
import json
import sys
from typing import Any

import numpy as np

from ..cell.campaign import BuildMemory
from ..cell.controller_job import ControllerJob, JobHistory
from ..cell.events import MapOut
from ..laws.design import DesignOptions, build_design
from ..laws.presets import ALGORITHMS, PRESETS, ControllerDesign
from ..loop.campaign import B2B_MODELS, CampaignLaw, learner_options
from ..loop.simulator import design_law, preprint_pulse_width_us
from ..model.patterns import read_error_weights, reference_planes
from ..model.references import DEFAULT_INCREMENT_NM, Reference
from . import interface as ri
from .cell_node import CellNode, guarded
from .params import (
    AUTOSTART_SPEC,
    CALIBRATION_SPECS,
    GRID_SPECS,
    JOB_SPECS,
    KERNEL_SPECS,
    LOG_LEVEL_SPEC,
    REFERENCE_SPECS,
    ParameterError,
    ParamSpec,
    node_main,
    printer_config_from_values,
    reference_from_values,
    startup_job,
)

LAW_SPECS = (
    ParamSpec("preset", "test4", "str", "", "Table 1 test of Afkhami et al. 2022 ('' = explicit weights only)",
              ("",) + tuple(PRESETS)),
    ParamSpec("algorithm", "", "str", "", "update law ('' = the preset's)", ("",) + ALGORITHMS),
    ParamSpec("q", None, "floats", "",
              "error weights [q_Δe, q_1, ..., q_N], dimensionless (no_silc: [q]); overrides the preset"),
    ParamSpec("s", None, "floats", "", "input weights [s_1..s_N], dimensionless"),
    ParamSpec("r", None, "floats", "", "input-change weights [r_1..r_N], dimensionless"),
    ParamSpec("n_mpc", 0, "int", "layers", "SILC-MPC horizon N_mpc, checked against len(s) (0 = from the weights)"),
    ParamSpec("terminal", -1.0, "float", "",
              "terminal weight P_N >= 0, dimensionless (-1 = the preset's, 0 with explicit weights)"),
    ParamSpec("first_pulse_width_us", -1.0, "float", "µs",
              "uniform layer-1 pulse width (-1 = as silc-sim: preprint_pulse_width_us of this kernel and "
              "calibration with the default repetitive error for the reference's layer-1 increment, 620.8 µs on a "
              "flat film with the defaults, 0 off a pattern's film)"),
    ParamSpec("increment_nm", DEFAULT_INCREMENT_NM, "float", "nm",
              "desired increment Δg_d per layer (of the pattern at full scale)"),
    ParamSpec("margin_weight", -1.0, "float", "",
              "silc_mpc_constrained only: weight in [0, 1], dimensionless, of the predicted errors off the film "
              "(docs/constrained.md eq. W1; -1 = none)"),
    ParamSpec("roughness_weight", 0.0, "float", "",
              "silc_mpc_constrained only: weight >= 0, dimensionless, of the film variance of every predicted error "
              "(docs/constrained.md eq. R1)"),
    ParamSpec("error_weights", "", "str", "path",
              "silc_mpc_constrained only: explicit error weight W(x, y) >= 0, .npy or grayscale .png (white = 1) "
              "('' = none)"),
    ParamSpec("max_scan_abs_nm", 1e6, "float", "nm",
              "largest plausible |height| in a scan (1 mm); a scan beyond it is refused, not learned from",
              live=True),
    ParamSpec("model_file", "", "str", "path",
              "identified model file (silc-ident --output): every law designed on its kernel and calibration, the "
              "pre-print pulse from its gain; the grid parameters still apply ('' = the kernel/calibration "
              "parameters)"),
    ParamSpec("calibration_plan", "", "str", "path",
              "calibration plan (silc-ident --plan): replay its pulse-width maps layer by layer instead of learning "
              "(a calibration job, recorded like any job; '' = none)"),
    ParamSpec("history_bag", "", "str", "path",
              "the job's bag directory (with its resume_<k> parts): a lost or corrupt checkpoint is rebuilt "
              "from its recorded scans ('' = none)"),
)
CAMPAIGN_SPECS = (
    ParamSpec("b2b_model", "", "str", "",
              "build-to-build learner of a print campaign (silc-cell --builds): lpv (docs/build_to_build.md "
              "eq. L1-L9) or h0 (eq. B1-B6); "
              "the controller then takes only the builds of a campaign and keeps the learner's memory in its "
              "checkpoints ('' = none: one job at a time)", ("",) + B2B_MODELS),
    ParamSpec("b2b_layers", 0, "int", "layers", "layers of every build of the campaign (with b2b_model)"),
    ParamSpec("b2b_input_weight", -1.0, "float", "",
              "input weight > 0 of the build-domain cost, dimensionless: mu of the lpv cost, s_b of the h0 cost "
              "(docs/build_to_build.md eq. L4, B4; -1 = the learner's default)"),
    ParamSpec("b2b_roughness_weight", -1.0, "float", "",
              "lpv only: roughness weight lambda >= 0, dimensionless, of the lpv cost "
              "(docs/build_to_build.md eq. L4; -1 = the default)"),
    ParamSpec("b2b_iterations", 0, "int", "",
              "lpv only: solver iterations after each build (docs/build_to_build.md eq. L5; 0 = the default)"),
    ParamSpec("b2b_gain", -1.0, "float", "",
              "constant estimator gain, dimensionless (docs/build_to_build.md eq. L3, B5; -1 = 1/k, the mean "
              "over builds)"),
)
SPECS = LAW_SPECS + CAMPAIGN_SPECS + REFERENCE_SPECS + GRID_SPECS + KERNEL_SPECS + CALIBRATION_SPECS + JOB_SPECS \
    + (LOG_LEVEL_SPEC, AUTOSTART_SPEC)
DESCRIPTION = """\
Between-layer SILC controller: learns from each topography scan (nm) and publishes the next
pulse-width map (µs) with NO-SILC, HO-SILC, SILC-MPC or constrained SILC-MPC designed on the
nominal kernel (the grid, kernel and calibration parameters must match the printer's nominal ones).
Topics (relative): sub topography_scan, job_command; pub pulse_width_map, diagnostics, job_reference
(the job's reference, transient-local, once per job).
A lifecycle node: configure (design the law) and activate at start-up unless autostart:=false.
Standalone without job_id it follows job_command, or else takes the job of the first substrate scan
(layer 0) it gets, so playing a bag's scans to it recomputes the recorded maps."""
EXAMPLES = ("--ros-args -r __ns:=/cell1 -p rows:=48 -p cols:=48 -p preset:=test2",
            "--params-file config/controller_node.yaml",
            "--ros-args -p algorithm:=silc_mpc_constrained -p preset:=test4",
            "--ros-args -p algorithm:=silc_mpc_constrained -p pattern:=pad -p margin_weight:=0.2",
            "--ros-args -p preset:=test4   # then: msg-tools play bags/test4_seed0 --topics /topography_scan "
            "--wait-for-subscribers 1")


def design_options_from_values(values: dict[str, Any]) -> DesignOptions:
    """The :class:`DesignOptions` of the law parameters (explicit weights override the preset)."""
    explicit = any(values[k] is not None for k in ("q", "s", "r"))
    if not explicit and not values["preset"] and not values["algorithm"]:
        raise ParameterError("give a preset or an algorithm with weights q, s, r")
    try:
        weights = read_error_weights(values["error_weights"]) if values["error_weights"] else None
        return DesignOptions(preset=None if explicit else (values["preset"] or None),
                             algorithm=values["algorithm"] or None, q=values["q"], s=values["s"], r=values["r"],
                             terminal=None if values["terminal"] < 0 else values["terminal"],
                             n_mpc=values["n_mpc"] or None,
                             margin_weight=None if values["margin_weight"] == -1 else values["margin_weight"],
                             error_weight_map=weights, roughness_weight=values["roughness_weight"])
    except (OSError, ValueError) as exc:
        raise ParameterError(str(exc)) from None


def design_from_options(options: DesignOptions, config: Any, reference: Any) -> ControllerDesign:
    """:func:`~silc_ros.laws.design.build_design` with a :class:`ParameterError` for what it refuses."""
    try:
        return build_design(options, calibration=config.calibration, reference=reference)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def first_pulse(config: Any, reference: Reference) -> float | np.ndarray:
    """The layer-1 pulse width of ``simulate``: the pre-print of the reference's layer-1 increment (µs).

    A number when it is the same everywhere (a flat film), else a map.
    """
    pulse = np.asarray(preprint_pulse_width_us(config, reference.increment_at(1)))
    return float(pulse.flat[0]) if np.all(pulse == pulse.flat[0]) else pulse


def identified_config(values: dict[str, Any], config: Any) -> Any:
    """``config`` with the kernel and calibration of the ``model_file`` parameter (unchanged without one)."""
    if not values["model_file"]:
        return config
    from ..ident import load_model
    try:
        return load_model(values["model_file"]).nominal_config(config)
    except ValueError as exc:
        raise ParameterError(f"model_file: {exc}") from None


def plan_law(path: str, config: Any) -> Any:
    """The :class:`~silc_ros.laws.plan_law.PlanLaw` of a calibration plan file on this grid."""
    from ..ident import load_plan
    from ..laws.plan_law import PlanLaw
    try:
        plan = load_plan(path)
    except ValueError as exc:
        raise ParameterError(f"calibration_plan: {exc}") from None
    if plan.shape != config.shape:
        raise ParameterError(f"calibration_plan {path} is for {plan.shape[0]}x{plan.shape[1]}, the grid is "
                             f"{config.rows}x{config.cols}")
    return PlanLaw(plan.pulse_width_us, config.calibration)


def digest(array: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes."""
    arr = np.ascontiguousarray(array)
    return hashlib.sha256(f"{arr.dtype}{arr.shape}".encode() + arr.tobytes()).hexdigest()


def reference_digest(reference: Reference, error_weight: np.ndarray | None = None) -> str:
    """SHA-256 of the reference's planes (a checkpoint of another reference is refused)."""
    return digest(reference_planes(reference, error_weight)[1])


def campaign_from_values(values: dict[str, Any], design: ControllerDesign, config: Any,
                         reference: Reference) -> CampaignLaw | None:
    """The campaign's wrapped law of the ``b2b_*`` parameters (``None`` without ``b2b_model``)."""
    if not values["b2b_model"]:
        return None
    if values["b2b_layers"] < 1:
        raise ParameterError("b2b_model needs b2b_layers >= 1 (the layers of every build)")
    unset = {"b2b_input_weight": -1.0, "b2b_roughness_weight": -1.0, "b2b_iterations": 0, "b2b_gain": -1.0}
    given = {name[len("b2b_"):]: None if values[name] == default else values[name] for name, default in unset.items()}
    try:
        options = learner_options(values["b2b_model"], name=lambda option: f"b2b_{option}", **given)
        return CampaignLaw(design, config, reference, values["b2b_layers"], options)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def bag_history(bag: str, namespace: str) -> Any:
    """``history(job_id)`` over the recorded parts of the job directory ``bag`` (see :class:`ControllerJob`)."""
    def history(job_id: str) -> JobHistory | None:
        from .bag_record import merged_record
        try:
            record = merged_record(bag, namespace, job_id=job_id)
        except (OSError, ValueError, KeyError):
            return None       # no readable record (yet): the controller starts over or waits
        return JobHistory(record.scans, record.maps) if record.job_id == job_id else None
    return history


class ControllerNode(CellNode):
    """Lifecycle shell over :class:`~silc_ros.cell.controller_job.ControllerJob` (one job at a time)."""

    role = "controller"
    specs = SPECS

    def __init__(self, context: Any = None, node_name: str = "controller_node") -> None:
        super().__init__(node_name, context=context)
        startup_job(self.param_values)

    def build_job(self) -> ControllerJob:
        values = self.param_values
        config = identified_config(values, printer_config_from_values(values))
        reference = reference_from_values(values, config.shape)
        options = design_options_from_values(values)
        design = design_from_options(options, config, reference)
        campaign = campaign_from_values(values, design, config, reference)
        if campaign is not None:
            design = campaign                  # the wrapped law, with the build-to-build memory in it
        first = values["first_pulse_width_us"]
        first = first_pulse(config, reference) if first < 0 else first
        weight = options.error_weight_map      # the given map (a margin weight's map follows from the film)
        fingerprint = json.dumps({"design": design.as_dict(), "printer": config.as_dict(),
                                  **({"b2b_layers": values["b2b_layers"]} if campaign is not None else {}),
                                  "first": first if np.ndim(first) == 0 else digest(first),
                                  "increment_nm": values["increment_nm"],
                                  "reference": reference_digest(reference, weight)},
                                 sort_keys=True)
        history = bag_history(values["history_bag"], self.get_namespace()) if values["history_bag"] else None
        if values["max_scan_abs_nm"] <= 0:
            raise ParameterError(f"max_scan_abs_nm must be positive, got {values['max_scan_abs_nm']!r}")
        self.error_weight = weight
        # standalone without a job (no supervisor manages it): follow the job of the first substrate scan
        follow = values["autostart"] and not values["job_id"]
        law = design_law(design, config) if campaign is None else campaign.law
        if values["calibration_plan"]:
            if campaign is not None:
                raise ParameterError("calibration_plan replays a plan; it takes no b2b_model")
            law = plan_law(values["calibration_plan"], config)
            first = law.first_pulse_width_us
            fingerprint = json.dumps({"plan": digest(law.pulse_width_us), "printer": config.as_dict()}, sort_keys=True)
        memory = None if campaign is None else BuildMemory(campaign, config, reference)
        return ControllerJob(design, config, reference, first, law, fingerprint=fingerprint,
                             store=self.store(), history=history, max_scan_abs_nm=values["max_scan_abs_nm"],
                             increment_nm=values["increment_nm"], follow_scans=follow, memory=memory, key=self.key)

    def describe(self) -> str:
        j = self.job
        first = np.asarray(j.first_pulse_width_us)
        pulse = f"{first.flat[0]:.6g} µs" if np.all(first == first.flat[0]) else \
            f"map {first.min():.6g}..{first.max():.6g} µs"
        model = "" if j.memory is None else getattr(j.memory.campaign.learner.options, "model", "h0")
        learner = f", build-to-build {model} over builds of {j.memory.layers} layers" if model else ""
        return (f"controller: {j.design.label or j.design.algorithm}, grid {j.config.rows}x{j.config.cols}, "
                f"pattern {getattr(j.reference, 'name', 'flat film')}, first pulse {pulse}{learner}")

    def emit(self, outputs: list) -> None:
        super().emit(outputs)
        job_id = self.job.job_id if self.job is not None else None
        if job_id is not None and job_id != self.reference_job and getattr(self, "reference_pub", None) is not None:
            # once per job (transient-local): the bag and any late joiner know the job's desired part
            self.reference_pub.publish(ri.reference_to_msg(self.job.reference, job_id, self.error_weight, key=self.key))
        self.reference_job = job_id

    def apply_live(self, name: str, value: Any) -> str:
        if name == "max_scan_abs_nm":
            if not value > 0:
                return f"max_scan_abs_nm must be positive, got {value!r}"
            if self.job is not None:
                self.job.max_scan_abs_nm = float(value)
        return ""

    def create_io(self) -> None:
        from std_msgs.msg import Float64MultiArray
        self.map_pub = self.create_lifecycle_publisher(self._types()["grid"], ri.PULSE_WIDTH_MAP, ri.data_qos())
        self.reference_pub = self.create_lifecycle_publisher(Float64MultiArray, ri.JOB_REFERENCE, ri.reference_qos())
        self.reference_job = None

    def destroy_io(self) -> None:
        for pub in (getattr(self, "map_pub", None), getattr(self, "reference_pub", None)):
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        self.map_pub = self.reference_pub = None

    def subscribe(self) -> list[Any]:
        t, qos = self._types(), ri.data_qos()
        return [self.create_subscription(t["grid"], ri.TOPOGRAPHY_SCAN, self.on_scan, qos),
                self.create_subscription(t["command"], ri.JOB_COMMAND, self.on_command, ri.command_qos())]

    def start_timers(self) -> list[Any]:
        return [self.create_timer(0.1, self.on_tick),
                self.ready_timer({ri.PULSE_WIDTH_MAP: self.map_pub, ri.DIAGNOSTICS: self.diag_pub,
                                  ri.JOB_REFERENCE: self.reference_pub})]

    def publish_map(self, out: MapOut) -> None:
        self.map_pub.publish(ri.grid_to_msg(out.array, out.job_id, out.layer, self.key))

    # -- callbacks: decode, call the protocol, publish -----------------------------------------
    @guarded
    def on_scan(self, msg: Any) -> None:
        try:
            grid = ri.msg_to_grid(msg, self.job.config.shape)
        except ValueError as exc:
            self.emit(self.job.on_bad_scan(str(exc), self.now()))
            return
        self.emit(self.job.on_scan(grid, self.now()))

    @guarded
    def on_command(self, msg: Any) -> None:
        try:
            cmd = ri.parse_command(msg.data)
        except ValueError as exc:
            self.emit(self.job.on_bad_command(str(exc)))
            return
        self.emit(self.job.on_command(cmd, self.now()))

    @guarded
    def on_tick(self) -> None:
        self.emit(self.job.tick(self.now(), matched=self.map_pub.get_subscription_count() >= 1))


def main(argv: list[str] | None = None) -> int:
    return node_main("controller_node", DESCRIPTION, SPECS, ControllerNode, argv, EXAMPLES)


if __name__ == "__main__":
    sys.exit(main())
