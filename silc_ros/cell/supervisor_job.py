"""The supervisor's job protocol: discovery gate, start, grant, pace, retry, time out, abort, pause (no ROS, no clock).

:class:`SupervisorJob` sequences one job:

1. **Managed nodes** (as a lifecycle manager does): every node of
   ``options.managed`` whose reported lifecycle state is ``unconfigured`` is
   asked to ``configure``, an ``inactive`` one to ``activate`` — at start-up and
   whenever a restarted node comes back; a node that fails a transition fails the
   job with its name.
2. **Discovery gate**: the job starts only when the printer and controller
   report ``<role>/ready`` with every writer matched to every reader it needs
   (recorders included) and ``job_command``/``diagnostics`` have their readers,
   then ``settle_s`` later; or it fails after ``discovery_timeout_s``.
3. ``start``; then for each layer ``n``: wait for its scan, the printer's
   diagnostic (``model_uncertainty``) and the controller's (``update_ms``);
   compute the metrics; grant ``n + 1`` no sooner than ``pace_s`` after the
   previous grant. A missing piece after the layer wait (``layer_timeout_s``, or
   :data:`LAYER_PERIOD_FACTOR` times the longest layer so far when that is longer:
   the job's own pace, so a loaded machine's slow layers extend the wait instead of
   drawing requests) gets a ``republish`` request (printing is idempotent), at most ``max_retries`` per
   layer, then the job aborts naming what is missing and which node vanished.
   With ``require_recorded`` (a recorder reports what it wrote, :meth:`on_recorded`)
   layer ``n`` completes only once the bag holds all of :meth:`bag_needs`: its
   scan and image, both diagnostics of it and the map of layer ``n + 1``. Samples
   are identified by their DDS key (source timestamp, publication sequence
   number), which the supervisor sees on the messages it receives itself, so a
   lagging recorder (or one that missed a restarted node's first messages) gets
   the same ``republish`` requests; a bag that cannot be completed fails the job,
   never ``done``.
4. ``stop`` and the summary.

Job control: :meth:`pause` (no new grant after the layer in progress; timeouts
suspended), :meth:`resume`, :meth:`abort` (``stop``, a resumable job directory),
:meth:`status`. Durable state (next layer, last scan, metrics, sequence) is
saved after every completed layer, so a restarted supervisor continues.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ExitCode
from ..model.metrics import LayerMetrics, compute_layer_metrics
from ..model.references import DEFAULT_INCREMENT_NM, Reference, flat_film
from .auth import UNSIGNED, CellKey
from .durable_state import scalar
from .events import CommandOut, Diag, Finished, Output, Say, StateStore, SummaryOut, Transition
from .messages import (
    DIAG_CONTROLLER_READY,
    DIAG_CONTROLLER_UPDATE,
    DIAG_PRINTER_EXCHANGE,
    DIAG_PRINTER_JOB,
    DIAG_PRINTER_LAYER,
    DIAG_PRINTER_READY,
    DIAG_SUPERVISOR_INPUT,
    DIAG_SUPERVISOR_METRICS,
    DIAG_SUPERVISOR_PROGRESS,
    DIAG_SUPERVISOR_SUMMARY,
    ERROR,
    OK,
    GridMessage,
    JobCommand,
    Status,
    belongs,
    check_job_id,
    collect_layer_reports,
    scan_image_digest,
)
from .printer_job import IDLE_READY_S
from .scans import MAX_SCAN_ABS_NM, check_scan

#: A node heard of less recently than ``IDLE_READY_S`` plus this (s) counts as vanished in timeout reports.
SILENCE_MARGIN_S = 1.0
#: A re-publication request waits at least this many times the longest layer so far (grant to complete,
#: layers completed without a request), the job's own period: on a machine that slows down, the waits follow.
LAYER_PERIOD_FACTOR = 3.0
#: Topics the printer / controller must have matched readers on (beyond ``extra_subscribers``).
PRINTER_READERS = {"topography_scan": 2, "topography_image": 1, "diagnostics": 1}
CONTROLLER_READERS = {"pulse_width_map": 2, "diagnostics": 1, "job_reference": 0}
#: The summary keeps at most this many error reports of printer and controller.
MAX_ERROR_REPORTS = 100
#: What the recorder reports, by topic role: ``on_recorded({"scan": [key, ...], ...})``.
RECORDED_ROLES = ("scan", "image", "map", "diagnostics")
#: Recorded sample keys not (yet) matched to a message of the job, kept per role (the oldest are forgotten).
UNMATCHED_KEYS = 4096
#: How each identity of the bag's record is named in messages.
WHAT = {"scan": "scan", "image": "image", "map": "map", "printer": "printer diagnostic",
        "controller": "controller diagnostic", "printer_job": "printer job diagnostic"}


@dataclass(frozen=True, kw_only=True)
class SupervisorOptions:
    """The supervisor's parameters (validated here; see ``supervisor_node --help``)."""

    job_id: str
    layers: int = 25
    layer_timeout_s: float = 10.0
    max_retries: int = 3
    discovery_timeout_s: float = 30.0
    settle_s: float = 0.3
    extra_subscribers: int = 0
    increment_nm: float = DEFAULT_INCREMENT_NM
    run_to_run: bool = False
    pace_s: float = 0.0
    managed: tuple[str, ...] = ()
    max_scan_abs_nm: float = MAX_SCAN_ABS_NM
    shape: tuple[int, int] | None = None      # the job's grid (rows, cols); None = taken from the first scan
    reference: Reference | None = None        # the job's desired topography; None = flat film of increment_nm
    require_recorded: bool = False            # a layer completes only once the recorder reports it has it all
    campaign: str = ""                        # this job is build ``build`` of ``builds`` of that campaign
    build: int = 0
    builds: int = 0

    def __post_init__(self) -> None:
        if self.layers < 1:
            raise ValueError("layers must be at least 1")
        if self.layer_timeout_s <= 0 or self.discovery_timeout_s <= 0 or self.max_retries < 0 or self.settle_s < 0:
            raise ValueError("timeouts must be positive and max_retries, settle_s nonnegative")
        if self.increment_nm <= 0:
            raise ValueError("increment_nm must be positive")
        if self.pace_s < 0:
            raise ValueError("pace_s must be nonnegative")
        if self.extra_subscribers < 0:
            raise ValueError("extra_subscribers must be nonnegative")
        if self.shape is not None and min(self.shape) < 1:
            raise ValueError(f"the grid must be at least 1x1, got {self.shape}")
        if self.reference is not None and self.shape is not None and self.reference.shape != tuple(self.shape):
            raise ValueError(f"the reference is {self.reference.shape}, the grid {self.shape}")
        if self.campaign:
            check_job_id(self.campaign)
            if not 0 <= self.build < self.builds:
                raise ValueError(f"build index {self.build} of a campaign of {self.builds} builds (0-based)")
            if self.run_to_run:
                raise ValueError("a campaign prints whole builds; run_to_run is Altın et al.'s one-layer mode")
        elif self.build or self.builds:
            raise ValueError("build and builds need a campaign")

    def fingerprint(self) -> str:
        job = {"layers": self.layers, "increment_nm": self.increment_nm, "run_to_run": self.run_to_run}
        if self.campaign:
            job.update(campaign=self.campaign, build=self.build, builds=self.builds)
        if self.reference is not None:
            job["reference_total_nm"] = [float(self.reference.total_nm(n).sum()) for n in (1, self.layers)]
        return json.dumps(job, sort_keys=True)

    def job_reference(self, shape: tuple[int, int]) -> Reference:
        """The reference the metrics are computed against (the flat film unless one is given)."""
        return self.reference if self.reference is not None else flat_film(shape, self.increment_nm)


