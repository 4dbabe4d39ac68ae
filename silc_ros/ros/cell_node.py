"""What the printer and controller nodes share: a managed (lifecycle) node over a job protocol of ``silc_ros.cell``.

Lifecycle (``rclpy.lifecycle``, services ``~/change_state``, ``~/get_state``, ...):

* **configure** validates the parameter values and builds the protocol
  (printer / law design); a bad value fails the transition with one ERROR line
  and an ERROR ``<role>/lifecycle`` diagnostic naming it;
* **activate** subscribes to the data and job commands (transient-local: the job
  in force arrives) and starts the timers: the node accepts maps / scans of the
  active job;
* **deactivate** unsubscribes and stops the timers: the layer in progress is
  finished (printing is atomic within one callback), nothing new is accepted;
* **cleanup** / **shutdown** release the protocol and the publishers;
  **on_error** logs the reason and releases everything;
* a request on ``~/change_state`` for a transition that is not valid in the
  current state (by id or by label) is answered at once with ``success: false``
  and one WARN line naming the valid ones (rclpy's own handler raises inside the
  service callback, so a caller such as ``ros2 service call`` never gets an answer).

The adapter decodes messages, calls the protocol, and publishes / logs /
diagnoses what it returns (:meth:`CellNode.emit`). Every subscription callback is
guarded: an unexpected exception is one ERROR line and diagnostic, never an exit.
"""
from __future__ import annotations

import functools
import os
import time
from typing import Any, Callable, Sequence

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from ..cell.auth import CellKey
from ..cell.durable_state import FileStore
from ..cell.events import Diag, Log, MapOut, ScanOut, Throttle
from ..cell.messages import ERROR
from . import interface as ri
from .params import (
    AUTOSTART_SPEC,
    ParameterError,
    ParamSpec,
    declare_parameters,
    live_parameter_callback,
    set_log_level,
)


def guarded(callback: Callable[..., None]) -> Callable[..., None]:
    """Wrap a node callback so an unexpected exception is one ERROR line and diagnostic, never fatal."""
    @functools.wraps(callback)
    def wrapper(self: Any, *args: Any) -> None:
        try:
            callback(self, *args)
        except Exception as exc:  # noqa: BLE001 - a node of the cell must not die on one message
            self.get_logger().error(f"internal error in {callback.__name__}: {exc!r}")
            self.diagnose(Diag(ERROR, f"{self.role}/input", f"refused message on {callback.__name__}: "
                               f"internal error {exc!r}", {"reason": repr(exc)}))
    return wrapper


