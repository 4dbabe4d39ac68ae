"""``controller_node``: the layer-to-layer learning controller over the core :class:`LayerController`.

Subscribes ``topography_scan`` and ``job_command``; publishes ``pulse_width_map``
and ``diagnostics``. The substrate scan (layer 0) starts the job and is answered
with the layer-1 map; the scan of layer ``n`` is answered with the map of layer
``n + 1`` (none beyond the job's layer count; the update still runs so its
``update_ms`` is reported). A duplicate scan (same job and layer as the last one
learned from) is not learned from again: the map already computed for it is
re-published, so retries are safe. With ``state_dir`` the learning state (``f_l``, the
last scan and so ``e_l``/``Δe_l``, the constrained law's warm start, the last map
and update report) is checkpointed atomically after every update, before the map
is published; a restarted controller continues bit for bit and, unless a scan
reaches it first, re-offers its last map (the printer prints it or, if already
printed, refuses it and re-publishes that layer's scan).
"""
from __future__ import annotations

import json
import sys
import time
from typing import Any

import numpy as np
from rclpy.node import Node

from ..cell.durable_state import save_state, scalar
from ..laws.design import DesignOptions, build_design
from ..laws.presets import ALGORITHMS, PRESETS, ControllerDesign
from ..laws.protocols import StatefulLaw
from ..loop.simulator import build_controller, design_law, preprint_pulse_width_us
from ..model.references import DEFAULT_INCREMENT_NM, flat_film
from . import interface as ri
from .params import (
    CALIBRATION_SPECS,
    GRID_SPECS,
    JOB_SPECS,
    KERNEL_SPECS,
    JobNodeMixin,
    ParameterError,
    ParamSpec,
    declare_parameters,
    guarded,
    node_main,
    printer_config_from_values,
    startup_job,
)

LAW_SPECS = (
    ParamSpec("preset", "test4", "str", "", "seed A Table 1 design ('' = explicit weights only)",
              ("",) + tuple(PRESETS)),
    ParamSpec("algorithm", "", "str", "", "update law ('' = the preset's)", ("",) + ALGORITHMS),
    ParamSpec("q", None, "floats", "", "error weights [q_Δe, q_1, ..., q_N] (no_silc: [q]); overrides the preset"),
    ParamSpec("s", None, "floats", "", "input weights [s_1..s_N]"),
    ParamSpec("r", None, "floats", "", "input-change weights [r_1..r_N]"),
    ParamSpec("n_mpc", 0, "int", "layers", "SILC-MPC horizon N_mpc, checked against len(s) (0 = from the weights)"),
    ParamSpec("terminal", -1.0, "float", "", "terminal weight P_N (-1 = the preset's, 0 with explicit weights)"),
    ParamSpec("first_pulse_width_us", -1.0, "float", "µs",
              "uniform layer-1 pulse width (-1 = preprint_pulse_width_us of this kernel and calibration "
              "with the default repetitive error: 620.8 µs for the defaults)"),
    ParamSpec("increment_nm", DEFAULT_INCREMENT_NM, "float", "nm", "desired increment Δg_d per layer (flat film)"),
    ParamSpec("max_scan_abs_nm", 1e6, "float", "nm",
              "largest plausible |height| in a scan (1 mm); a scan beyond it is refused, not learned from"),
)
#: A controller restored mid-job re-publishes its last map after this long unless a scan came first (s).
REPUBLISH_AFTER_RESTORE_S = 1.0
SPECS = LAW_SPECS + GRID_SPECS + KERNEL_SPECS + CALIBRATION_SPECS + JOB_SPECS
DESCRIPTION = """\
Between-layer SILC controller: learns from each topography scan (nm) and publishes the next
pulse-width map (µs) with NO-SILC, HO-SILC or SILC-MPC designed on the nominal kernel (the
grid, kernel and calibration parameters must match the printer's nominal ones).
Topics (relative): sub topography_scan, job_command; pub pulse_width_map, diagnostics."""


def design_options_from_values(values: dict[str, Any]) -> DesignOptions:
    """The :class:`DesignOptions` of the law parameters (explicit weights override the preset)."""
    explicit = any(values[k] is not None for k in ("q", "s", "r"))
    if not explicit and not values["preset"] and not values["algorithm"]:
        raise ParameterError("give a preset or an algorithm with weights q, s, r")
    try:
        return DesignOptions(preset=None if explicit else (values["preset"] or None),
                             algorithm=values["algorithm"] or None, q=values["q"], s=values["s"], r=values["r"],
                             terminal=None if values["terminal"] < 0 else values["terminal"],
                             n_mpc=values["n_mpc"] or None)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def design_from_values(values: dict[str, Any], config: Any, reference: Any) -> ControllerDesign:
    """The controller design of the law parameters, for the printer's calibration and the job's reference."""
    options = design_options_from_values(values)
    try:
        return build_design(options, calibration=config.calibration, reference=reference)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