@dataclass(frozen=True)
class GraphView:
    """What the node sees of the graph at a tick: readers of its writers, writers of the data topics."""

    command_readers: int = 0
    diagnostics_readers: int = 0
    scan_writers: int = 1
    map_writers: int = 1


#: A transition request not answered within this long is forgotten (the node died meanwhile) (s).
TRANSITION_TIMEOUT_S = 5.0


@dataclass
class _Managed:
    state: str = "unknown"
    requested: str = ""        # a transition in flight
    requested_at: float = 0.0


class SupervisorJob:
    """Supervisor protocol of one job (rebuild it on the same store to "restart")."""

    def __init__(self, options: SupervisorOptions, now: float, *, store: StateStore | None = None,
                 namespace: str = "/", key: CellKey | None = None) -> None:
        self.o = options
        self.store = store
        self.key = key
        self.namespace = namespace
        self.job_id = options.job_id
        self.layers = options.layers
        self.pace_s = options.pace_s
        self.phase = "discovery"
        self.layer = 0                       # the layer being waited for
        self.retries = 0
        self.total_retries = 0
        self.seq = 0
        self.deadline = now + options.discovery_timeout_s
        self.settle_until: float | None = None
        self.next_discovery_report = now + 2.0
        self.started_at = now
        self.scans: dict[int, np.ndarray] = {}
        self.uncertainty: dict[int, float] = {}
        self.update_ms: dict[int, float] = {}
        self.metrics: list[LayerMetrics] = []
        self.previous_scan: np.ndarray | None = None
        self.reference = None
        self.error_reports: list[str] = []
        self.ready: dict[str, Status] = {}
        self.failure = ""
        self.last_grant = -float("inf")
        self.grant_pending = False
        self.paused = False
        self.resumed_from: int | None = None
        self.last_heard: dict[str, float] = {}
        self.longest_layer_s = 0.0
        self.first_layer = 0                 # the layer the job (re)started at: it needs the printer/job diagnostic too
        self.job_diag_seen = False
        self.nodes = {name: _Managed() for name in options.managed}
        # what the recorder holds: samples (role, key) -> identities (kind, layer); keys it reported
        self.sample_ids: dict[tuple[str, Any], list[tuple[str, int]]] = {}
        self.recorded: dict[str, dict[Any, None]] = {role: {} for role in RECORDED_ROLES}
        self.in_bag: set[tuple[str, int]] = set()
        self.scan_digests: dict[str, int] = {}
        self.pending_images: dict[str, list[Any]] = {}
        self.printer_waiting: dict[str, Any] = {}     # what a printer on the file exchange reports it waits for
        self.already_done = self._restore()

    # -- durable state -----------------------------------------------------------------------
    def _restore(self) -> bool:
        """Continue a job from its checkpoint; returns whether it was already done (``ValueError`` if unusable)."""
        state = self.store.load(self.job_id) if self.store is not None else None
        if state is None:
            return False
        if str(scalar(state, "config_json")) != self.o.fingerprint() or str(scalar(state, "job_id")) != self.job_id:
            raise ValueError(f"state file {self.store.where(self.job_id)} was written for another job or layer "
                             "count, increment, run_to_run")
        self.metrics = [LayerMetrics(**m) for m in json.loads(str(scalar(state, "metrics_json")))]
        self.error_reports = list(json.loads(str(scalar(state, "error_reports_json"))))
        self.seq = int(scalar(state, "seq"))
        self.total_retries = int(scalar(state, "total_retries"))
        self.layer = int(scalar(state, "layer"))
        previous = state["previous_scan_nm"]
        if previous.size:
            self.previous_scan = np.asarray(previous, dtype=np.float32)
            self.reference = self.o.job_reference(self.previous_scan.shape)
        self.resumed_from = self.layer - 1
        return bool(scalar(state, "done"))

    def _checkpoint(self, done: bool = False) -> None:
        if self.store is None:
            return
        previous = self.previous_scan if self.previous_scan is not None else np.zeros((0, 0), np.float32)
        self.store.save(self.job_id, {
            "job_id": self.job_id, "layer": self.layer, "previous_scan_nm": previous,
            "metrics_json": json.dumps([m.as_dict() for m in self.metrics]),
            "error_reports_json": json.dumps(self.error_reports), "seq": self.seq,
            "total_retries": self.total_retries, "done": done, "config_json": self.o.fingerprint()})

    # -- output ------------------------------------------------------------------------------
    def begin(self, now: float) -> list[Output]:
        """The first lines of the job (and, for a job already done, its end)."""
        resumed = "" if self.resumed_from is None else f" (resumed: layers 1..{self.resumed_from} done)"
        out: list[Output] = [Say(f"job {self.job_id}: {self.layers} layers{self._of_campaign()}{resumed}; waiting "
                                 f"for printer and controller in namespace {self.namespace}")]
        if self.already_done:
            self.phase = "done"
            out += [Say(f"job {self.job_id} was already done: {len(self.metrics)}/{self.layers} layers"),
                    SummaryOut("done", self.summary("done", now)), Finished(ExitCode.OK)]
        return out

    def _of_campaign(self) -> str:
        """`` (build b+1/K of campaign c)`` for a build of a campaign, else ``""``."""
        return f" (build {self.o.build + 1}/{self.o.builds} of campaign {self.o.campaign})" if self.o.campaign else ""

    def _campaign_values(self) -> dict[str, Any]:
        return {"campaign": self.o.campaign, "build": self.o.build, "builds": self.o.builds} if self.o.campaign \
            else {}

    def _diag(self, level: int, name: str, message: str, **values: Any) -> Diag:
        return Diag(level, name, message, {"job": self.job_id, **self._campaign_values(), **values})

    def send(self, command: str) -> CommandOut:
        self.seq += 1
        grant = max(0, min(self.layer, self.layers))
        return CommandOut(JobCommand(command, self.job_id, self.layers, grant, self.seq, self.o.increment_nm,
                                     self.o.run_to_run, campaign=self.o.campaign, build=self.o.build,
                                     builds=self.o.builds))

    # -- inputs ------------------------------------------------------------------------------
    def _refuse(self, what: str, reason: str) -> list[Output]:
        text = f"refused {what}: {reason}"
        return [Say(text, stderr=True), self._diag(ERROR, DIAG_SUPERVISOR_INPUT, text, reason=reason)]

    def on_bad_scan(self, reason: str, now: float) -> list[Output]:
        return self._refuse("a malformed scan", reason)

    def on_bad_input(self, what: str, reason: str, now: float) -> list[Output]:
        """A message that cannot be decoded (map, command, recorder status, ...)."""
        return self._refuse(what, reason)

    def on_scan(self, grid: GridMessage, now: float, key: Any = None) -> list[Output]:
        """A scan: kept (first plausible one per layer of this job) until its layer completes.

        ``key`` identifies the DDS sample (the recorder reports the keys it wrote).
        """
        if grid.job_id != self.job_id:
            return []
        what = f"the scan of job {grid.job_id} layer {grid.layer}"
        if self.key is not None and not self.key.grid_ok(grid):
            return self._refuse(what, UNSIGNED)
        self.last_heard["printer"] = now
        shape = self.previous_scan.shape if self.previous_scan is not None else self.o.shape
        problem = check_scan(grid.array, shape, self.o.max_scan_abs_nm)
        if problem:
            return self._refuse(what, problem)
        self._register("scan", key, ("scan", grid.layer))
        if grid.layer not in self.scan_digests.values():
            digest = scan_image_digest(grid.array)
            self.scan_digests[digest] = grid.layer
            for image_key in self.pending_images.pop(digest, []):
                self._register("image", image_key, ("image", grid.layer))
        if grid.layer >= self.layer and grid.layer not in self.scans and self.phase in ("running", "discovery"):
            self.scans[grid.layer] = np.array(grid.array, dtype=np.float32)
        return self.advance(now)

    def on_map(self, grid: GridMessage, now: float, key: Any = None) -> list[Output]:
        """A map of the job (only its identity matters here: is it in the bag?)."""
        if grid.job_id != self.job_id:
            return []
        if self.key is not None and not self.key.grid_ok(grid):
            return self._refuse(f"the map of job {grid.job_id} layer {grid.layer}", UNSIGNED)
        self._register("map", key, ("map", grid.layer))
        return self.advance(now)

    def on_image(self, digest: str, now: float, key: Any = None) -> list[Output]:
        """A ``topography_image`` (``digest``: :func:`~silc_ros.cell.messages.image_fields_digest`)."""
        layer = self.scan_digests.get(digest)
        if layer is None:
            self.pending_images.setdefault(digest, []).append(key)
            while len(self.pending_images) > UNMATCHED_KEYS:
                self.pending_images.pop(next(iter(self.pending_images)))
            return []
        self._register("image", key, ("image", layer))
        return self.advance(now)

    def on_recorded(self, recorded: Mapping[str, Sequence[Any]], now: float) -> list[Output]:
        """The recorder wrote these samples (keys by topic role of :data:`RECORDED_ROLES`)."""
        for role, keys in recorded.items():
            if role not in self.recorded:
                continue
            for key in keys:
                identities = self.sample_ids.get((role, key))
                if identities is not None:
                    self.in_bag.update(identities)
                    continue
                unmatched = self.recorded[role]
                unmatched[key] = None
                if len(unmatched) > UNMATCHED_KEYS:
                    unmatched.pop(next(iter(unmatched)))
        return self.advance(now)

    def _register(self, role: str, key: Any, identity: tuple[str, int]) -> None:
        if key is None:
            return
        self.sample_ids.setdefault((role, key), []).append(identity)
        if key in self.recorded[role]:        # the recorder's report came first
            self.in_bag.add(identity)

    def on_statuses(self, statuses: list[Status], now: float, key: Any = None) -> list[Output]:
        """Diagnostics of the cell: per-layer reports, readiness, errors to report (``key``: the sample)."""
        out: list[Output] = []
        genuine = []
        for status in statuses:
            if not belongs(status.hardware_id, self.namespace):
                continue                           # another cell's (diagnostics is one topic for all)
            if self.key is not None and not self.key.status_ok(status):
                out += self._refuse(f"the status {status.name!r}", UNSIGNED)
                continue
            genuine.append(status)
        statuses = genuine
        for status in statuses:
            role = status.name.split("/", 1)[0]
            if role in ("printer", "controller"):
                self.last_heard[role] = now
            if status.name == DIAG_PRINTER_EXCHANGE:
                self._printer_exchange(status, now)
            if status.name in (DIAG_PRINTER_LAYER, DIAG_CONTROLLER_UPDATE) and \
                    status.values.get("job") == self.job_id and status.integer("layer") >= 0:
                self._register("diagnostics", key, (role, status.integer("layer")))
            elif status.name == DIAG_PRINTER_JOB and status.values.get("job") == self.job_id:
                self.job_diag_seen = True
                self._register("diagnostics", key, ("printer_job", 0))
        for status in collect_layer_reports(statuses, self.job_id, self.uncertainty, self.update_ms):
            if status.name in (DIAG_PRINTER_READY, DIAG_CONTROLLER_READY):
                self.ready[status.name] = status
            elif status.level >= ERROR and status.name.split("/", 1)[0] in ("printer", "controller"):
                report = f"{status.name.split('/', 1)[0]}_node: {status.message}"
                if len(self.error_reports) >= MAX_ERROR_REPORTS:
                    continue                 # the summary keeps the first ones (a flood must not bloat it)
                self.error_reports.append(report)
                out.append(Say(f"reported by {report}", stderr=True))
        return out + self.advance(now)

    def _printer_exchange(self, status: Status, now: float) -> None:
        """A printer on real hardware waits for the scan of the layer in progress: not a lost layer.

        While it reports so (``printer/exchange``, every second) the layer's deadline moves on and no
        re-publication is requested: a real print and AFM scan take minutes. ``status()`` says what it
        waits for and why (a bad or late file). A printer that stops reporting times out as usual.
        """
        if status.values.get("job") != self.job_id or self.phase != "running":
            return
        layer, state = status.integer("layer"), str(status.values.get("state", ""))
        if state == "scanned" or layer != self.layer:
            self.printer_waiting = {}
            return
        self.printer_waiting = {"layer": layer, "state": state, "reason": str(status.values.get("reason", "")),
                                "waited_s": status.number("waited_s")}
        if not self.grant_pending:
            self.deadline = max(self.deadline, now + self.o.layer_timeout_s)
            self.retries = 0

    def on_node_state(self, node: str, state: str, now: float) -> list[Output]:
        """The lifecycle state a managed node reported (``unconfigured``, ``inactive``, ``active``, ...)."""
        managed = self.nodes.get(node)
        if managed is None or self.phase in ("done", "failed", "aborted"):
            return []
        managed.state = state
        if managed.requested and now - managed.requested_at < TRANSITION_TIMEOUT_S:
            return []
        managed.requested = ""
        wanted = {"unconfigured": "configure", "inactive": "activate"}.get(state)
        if wanted is None:
            return []
        managed.requested, managed.requested_at = wanted, now
        return [Transition(node, wanted)]

    def on_transition_result(self, node: str, transition: str, success: bool, now: float,
                             detail: str = "") -> list[Output]:
        """The answer of a managed node to a transition request."""
        managed = self.nodes.get(node)
        if managed is None:
            return []
        managed.requested = ""
        if success:
            managed.state = {"configure": "inactive", "activate": "active"}.get(transition, managed.state)
            return [Say(f"{node}: {transition} done")] if self.phase == "discovery" else []
        return self.fail(f"{node} failed the lifecycle transition '{transition}'"
                         + (f": {detail}" if detail else " (see its log)"), now,
                         exit_code=ExitCode.BAD_INPUT if transition == "configure" else ExitCode.FAILED)

    # -- job control -------------------------------------------------------------------------
    def status(self, now: float) -> dict[str, Any]:
        """The job's state for ``silc-cell ctl status``."""
        state = "paused" if self.paused and self.phase == "running" else self.phase
        waiting = self.printer_waiting if self.phase == "running" and self.printer_waiting.get("layer") == self.layer \
            else {}
        extra = {}
        if waiting:
            what = "the substrate scan" if waiting["layer"] == 0 else f"the scan of layer {waiting['layer']}"
            held = "; the job stays at this layer until a good file arrives" if waiting["state"] in \
                ("bad_file", "late") else ""
            extra["printer"] = f"waiting for {what} ({waiting['waited_s']:.0f} s, {waiting['state']}" + \
                (f": {waiting['reason']}" if waiting["reason"] else "") + f"){held}"
        return {"job_id": self.job_id, "state": state, "layer": self.layer, "layers": self.layers,
                "completed_layers": len(self.metrics), "retries": self.total_retries, "pace_s": self.pace_s,
                "nodes": {name: m.state for name, m in self.nodes.items()}, "failure": self.failure,
                **extra, **self._campaign_values()}

    def pause(self, now: float) -> tuple[bool, str, list[Output]]:
        if self.phase not in ("discovery", "running"):
            return False, f"job {self.job_id} is {self.phase}; nothing to pause", []
        if self.paused:
            return True, f"job {self.job_id} is already paused at layer {self.layer}", []
        self.paused = True
        where = f"before layer {self.layer} (layers 1..{self.layer - 1} done)" if self.grant_pending or \
            self.phase == "discovery" else f"after layer {self.layer} (in progress)"
        text = f"job {self.job_id}: pausing {where}; no further grant until resume"
        return True, text, [Say(text), self._diag(OK, DIAG_SUPERVISOR_PROGRESS, text, layer=self.layer,
                                                  layers=self.layers, state="paused")]

    def resume(self, now: float) -> tuple[bool, str, list[Output]]:
        if not self.paused:
            return False, f"job {self.job_id} is not paused ({self.phase})", []
        self.paused = False
        text = f"job {self.job_id}: resumed at layer {self.layer}"
        out: list[Output] = [Say(text), self._diag(OK, DIAG_SUPERVISOR_PROGRESS, text, layer=self.layer,
                                                   layers=self.layers, state="running")]
        self.deadline = now + self.layer_wait_s()
        if self.phase == "running":
            out += self.advance(now)
        return True, text, out

    def abort(self, now: float, reason: str = "aborted by the operator") -> tuple[bool, str, list[Output]]:
        if self.phase not in ("discovery", "running"):
            return False, f"job {self.job_id} is {self.phase}; nothing to abort", []
        out = self.fail(reason, now, outcome="aborted")
        return True, f"job {self.job_id} aborted at layer {self.layer}; continue it with --resume", out

    # -- the sequence ------------------------------------------------------------------------
    def _discovered(self, graph: GraphView) -> bool:
        extra = self.o.extra_subscribers
        if any(m.state != "active" for m in self.nodes.values()):
            return False
        need = {DIAG_PRINTER_READY: PRINTER_READERS, DIAG_CONTROLLER_READY: CONTROLLER_READERS}
        for name, counts in need.items():
            status = self.ready.get(name)
            if status is None or any(status.integer(topic, 0) < n + extra for topic, n in counts.items()):
                return False
        return graph.command_readers >= 2 + extra and graph.diagnostics_readers >= 1 + extra

    def _discovery_state(self, graph: GraphView) -> str:
        # the matched-reader counts of each ready report (its signature tag is transport, not shown)
        seen = ", ".join(f"{name} (" + ", ".join(f"{topic} {count}" for topic, count in status.values.items()
                                                  if topic != "auth") + ")"
                         for name, status in self.ready.items()) or "none"
        nodes = "".join(f"; {name} {m.state}" for name, m in self.nodes.items())
        return (f"ready reports: {seen}; job_command readers {graph.command_readers} "
                f"(need {2 + self.o.extra_subscribers}){nodes}")

    def tick(self, now: float, graph: GraphView = GraphView()) -> list[Output]:
        if self.phase not in ("discovery", "running"):
            return []
        if self.phase == "discovery":
            return self._tick_discovery(now, graph)
        if self.paused:
            return []
        if self.grant_pending and now >= self.last_grant + self.pace_s:
            return self._grant(now)
        if now < self.deadline or self.grant_pending:
            return []
        missing = self._missing(self.layer)
        gone = self._vanished(now, graph)
        if self.retries >= self.o.max_retries:
            return self.fail(f"no {', '.join(missing)} of layer {self.layer} after {self.retries} re-publication "
                             f"requests of {self.layer_wait_s():.3g} s each{gone}", now)
        self.retries += 1
        self.total_retries += 1
        self.deadline = now + self.layer_wait_s()
        return [Say(f"layer {self.layer}: still missing {', '.join(missing)} after {self.layer_wait_s():.3g} s"
                    f"{gone}; asking for re-publication (retry {self.retries}/{self.o.max_retries})", stderr=True),
                self.send("republish")]

    def _tick_discovery(self, now: float, graph: GraphView) -> list[Output]:
        out: list[Output] = []
        if self.settle_until is None and self._discovered(graph):
            self.settle_until = now + self.o.settle_s
        if self.settle_until is not None and now >= self.settle_until:
            resumed = self.resumed_from is not None
            self.phase, self.retries = "running", 0
            self.first_layer = self.layer
            self.deadline = now + self.layer_wait_s()
            self.started_at = self.last_grant = now
            return [Say(f"job {self.job_id}: printer and controller found; "
                        + (f"resuming at layer {self.layer}" if resumed else "starting")),
                    self.send("start"),
                    self._diag(OK, DIAG_SUPERVISOR_PROGRESS, "job resumed" if resumed else "job started",
                               layer=self.layer, layers=self.layers, state="resumed" if resumed else "started")]
        if now >= self.next_discovery_report:
            self.next_discovery_report = now + 1.0
            out.append(Say(f"still discovering: {self._discovery_state(graph)}", stderr=True))
        if now >= self.deadline:
            return self.fail("printer_node and controller_node (and recorders) were not all found within "
                             f"{self.o.discovery_timeout_s:g} s in namespace {self.namespace} "
                             f"(ROS_DOMAIN_ID and namespace must match; a node busy with another job "
                             f"does not report ready); {self._discovery_state(graph)}", now)
        return out

    def _vanished(self, now: float, graph: GraphView) -> str:
        """``"; printer_node vanished (...)"`` for every cell node that is gone or silent."""
        gone = []
        for role, writers, topic in (("printer", graph.scan_writers, "topography_scan"),
                                     ("controller", graph.map_writers, "pulse_width_map")):
            if writers == 0:
                gone.append(f"{role}_node vanished (no {topic} publisher)")
            elif now - self.last_heard.get(role, now) > IDLE_READY_S + SILENCE_MARGIN_S:
                gone.append(f"{role}_node vanished (silent for {now - self.last_heard[role]:.1f} s)")
        return "; " + ", ".join(gone) if gone else ""

    def layer_wait_s(self) -> float:
        """How long a layer may take before a re-publication request: ``layer_timeout_s``, or
        :data:`LAYER_PERIOD_FACTOR` times the longest layer so far when that is longer."""
        return max(self.o.layer_timeout_s, LAYER_PERIOD_FACTOR * self.longest_layer_s)

    def _grant(self, now: float) -> list[Output]:
        self.grant_pending = False
        self.last_grant = now
        self.deadline = now + self.layer_wait_s()
        return [self.send("grant")]

    def bag_needs(self, n: int) -> list[tuple[str, int]]:
        """What the bag must hold once layer ``n`` completes: its scan and image, the printer's and the
        controller's diagnostics of it, and the map of the next layer (computed from its scan); the first
        layer of a (re)start also the printer's ``printer/job`` diagnostic (its configuration, sent once at
        activation and again on a re-publication request)."""
        needs = [("scan", n), ("image", n)]
        if n == self.first_layer:
            needs.append(("printer_job", 0))
        if n >= 1:
            needs += [("printer", n), ("controller", n)]
        if n < self.layers:
            needs.append(("map", n + 1))
        return needs

    def _missing(self, n: int) -> list[str]:
        missing = [] if n in self.scans else ["scan"]
        if n == self.first_layer and not self.job_diag_seen:
            missing.append("printer job diagnostic")
        if n >= 1 and n not in self.uncertainty:
            missing.append("printer diagnostic")
        if n >= 1 and n not in self.update_ms:
            missing.append("controller diagnostic")
        if self.o.require_recorded and not missing:
            missing += [f"recorded {WHAT[kind]} {layer}" for kind, layer in self.bag_needs(n)
                        if (kind, layer) not in self.in_bag]
        return missing

    def advance(self, now: float) -> list[Output]:
        """Complete every layer whose scan and diagnostics are in; grant the next one (unless paused)."""
        out: list[Output] = []
        while self.phase == "running" and not self.grant_pending and not self._missing(self.layer):
            n = self.layer
            if self.retries == 0:
                self.longest_layer_s = max(self.longest_layer_s, now - self.last_grant)
            scan = self.scans.pop(n)
            if n == 0:
                self.reference = self.o.job_reference(scan.shape)
                self.previous_scan = scan
            else:
                m = compute_layer_metrics(self.reference, n, self.previous_scan, scan, self.uncertainty[n],
                                          self.update_ms[n], run_to_run=self.o.run_to_run)
                self.metrics.append(m)
                if not self.o.run_to_run:
                    self.previous_scan = scan
                build = f"build {self.o.build + 1}/{self.o.builds} " if self.o.campaign else ""
                out += [Say(f"{build}layer {n:3d}/{self.layers}  layer_error {m.layer_error:.5f}  total_error "
                            f"{m.total_error:.5f}  roughness {m.roughness_nm:.3f} nm  uncertainty "
                            f"{m.model_uncertainty:.5f}  update {m.update_ms:.2f} ms"),
                        self._diag(OK, DIAG_SUPERVISOR_METRICS, f"layer {n} metrics", **m.as_dict()),
                        self._diag(OK, DIAG_SUPERVISOR_PROGRESS, f"layer {n}/{self.layers} done", layer=n,
                                   layers=self.layers, state="running")]
            if n >= self.layers:
                return out + self.finish(now)
            self.layer, self.retries = n + 1, 0
            self._checkpoint()
            self.grant_pending = True
        if self.grant_pending and not self.paused and now >= self.last_grant + self.pace_s:
            out += self._grant(now)
        return out

    def summary(self, outcome: str, now: float) -> dict:
        return {"job_id": self.job_id, "outcome": outcome, "layers": self.layers,
                "completed_layers": len(self.metrics), "wall_s": now - self.started_at,
                "retries": self.total_retries, "error_reports": self.error_reports,
                "failure": self.failure, "metrics": [m.as_dict() for m in self.metrics], **self._campaign_values()}

    def finish(self, now: float) -> list[Output]:
        self.phase = "done"
        self._checkpoint(done=True)
        last = self.metrics[-1] if self.metrics else None
        wall = now - self.started_at
        text = (f"job {self.job_id} done: {len(self.metrics)}/{self.layers} layers in {wall:.2f} s, "
                f"{self.total_retries} retries, {len(self.error_reports)} error reports")
        if last is not None:
            text += (f"; final layer_error {last.layer_error:.5f}, total_error {last.total_error:.5f}, "
                     f"roughness {last.roughness_nm:.3f} nm")
        return [self.send("stop"),
                self._diag(OK, DIAG_SUPERVISOR_SUMMARY, text, layer=len(self.metrics), layers=self.layers,
                           state="done", wall_s=wall, retries=self.total_retries),
                Say(text), SummaryOut("done", self.summary("done", now)), Finished(ExitCode.OK)]

    def fail(self, reason: str, now: float, outcome: str = "failed", exit_code: int = ExitCode.FAILED) -> list[Output]:
        self.phase = outcome
        self.failure = reason
        verb = "ABORT" if outcome == "failed" else "ABORTED (operator)"
        text = f"{verb} job {self.job_id} at layer {self.layer}/{self.layers}: {reason}"
        return [Say(text, stderr=True), self.send("stop"),
                self._diag(ERROR if outcome == "failed" else OK, DIAG_SUPERVISOR_SUMMARY, text, layer=self.layer,
                           layers=self.layers, state=outcome),
                SummaryOut(outcome, self.summary(outcome, now)), Finished(exit_code)]

    def interrupt(self, signal_name: str, now: float) -> list[Output]:
        """SIGINT/SIGTERM: stop the job, write the summary (the job stays resumable)."""
        self.failure = f"interrupted by {signal_name}"
        return [Say(f"job {self.job_id} interrupted by {signal_name} at layer {self.layer}", stderr=True),
                self.send("stop"), SummaryOut("interrupted", self.summary("interrupted", now))]


__all__ = ["GraphView", "SupervisorJob", "SupervisorOptions", "Transition"]
