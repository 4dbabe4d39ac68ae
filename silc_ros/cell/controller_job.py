"""The controller's job protocol: learn once from every layer's scan, answer with the next map (no ROS, no clock).

:class:`ControllerJob` wraps a :class:`~silc_ros.loop.controller.LayerController`:

* the substrate scan (layer 0) of the active job starts it and is answered with
  the layer-1 map; the scan of layer ``n`` is answered with the map of layer
  ``n + 1`` (none beyond the job's layer count; the update still runs so its
  ``update_ms`` is reported);
* a **duplicate** scan (the layer last learned from) is not learned from again:
  the map already computed for it, and its update report, are re-published;
  **stale** scans are ignored (WARN), scans **from the future** refused; a scan
  that is not plausible (wrong size, NaN/Inf, ``|height|`` beyond
  ``max_scan_abs_nm``) is refused and never learned from;
* a scan of a job not (yet) active is kept: the substrate scan can overtake the
  job command that starts the job (logged at INFO, it is the normal start);
* a controller that **follows the scans** (``follow_scans``: standalone, no job
  given) and has no active job takes the job of a substrate scan (layer 0) from
  its identity label, with an unknown layer count (it answers every scan); a
  later scan of a job it does not have is refused, once per job with one line
  saying what is missing (the substrate scan, or the job);
* after every update the learning state is checkpointed (before the map goes
  out); a controller restored mid-job re-offers its last map once a map reader
  is matched (``tick``), unless a scan of its job reached it first;
* **checkpoint lost** (deleted or unreadable): with a ``history`` (the job's
  recorded scans and maps, read from its bag) the state is rebuilt by replaying
  the recorded scans through the same :class:`LayerController`, every rebuilt map
  checked against the recorded one; the job continues with the maps an
  uninterrupted run computes.
* a **campaign** controller (``memory``: a :class:`~silc_ros.cell.campaign.BuildMemory`)
  takes only the builds of a campaign (job commands with ``campaign``/``build``); every
  checkpoint holds the build-to-build memory too, and a build starts from the memory in
  the checkpoint of the previous build's last layer (build 0: the memory before any
  build), so every build's maps are those of an uninterrupted campaign.

Every method returns the outputs of :mod:`silc_ros.cell.events`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from ..laws.presets import ControllerDesign
from ..laws.protocols import StatefulLaw, UpdateLaw
from ..loop.controller import LayerController
from ..loop.simulator import build_controller
from ..model.plant import PrinterConfig
from ..model.references import Reference
from .auth import UNSIGNED, CellKey
from .campaign import BuildMemory, previous_build_state
from .durable_state import scalar
from .events import INFO, Diag, Log, MapOut, Output, StateStore, refusal
from .messages import (
    DIAG_CONTROLLER_INPUT,
    DIAG_CONTROLLER_JOB,
    DIAG_CONTROLLER_UPDATE,
    ERROR,
    OK,
    WARN,
    GridMessage,
    JobCommand,
)
from .printer_job import IDLE_READY_S, ready_status
from .scans import check_scan

#: A controller restored mid-job re-publishes its last map this long after the restore unless a scan came first (s).
REPUBLISH_AFTER_RESTORE_S = 1.0
#: ... and at the latest this much later even if no map reader is matched (s).
REPUBLISH_LIMIT_S = 5.0


@dataclass(frozen=True)
class JobHistory:
    """What the job's bag holds: the first recorded scan and map of every layer."""

    scans: Mapping[int, np.ndarray]
    maps: Mapping[int, np.ndarray]


#: ``history(job_id)``: the recorded scans and maps of the job, or ``None`` when there is no record.
HistorySource = Callable[[str], "JobHistory | None"]