class ControllerNode(JobNodeMixin, Node):
    """ROS shell over :class:`~silc_ros.loop.controller.LayerController` (one job at a time)."""

    role = "controller"

    def __init__(self, context: Any = None, node_name: str = "controller_node") -> None:
        super().__init__(node_name, context=context)
        values = declare_parameters(self, SPECS)
        self.config = printer_config_from_values(values)
        try:
            self.reference = flat_film(self.config.shape, values["increment_nm"])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.design = design_from_values(values, self.config, self.reference)
        first = values["first_pulse_width_us"]
        self.first_pulse_width_us = preprint_pulse_width_us(self.config, values["increment_nm"]) if first < 0 \
            else first
        self.law = design_law(self.design, self.config)   # designed once; each job gets a fresh controller
        self.run_to_run = self.config.run_to_run
        self.state_dir = values["state_dir"]
        self.max_scan_abs_nm = values["max_scan_abs_nm"]
        if self.max_scan_abs_nm <= 0:
            raise ParameterError(f"max_scan_abs_nm must be positive, got {self.max_scan_abs_nm!r}")
        self._fingerprint = json.dumps({"design": self.design.as_dict(), "printer": self.config.as_dict(),
                                        "first": self.first_pulse_width_us,
                                        "increment_nm": values["increment_nm"]}, sort_keys=True)
        self.job_id: str | None = None
        self.layers = 0
        self.controller = None
        self.last_map: tuple[int, np.ndarray] | None = None   # (layer it prints, map)
        self.last_update: dict[str, Any] | None = None
        self._early_scan: Any = None
        self._republish_at: float | None = None
        qos = ri.data_qos()
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Float32MultiArray, String
        self.map_pub = self.create_publisher(Float32MultiArray, ri.PULSE_WIDTH_MAP, qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, ri.DIAGNOSTICS, qos)
        self.start_ready_announcements({ri.PULSE_WIDTH_MAP: self.map_pub, ri.DIAGNOSTICS: self.diag_pub})
        self.create_subscription(Float32MultiArray, ri.TOPOGRAPHY_SCAN, self.on_scan, qos)
        self.create_subscription(String, ri.JOB_COMMAND, self.on_command, ri.command_qos())
        self.create_timer(0.1, self._republish_after_restore)
        self.get_logger().info(f"controller ready: {self.design.label or self.design.algorithm}, grid "
                               f"{self.config.rows}x{self.config.cols}, first pulse {self.first_pulse_width_us:.6g} µs")
        job = startup_job(values)
        if job is not None:
            self.layers = job[1]
            self.activate(job[0])

    def refuse(self, what: str, reason: str, layer: Any = "?", level: int = ri.ERROR) -> None:
        text = f"ignored {what}: {reason} (job {self.job_id or '-'})"
        # one call site per severity: rclpy refuses a severity change at the same call site
        if level >= ri.ERROR:
            self.get_logger().error(text)
        else:
            self.get_logger().warning(text)
        self._diag(level, ri.DIAG_CONTROLLER_INPUT, f"ignored {what}: {reason}", job=self.job_id or "", layer=layer,
                   reason=reason)

    def activate(self, job_id: str) -> bool:
        """Make ``job_id`` active: restore its checkpoint if there is one, else wait for its substrate scan."""
        ok, state = self.load_job_state(job_id)
        if not ok:
            return False
        if isinstance(self.law, StatefulLaw):
            self.law.reset()                                # no warm start carried over from another job
        controller = build_controller(self.design, self.config, self.reference, self.first_pulse_width_us, self.law)
        last_map = last_update = None
        if state is not None:
            try:
                controller.restore(int(scalar(state, "layer")), state["input_um"], state["previous_scan_nm"])
                if "warm_horizon_um" in state and isinstance(controller.law, StatefulLaw):
                    controller.law.restore_warm_start({"horizon_um": state["warm_horizon_um"],
                                                       "dual": state["warm_dual"]})
                last_map = (int(scalar(state, "map_layer")), np.asarray(state["map_us"], dtype=np.float32))
                if "last_update_json" in state:
                    last_update = json.loads(str(scalar(state, "last_update_json"))) or None
            except (KeyError, ValueError) as exc:
                self.refuse(f"job {job_id}", f"checkpoint {self._state_file(job_id)} is unusable: {exc}")
                return False
            self.get_logger().info(f"job {job_id}: restored its checkpoint after layer {controller.layer}")
            # nobody re-sends a scan to a restarted controller: offer the map it last computed (idempotent)
            self._republish_at = time.monotonic() + REPUBLISH_AFTER_RESTORE_S
        self.job_id, self.controller, self.last_map, self.last_update = job_id, controller, last_map, last_update
        return True

    def _republish_after_restore(self) -> None:
        if self._republish_at is None or time.monotonic() < self._republish_at or self.job_id is None:
            return
        if self.map_pub.get_subscription_count() >= 1 or time.monotonic() >= self._republish_at + 5.0:
            self._republish_at = None
            if self.last_map is not None:
                self.get_logger().info(f"job {self.job_id}: re-publishing the map of layer {self.last_map[0]} "
                                       "after the restore")
                self._publish_map()

    def stop_job(self) -> None:
        self.job_id, self.controller, self.last_map, self._republish_at = None, None, None, None

    def handle_command(self, cmd: ri.JobCommand) -> None:
        if abs(cmd.increment_nm - float(self.reference.increment_nm.flat[0])) > 1e-9 or \
                cmd.run_to_run != self.run_to_run:
            self.refuse(f"job {cmd.job_id}", "the job's increment_nm/run_to_run differ from this controller's")
            return
        if cmd.job_id != self.job_id and not self.activate(cmd.job_id):
            return
        self.layers = cmd.layers
        early, self._early_scan = self._early_scan, None
        if early is not None and early.layout.dim and early.layout.dim[0].label.startswith(f"job={self.job_id};"):
            self.on_scan(early)

    def _checkpoint(self) -> None:
        path = self._state_file(self.job_id)
        if path is None:
            return
        state = self.controller.state()
        extra = {}
        warm = self.controller.law.warm_start_state() if isinstance(self.controller.law, StatefulLaw) else None
        if warm is not None:   # constrained SILC-MPC: without its warm start a restart is not bit-identical
            extra = {"warm_horizon_um": warm["horizon_um"], "warm_dual": warm["dual"]}
        save_state(path, job_id=self.job_id, layer=state["layer"], input_um=state["input_um"],
                   previous_scan_nm=state["previous_scan_nm"], map_layer=self.last_map[0], map_us=self.last_map[1],
                   last_update_json=json.dumps(self.last_update), config_json=self._fingerprint, **extra)

    def _publish_map(self) -> None:
        layer, pulse = self.last_map
        if layer <= self.layers:
            self.map_pub.publish(ri.grid_to_msg(pulse, self.job_id, layer))

    @guarded
    def on_scan(self, msg: Any) -> None:
        self.touch()
        try:
            grid = ri.msg_to_grid(msg, self.config.shape)
        except ValueError as exc:
            self.refuse("scan", f"bad layout: {exc}")
            return
        n, what = grid.layer, f"scan of job {grid.job_id} layer {grid.layer}"
        finite = np.isfinite(grid.array)
        if not finite.all():
            self.refuse(what, f"{int(finite.size - finite.sum())} NaN/Inf values", n)
            return
        peak = float(np.max(np.abs(grid.array)))
        if peak > self.max_scan_abs_nm:
            self.refuse(what, f"|height| {peak:.6g} nm beyond the plausible {self.max_scan_abs_nm:g} nm", n)
            return
        if grid.job_id == self.job_id:
            self._republish_at = None     # the printer answered: the chain continues by itself
        if self.job_id is None or grid.job_id != self.job_id:
            # kept: the substrate scan can overtake the job command that starts the job
            self._early_scan = msg
            self.refuse(what, f"not the active job ({self.job_id or 'none'})", n, level=ri.WARN)
            return
        ctl = self.controller
        started = ctl.input_um is not None
        try:
            if not started:
                if n != 0:
                    self.refuse(what, "the job starts with the substrate scan (layer 0)", n)
                    return
                self.last_map = (1, ctl.start(grid.array))
                self._checkpoint()
                self._publish_map()
                return
            if n == ctl.layer:
                self.get_logger().debug(f"duplicate {what}: re-publishing the map of layer {self.last_map[0]}")
                self._publish_map()
                if self.last_update is not None:
                    self._diag(ri.OK, ri.DIAG_CONTROLLER_UPDATE, f"re-published update after layer {n}",
                               **self.last_update)
                return
            if n < ctl.layer:
                self.refuse(what, f"stale: already learned from layer {ctl.layer}", n, level=ri.WARN)
                return
            if n > ctl.layer + 1:
                self.refuse(what, f"from the future: the next scan is layer {ctl.layer + 1}", n)
                return
            pulse, info = ctl.update(grid.array)
        except ValueError as exc:
            self.refuse(what, str(exc), n)
            return
        self.last_map = (n + 1, pulse)
        self.last_update = {"job": self.job_id, "layer": n, "next_layer": n + 1, "update_ms": info.update_ms,
                            "saturated_fraction": info.saturated_fraction}
        self._checkpoint()
        self._publish_map()
        self._diag(ri.OK, ri.DIAG_CONTROLLER_UPDATE, f"update after layer {n}", **self.last_update)


def main(argv: list[str] | None = None) -> int:
    return node_main("controller_node", DESCRIPTION, SPECS, ControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