class CellNode(LifecycleNode):
    """Lifecycle shell of one job protocol; subclasses set ``role`` and implement the ``_build``/``_io`` hooks."""

    role = ""
    specs: Sequence[ParamSpec] = ()

    def __init__(self, node_name: str, context: Any = None) -> None:
        super().__init__(node_name, context=context)
        self.param_values = declare_parameters(self, self.specs)
        set_log_level(self, self.param_values.get("log_level", ""))
        try:
            self.key = CellKey.from_env()       # silc-cell's run key: sign what we send, refuse the unsigned
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.diag_pub = self.create_publisher(self._types()["diag"], ri.DIAGNOSTICS, ri.data_qos())
        self.job: Any = None
        self.throttle = Throttle()
        self.transition_error = ""
        self._subscriptions_io: list[Any] = []
        self._timers_io: list[Any] = []
        self.add_on_set_parameters_callback(live_parameter_callback(self, self.specs, self._apply_live,
                                                                    self._fixed_now))
        self._change_state = self._service_change_state.callback
        self._service_change_state.callback = self._on_change_state

    @staticmethod
    def _types() -> dict[str, type]:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import Image
        from std_msgs.msg import Float32MultiArray, String
        return {"grid": Float32MultiArray, "image": Image, "diag": DiagnosticArray, "command": String}

    # -- parameters --------------------------------------------------------------------------
    def _fixed_now(self) -> str:
        state = self._state_machine.current_state[1]
        return "" if state == "unconfigured" else f"while {self.get_name()} is {state} (cleanup first)"

    def _apply_live(self, name: str, value: Any) -> str:
        if name == "log_level":
            return set_log_level(self, value)
        return self.apply_live(name, value)

    def apply_live(self, name: str, value: Any) -> str:
        """Apply a live parameter other than ``log_level`` (``""`` or the reason it is refused)."""
        return ""

    # -- output ------------------------------------------------------------------------------
    def store(self) -> FileStore | None:
        state_dir = self.param_values["state_dir"]
        return FileStore(state_dir, self.role) if state_dir else None

    def diagnose(self, diag: Diag) -> None:
        ri.publish_status(self, self.diag_pub, diag.level, diag.name, diag.message, cell_key=self.key, **diag.values)

    def log(self, entry: Log) -> None:
        # one call site per severity: rclpy refuses a severity change at the same call site
        logger = self.get_logger()
        if entry.level == "error":
            logger.error(entry.text)
        elif entry.level == "warn":
            logger.warning(entry.text)
        elif entry.level == "info":
            logger.info(entry.text)
        else:
            logger.debug(entry.text)

    def emit(self, outputs: list) -> None:
        """Publish, log and diagnose what the protocol returned, in order (refusals throttled under a flood)."""
        for out in self.throttle.filter(outputs, self.now()):
            if isinstance(out, Log):
                self.log(out)
            elif isinstance(out, Diag):
                self.diagnose(out)
            elif isinstance(out, ScanOut):
                self.publish_scan(out)
            elif isinstance(out, MapOut):
                self.publish_map(out)
            else:  # pragma: no cover - programming error
                raise TypeError(f"{self.role} protocol returned {out!r}")

    def publish_scan(self, out: ScanOut) -> None:  # pragma: no cover - printer only
        raise TypeError("this node publishes no scans")

    def publish_map(self, out: MapOut) -> None:  # pragma: no cover - controller only
        raise TypeError("this node publishes no maps")

    @staticmethod
    def now() -> float:
        return time.monotonic()

    # -- lifecycle ---------------------------------------------------------------------------
    def _on_change_state(self, request: Any, response: Any) -> Any:
        """``~/change_state``: rclpy's handler for a transition valid in the current state, else an answer now."""
        valid = {label: tid for tid, label, *_ in self._state_machine.available_transitions}
        wanted = request.transition.label
        if (wanted not in valid) if wanted else (request.transition.id not in valid.values()):
            state = self._state_machine.current_state[1]
            asked = f"'{wanted}'" if wanted else f"id {request.transition.id}"
            offered = ", ".join(f"{label} [{tid}]" for label, tid in valid.items()) or "none"
            self.get_logger().warning(f"change_state: transition {asked} is not valid in state {state} "
                                      f"(valid: {offered}); refused")
            response.success = False
            return response
        return self._change_state(request, response)

    def _failed(self, transition: str, reason: str) -> TransitionCallbackReturn:
        self.transition_error = reason
        self.get_logger().error(f"{transition} failed: {reason}")
        self.diagnose(Diag(ERROR, f"{self.role}/lifecycle", f"{self.get_name()}: {transition} failed: {reason}",
                           {"transition": transition, "reason": reason}))
        return TransitionCallbackReturn.FAILURE

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.job = self.build_job()
        except (ParameterError, ValueError) as exc:
            return self._failed("configure", str(exc))
        self.create_io()
        self.transition_error = ""
        self.get_logger().info(f"configured: {self.describe()}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.job.accepting = True
        self._subscriptions_io = self.subscribe()
        self._timers_io = self.start_timers()
        job_id, layers = self.param_values["job_id"], self.param_values["layers"]
        result = super().on_activate(state)     # activates the lifecycle publishers
        if job_id and self.job.job_id is None:
            self.emit(self.job.start_job(job_id, layers, self.now()))
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.job is not None:
            self.job.accepting = False
        self._release_io()
        return super().on_deactivate(state)

    def _release_io(self) -> None:
        for sub in self._subscriptions_io:
            self.destroy_subscription(sub)
        for timer in self._timers_io:
            self.destroy_timer(timer)
        self._subscriptions_io, self._timers_io = [], []

    def _release(self) -> None:
        self._release_io()
        self.destroy_io()
        self.job = None

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error(f"error in state {state.label}: {self.transition_error or 'see the log above'}; "
                                "released everything (unconfigured)")
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def autostart_transitions(self) -> None:
        """Standalone use (``autostart``): configure and activate now; a bad value is a :class:`ParameterError`."""
        if not self.param_values["autostart"]:
            self.get_logger().info("waiting for a lifecycle manager (autostart false)")
            return
        from lifecycle_msgs.msg import State
        self.trigger_configure()
        if self._state_machine.current_state[0] != State.PRIMARY_STATE_INACTIVE:
            raise ParameterError(self.transition_error or "configure failed")
        self.trigger_activate()

    # -- hooks -------------------------------------------------------------------------------
    def build_job(self) -> Any:
        raise NotImplementedError

    def describe(self) -> str:
        return ""

    def create_io(self) -> None:
        """Create the data publishers (lifecycle publishers) after ``configure``."""

    def destroy_io(self) -> None:
        """Destroy what :meth:`create_io` made."""

    def subscribe(self) -> list[Any]:
        return []

    def start_timers(self) -> list[Any]:
        return []

    def ready_timer(self, publishers: dict[str, Any], period_s: float = 0.2) -> Any:
        """While idle, announce ``<role>/ready`` with each writer's matched reader count (the start gate)."""
        def announce() -> None:
            counts = {topic.lstrip("/"): pub.get_subscription_count() for topic, pub in publishers.items()}
            self.emit(self.job.announce(self.now(), counts))
        return self.create_timer(period_s, announce)

    @property
    def pid(self) -> int:
        return os.getpid()


__all__ = ["AUTOSTART_SPEC", "CellNode", "guarded"]