class ControllerJob:
    """Controller protocol for one process lifetime (rebuild it on the same store to "restart").

    Parameters
    ----------
    design, config, reference, first_pulse_width_us, law
        The controller (see :func:`~silc_ros.loop.simulator.build_controller`); ``law``
        is designed once and reset for every job.
    fingerprint : str
        Canonical JSON of the configuration; a checkpoint written with another is refused.
    store : StateStore, optional
        Durable state of the role.
    history : callable, optional
        ``history(job_id) -> JobHistory | None``, used to rebuild a lost checkpoint.
    max_scan_abs_nm : float
        Largest plausible ``|height|`` of a scan (nm).
    increment_nm : float, optional
        The job's increment per layer at full scale (nm), checked against every job command
        (default: the reference's largest increment).
    follow_scans : bool
        Without an active job, take the job of a substrate scan (see the module docstring).
    memory : BuildMemory, optional
        The build-to-build memory of a campaign controller (``design`` is then the
        :class:`~silc_ros.loop.campaign.CampaignLaw` and ``law`` its law).
    key : CellKey, optional
        The cell run's key: scans and job commands without its tag are refused (foreign publishers).
    """

    role = "controller"

    def __init__(self, design: ControllerDesign, config: PrinterConfig, reference: Reference,
                 first_pulse_width_us: float | np.ndarray, law: UpdateLaw, *, fingerprint: str,
                 store: StateStore | None = None, history: HistorySource | None = None,
                 max_scan_abs_nm: float = 1e6, increment_nm: float | None = None,
                 follow_scans: bool = False, memory: BuildMemory | None = None,
                 key: CellKey | None = None) -> None:
        if not max_scan_abs_nm > 0:
            raise ValueError(f"max_scan_abs_nm must be positive, got {max_scan_abs_nm!r}")
        self.design, self.config, self.reference = design, config, reference
        self.first_pulse_width_us, self.law = first_pulse_width_us, law
        self.fingerprint, self.store, self.history = fingerprint, store, history
        self.max_scan_abs_nm = float(max_scan_abs_nm)
        self.increment_nm = float(np.max(reference.increment_nm) if increment_nm is None else increment_nm)
        self.follow_scans = bool(follow_scans)
        self.told_missing: set[str] = set()
        self.key = key
        self.memory = memory
        self.campaign, self.build = "", 0          # of the active job (a build of a campaign)
        self.job_id: str | None = None
        self.layers = 0
        self.controller: LayerController | None = None
        self.last_map: tuple[int, np.ndarray] | None = None   # (layer it prints, map)
        self.last_update: dict[str, Any] | None = None
        self.early_scan: GridMessage | None = None
        self.republish_at: float | None = None
        #: Whether the last map of a state rebuilt from the bag is in the bag (was published once).
        self.rebuilt_map_published = False
        self.last_activity = -float("inf")
        self.accepting = True

    def _refuse(self, what: str, reason: str, layer: Any = "?", level: int = ERROR) -> list[Output]:
        return refusal(DIAG_CONTROLLER_INPUT, what, reason, level=level, verb="ignored",
                       log_suffix=f" (job {self.job_id or '-'})", job=self.job_id or "", layer=layer)

    # -- job ---------------------------------------------------------------------------------
    def _controller(self, first_pulse_width_us: float | np.ndarray) -> LayerController:
        if isinstance(self.law, StatefulLaw):
            self.law.reset()                              # no warm start carried over from another job
        return build_controller(self.design, self.config, self.reference, first_pulse_width_us, self.law)

    def _fresh(self) -> LayerController:
        """A controller at the start of the active job (a campaign's build: ``ValueError`` without its memory)."""
        if self.memory is None:
            return self._controller(self.first_pulse_width_us)
        previous = previous_build_state(self.memory, self.store, self.campaign, self.build, self.fingerprint)
        first = self.memory.begin_build(previous)         # the learner at the start of the build (resets the law)
        return self._controller(first)

    def _restore(self, job_id: str, state: dict) -> tuple[LayerController, list[Output]]:
        controller = self._controller(self.first_pulse_width_us)
        if self.memory is not None:
            if (str(scalar(state, "campaign")), int(scalar(state, "build"))) != (self.campaign, self.build):
                raise ValueError(f"it is the checkpoint of build {int(scalar(state, 'build')) + 1} of campaign "
                                 f"{str(scalar(state, 'campaign'))!r}")
            self.memory.restore(state)
        controller.restore(int(scalar(state, "layer")), state["input_um"], state["previous_scan_nm"])
        if "warm_horizon_um" in state and isinstance(controller.law, StatefulLaw):
            controller.law.restore_warm_start({"horizon_um": state["warm_horizon_um"], "dual": state["warm_dual"]})
        self.last_map = (int(scalar(state, "map_layer")), np.asarray(state["map_us"], dtype=np.float32))
        self.last_update = json.loads(str(scalar(state, "last_update_json"))) if "last_update_json" in state \
            else None
        return controller, [Log(INFO, f"job {job_id}: restored its checkpoint after layer {controller.layer}")]

    def rebuild(self, job_id: str) -> tuple[LayerController | None, list[Output]]:
        """Replay the job's recorded scans (its bag) through a fresh controller; ``None`` if there are none.

        Every map the replay computes is compared with the recorded map of the same layer;
        the replay stops before the first disagreement (never expected: the law is deterministic).
        """
        record = self.history(job_id) if self.history is not None else None
        if record is None or 0 not in record.scans:
            return None, []
        controller = self._fresh()
        last_map, last_update = (1, controller.start(record.scans[0])), None
        while True:
            recorded = record.maps.get(last_map[0])
            if recorded is not None and not np.array_equal(last_map[1], recorded):
                return None, [Log("error", f"job {job_id}: the map of layer {last_map[0]} rebuilt from the bag "
                                           "differs from the recorded one; not rebuilding")]
            layer = controller.layer + 1
            if layer not in record.scans:
                break
            pulse, info = controller.update(record.scans[layer])
            last_map = (layer + 1, pulse)
            last_update = {"job": job_id, "layer": layer, "next_layer": layer + 1, "update_ms": info.update_ms,
                           "saturated_fraction": info.saturated_fraction}
        self.last_map, self.last_update = last_map, last_update
        # a rebuilt map the bag does not hold yet was never seen: its scan may still be on its way to this
        # controller (a slow start reads scan 0 back from the bag before DDS delivers it), so it is not offered
        self.rebuilt_map_published = last_map[0] in record.maps
        return controller, [
            Log(INFO, f"job {job_id}: rebuilt the learning state from the bag's scans of layers 0..{controller.layer} "
                      f"({len(record.maps)} recorded maps checked)"),
            Diag(OK, DIAG_CONTROLLER_JOB, f"job {job_id}: state rebuilt from the bag after layer {controller.layer}",
                 {"job": job_id, "layer": controller.layer, "rebuilt": True})]

    def activate(self, job_id: str, now: float, campaign: str = "", build: int = 0) -> tuple[bool, list[Output]]:
        """Make ``job_id`` active: restore its checkpoint, else rebuild it from the bag, else wait for layer 0.

        ``campaign``, ``build``: the job is that build of that campaign (a campaign controller's jobs).
        """
        if (self.memory is not None) != bool(campaign):
            return False, self._refuse(f"job {job_id}", "this controller learns across builds (b2b_model) and takes "
                                       "only the builds of a campaign, from job_command" if self.memory is not None
                                       else f"it is build {build + 1} of campaign {campaign}, and this controller has "
                                       "no build-to-build learner (b2b_model)")
        self.campaign, self.build = campaign, build
        try:
            return self._activate(job_id, now)
        except ValueError as exc:
            return False, self._refuse(f"job {job_id}", str(exc))

    def _activate(self, job_id: str, now: float) -> tuple[bool, list[Output]]:
        out: list[Output] = []
        state, problem = None, ""
        if self.store is not None:
            try:
                state = self.store.load(job_id)
            except ValueError as exc:
                problem = str(exc)
            if state is not None and (str(scalar(state, "config_json")) != self.fingerprint
                                      or str(scalar(state, "job_id")) != job_id):
                return False, self._refuse(f"job {job_id}", f"checkpoint {self.store.where(job_id)} was written "
                                           "with another configuration or job")
        self.last_map = self.last_update = None
        self.rebuilt_map_published = False
        controller, restored = None, False
        if state is not None:
            try:
                controller, more = self._restore(job_id, state)
                restored = True
                out += more
            except (KeyError, ValueError) as exc:
                problem = f"checkpoint {self.store.where(job_id)} is unusable: {exc}"
        if controller is None:
            controller, more = self.rebuild(job_id)
            if problem and controller is None:
                return False, self._refuse(f"job {job_id}", problem + " and there is no recorded history of it")
            if problem:
                out.insert(0, Log("warn", f"job {job_id}: {problem}; rebuilding from the bag"))
            out += more
            if controller is None:
                controller = self._fresh()
            elif self.store is not None:
                self.job_id, self.controller = job_id, controller
                self._checkpoint()
        if (controller.layer > 0 or self.last_map is not None) and (restored or self.rebuilt_map_published):
            # nobody re-sends a scan to a restarted controller: offer the map it last computed (idempotent);
            # a rebuilt map that was never published waits for its scan (or the supervisor's re-publication request)
            self.republish_at = now + REPUBLISH_AFTER_RESTORE_S
        self.job_id, self.controller = job_id, controller
        return True, out

    def start_job(self, job_id: str, layers: int, now: float) -> list[Output]:
        """Activate ``job_id`` without a supervisor (``job_id``/``layers`` parameters)."""
        self.layers = layers
        return self.activate(job_id, now)[1]

    def on_command(self, cmd: JobCommand, now: float) -> list[Output]:
        if self.key is not None and not self.key.command_ok(cmd):
            return self._refuse(f"job command {cmd.command} of job {cmd.job_id}", UNSIGNED)
        if cmd.command == "stop":
            if cmd.job_id != self.job_id:
                return []
            self.job_id, self.controller, self.last_map, self.republish_at = None, None, None, None
            return [Log(INFO, f"job {cmd.job_id}: stopped")]
        if abs(cmd.increment_nm - self.increment_nm) > 1e-9 or cmd.run_to_run != self.config.run_to_run:
            return self._refuse(f"job {cmd.job_id}", "the job's increment_nm/run_to_run differ from this controller's")
        if self.memory is not None and cmd.campaign and cmd.layers != self.memory.layers:
            return self._refuse(f"job {cmd.job_id}", f"the builds of this controller's campaign have "
                                f"{self.memory.layers} layers (b2b_layers), the job {cmd.layers}")
        self.layers = cmd.layers
        out: list[Output] = []
        if cmd.job_id != self.job_id:
            ok, out = self.activate(cmd.job_id, now, cmd.campaign, cmd.build)
            if not ok:
                return out
        early, self.early_scan = self.early_scan, None
        if early is not None and early.job_id == self.job_id:
            out += self.on_scan(early, now)
        return out

    def _checkpoint(self) -> None:
        if self.store is None:
            return
        state = self.controller.state()
        extra = {}
        warm = self.controller.law.warm_start_state() if isinstance(self.controller.law, StatefulLaw) else None
        if warm is not None:   # constrained SILC-MPC: without its warm start a restart is not bit-identical
            extra = {"warm_horizon_um": warm["horizon_um"], "warm_dual": warm["dual"]}
        if self.memory is not None:    # a campaign: the build-to-build memory, at this layer of this build
            extra.update(self.memory.state(), campaign=self.campaign, build=self.build)
        self.store.save(self.job_id, {
            "job_id": self.job_id, "layer": state["layer"], "input_um": state["input_um"],
            "previous_scan_nm": state["previous_scan_nm"], "map_layer": self.last_map[0], "map_us": self.last_map[1],
            "last_update_json": json.dumps(self.last_update), "config_json": self.fingerprint, **extra})

    def _map(self) -> list[Output]:
        layer, pulse = self.last_map
        # layers 0: a job followed from its scans, layer count unknown (every scan is answered)
        return [MapOut(self.job_id, layer, pulse)] if not self.layers or layer <= self.layers else []

    def on_bad_command(self, reason: str) -> list[Output]:
        """A job command that cannot be parsed."""
        return self._refuse("job command", reason)

    # -- scans -------------------------------------------------------------------------------
    def on_bad_scan(self, reason: str, now: float) -> list[Output]:
        return self._refuse("scan", f"bad layout: {reason}")

    def on_scan(self, grid: GridMessage, now: float) -> list[Output]:
        n, what = grid.layer, f"scan of job {grid.job_id} layer {grid.layer}"
        if self.key is not None and not self.key.grid_ok(grid):
            return self._refuse(what, UNSIGNED, n)
        self.last_activity = now
        if not self.accepting:
            return [Log(INFO, f"ignored {what}: the controller is inactive (lifecycle)")]
        problem = check_scan(grid.array, self.config.shape, self.max_scan_abs_nm)
        if problem:
            return self._refuse(what, problem, n)
        if self.follow_scans and self.job_id is None:
            followed = self._follow(grid, now)
            if followed is not None:
                return followed
        if self.job_id is None or grid.job_id != self.job_id:
            # kept: the substrate scan can overtake the job command that starts the job
            self.early_scan = grid
            if self.job_id is None:
                return [Log(INFO, f"kept {what} until its job starts (no active job yet)")]
            return self._refuse(what, f"not the active job ({self.job_id})", n, level=WARN)
        self.republish_at = None       # the printer answered: the chain continues by itself
        ctl = self.controller
        if ctl.input_um is None:
            if n != 0:
                rebuilt = self._rebuild_for(n)
                if rebuilt is None:
                    return self._refuse(what, "the job starts with the substrate scan (layer 0)", n)
                return rebuilt + self.on_scan(grid, now)
            self.last_map = (1, ctl.start(grid.array))
            self._checkpoint()
            return self._map()
        if n == ctl.layer:
            out = [Log("debug", f"duplicate {what}: re-publishing the map of layer {self.last_map[0]}")] + self._map()
            if self.last_update is not None:
                out.append(Diag(OK, DIAG_CONTROLLER_UPDATE, f"re-published update after layer {n}", self.last_update))
            return out
        if n < ctl.layer:
            return self._refuse(what, f"stale: already learned from layer {ctl.layer}", n, level=WARN)
        if n > ctl.layer + 1:
            rebuilt = self._rebuild_for(n)
            if rebuilt is None:
                return self._refuse(what, f"from the future: the next scan is layer {ctl.layer + 1}", n)
            return rebuilt + self.on_scan(grid, now)
        pulse, info = ctl.update(grid.array)
        self.last_map = (n + 1, pulse)
        self.last_update = {"job": self.job_id, "layer": n, "next_layer": n + 1, "update_ms": info.update_ms,
                            "saturated_fraction": info.saturated_fraction}
        self._checkpoint()
        return self._map() + [Diag(OK, DIAG_CONTROLLER_UPDATE, f"update after layer {n}", self.last_update)]

    def _follow(self, grid: GridMessage, now: float) -> list[Output] | None:
        """No active job, following the scans: take the job of a substrate scan, or say what is missing."""
        what = f"scan of job {grid.job_id} layer {grid.layer}"
        if grid.layer != 0:
            if grid.job_id in self.told_missing:
                return [Log("debug", f"ignored {what}: no active job")]
            self.told_missing.add(grid.job_id)
            return self._refuse(what, f"no active job, and job {grid.job_id} starts with its substrate scan "
                                      "(layer 0), which this controller has not seen: play the bag from its start "
                                      "(msg-tools play BAG --topics .../topography_scan), or give the job "
                                      f"(-p job_id:={grid.job_id} -p layers:=L, or play .../job_command too)",
                                grid.layer, level=WARN)
        ok, out = self.activate(grid.job_id, now)
        if not ok:
            return out
        self.layers = 0
        return out + [Log(INFO, f"job {grid.job_id}: followed from its substrate scan (no job command); "
                                "answering every scan, the layer count is unknown (-p layers:=L or "
                                "job_command sets it)")] + self.on_scan(grid, now)

    def _rebuild_for(self, n: int) -> list[Output] | None:
        """A scan beyond what this controller knows: rebuild from the bag if it now reaches layer ``n - 1``."""
        known = self.controller.layer if self.controller.input_um is not None else -1
        controller, out = self.rebuild(self.job_id)
        if controller is None or controller.layer < n - 1 or controller.layer <= known:
            return None
        self.controller = controller
        self._checkpoint()
        return out

    # -- time --------------------------------------------------------------------------------
    def tick(self, now: float, *, matched: bool = True) -> list[Output]:
        """Re-offer the last map of a restored controller (``matched``: a map reader exists)."""
        if self.republish_at is None or self.job_id is None or now < self.republish_at:
            return []
        if not (matched or now >= self.republish_at + REPUBLISH_LIMIT_S):
            return []
        self.republish_at = None
        if self.last_map is None:
            return []
        return [Log(INFO, f"job {self.job_id}: re-publishing the map of layer {self.last_map[0]} after the restore")] \
            + self._map()

    def announce(self, now: float, counts: Mapping[str, int]) -> list[Output]:
        """``controller/ready`` while idle (the supervisor's start and restart gate)."""
        if self.job_id is None or now - self.last_activity >= IDLE_READY_S:
            return [ready_status(self.role, self.job_id, counts)]
        return []
