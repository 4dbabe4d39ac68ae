"""The in-memory cell: printer, controller and supervisor protocols and a recorder, no DDS, no clock.

:class:`MemoryCell` wires the three job protocols of ``silc_ros.cell`` in memory through a
channel a test controls: maps to the printer, scans to the controller and the supervisor,
diagnostics to the supervisor, job commands to printer and controller (transient-local: a
restarted role gets the latest one). Every message goes through :meth:`MemoryCell.post`, where a
test (or a hypothesis rule) can drop, duplicate, delay or reorder it; :meth:`MemoryCell.kill`
rebuilds a role from its durable state, as a restarted process would.
"""
from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from silc_ros.cell.campaign import BuildMemory, CampaignSupervisor, build_job_id
from silc_ros.cell.controller_job import ControllerJob
from silc_ros.cell.durable_state import MemoryStore
from silc_ros.cell.events import CommandOut, Diag, Finished, Log, MapOut, Say, ScanOut, SummaryOut
from silc_ros.cell.messages import GridMessage, Status, scan_image_digest
from silc_ros.cell.printer_job import PrinterJob
from silc_ros.cell.supervisor_job import GraphView, SupervisorJob, SupervisorOptions
from silc_ros.laws.presets import preset
from silc_ros.loop.campaign import CampaignLaw, run_campaign
from silc_ros.loop.simulator import design_law, preprint_pulse_width_us, simulate
from silc_ros.model.plant import PrinterConfig
from silc_ros.model.references import flat_film

READY_COUNTS = {"topography_scan": 9, "topography_image": 9, "diagnostics": 9, "pulse_width_map": 9}


@dataclass(order=True)
class Envelope:
    at: float
    seq: int
    dest: str = field(compare=False)
    payload: Any = field(compare=False)
    key: Any = field(compare=False, default=None)    # the DDS sample it is (copies share it)


class MemoryCell:
    """Printer, controller and supervisor protocols of one job, and a recorder, wired in memory.

    The recorder gets a copy of every scan, image, map and diagnostic (through the same channel, so
    it can lag or miss them) and reports the sample keys it "wrote" to the supervisor, as
    ``msg-tools record --status-topic`` does; ``recorder=False`` leaves it out.

    ``builds=K`` makes it a campaign of ``K`` builds (``job_id`` is the campaign's id): a
    :class:`CampaignSupervisor` and a controller with a :class:`BuildMemory`; a killed
    controller gets a new ``CampaignLaw`` (a new process knows only its checkpoints).
    """

    def __init__(self, *, rows: int = 12, cols: int = 12, seed: int = 3, layers: int = 5, job_id: str = "job-mem",
                 layer_timeout_s: float = 2.0, max_retries: int = 3, discovery_timeout_s: float = 30.0,
                 pace_s: float = 0.0, test: str = "test4", recorder: bool = True, builds: int = 0,
                 learner: Any = None) -> None:
        self.config = PrinterConfig(rows=rows, cols=cols, seed=seed)
        self.design = preset(test)
        self.reference = flat_film(self.config.shape)
        self.law = design_law(self.design, self.config)
        self.first = preprint_pulse_width_us(self.config)
        self.builds, self.learner = builds, learner    # learner: the campaign's options (None: the LPV default)
        self.history: Any = None                       # the controllers' history source (a lost checkpoint)
        self.options = SupervisorOptions(job_id=build_job_id(job_id, 0) if builds else job_id, layers=layers,
                                         layer_timeout_s=layer_timeout_s,
                                         max_retries=max_retries, discovery_timeout_s=discovery_timeout_s,
                                         settle_s=0.0, pace_s=pace_s, shape=(rows, cols),
                                         require_recorded=recorder, campaign=job_id if builds else "",
                                         builds=builds)
        self.recorder = recorder
        self.bag: list[tuple[str, Any]] = []          # what the recorder wrote: (role, content)
        self.stores = {role: MemoryStore(role) for role in ("printer", "controller", "supervisor")}
        self.now = 0.0
        self.queue: list[Envelope] = []
        self._seq = itertools.count()
        self.latest_command: Any = None
        self.scans_out: dict[int, list[np.ndarray]] = {}
        self.job_scans: dict[tuple[str, int], list[np.ndarray]] = {}   # (job, layer) -> every scan sent
        self.job_maps: dict[tuple[str, int], list[np.ndarray]] = {}    # (job, layer) -> every map sent
        self.commands: list[Any] = []                                  # every job command sent
        self.maps_out: dict[int, list[np.ndarray]] = {}
        self.said: list[Say] = []
        self.logs: list[tuple[str, Log]] = []
        self.diags: list[tuple[str, Diag]] = []
        self.summaries: list[SummaryOut] = []
        self.finished: Finished | None = None
        self.last_progress = 0.0
        self.kills = dict.fromkeys(self.stores, 0)
        self.printer = self._printer()
        self.controller = self._controller()
        self.supervisor = self._supervisor()
        self.route("supervisor", self.supervisor.begin(self.now))

    # -- roles -------------------------------------------------------------------------------
    def _printer(self) -> PrinterJob:
        return PrinterJob(self.config, store=self.stores["printer"], pid=1 + sum(self.kills.values()))

    def _controller(self) -> ControllerJob:
        if self.builds:
            campaign = CampaignLaw(self.design, self.config, self.reference, self.options.layers, self.learner)
            return ControllerJob(campaign, self.config, self.reference, self.first, campaign.law, fingerprint="mem",
                                 store=self.stores["controller"], history=self.history,
                                 memory=BuildMemory(campaign, self.config, self.reference))
        return ControllerJob(self.design, self.config, self.reference, self.first, self.law, fingerprint="mem",
                             store=self.stores["controller"], history=self.history)

    def _supervisor(self) -> SupervisorJob | CampaignSupervisor:
        if self.builds:
            return CampaignSupervisor(self.options, self.now, store=self.stores["supervisor"])
        return SupervisorJob(self.options, self.now, store=self.stores["supervisor"])

    def kill(self, role: str) -> None:
        """The role's process dies and is restarted on its durable state (messages to it in flight are lost)."""
        self.kills[role] += 1
        self.queue = [e for e in self.queue if e.dest != role]
        heapq.heapify(self.queue)
        if role == "printer":
            self.printer = self._printer()
        elif role == "controller":
            self.controller = self._controller()
        else:
            if self.finished is not None:
                return
            self.supervisor = self._supervisor()
            self.route("supervisor", self.supervisor.begin(self.now))
            return
        if self.latest_command is not None:       # transient-local job_command
            self.post(role, self.latest_command)

    # -- routing -----------------------------------------------------------------------------
    def post(self, dest: str, payload: Any, delay: float = 0.0, key: Any = None) -> None:
        heapq.heappush(self.queue, Envelope(self.now + delay, next(self._seq), dest, payload, key))

    def publish(self, payload: Any, *dests: str) -> None:
        """One sample to several readers (and to the recorder), all copies with the same key."""
        key = next(self._seq)
        for dest in dests + (("recorder",) if self.recorder else ()):
            self.post(dest, payload, key=key)

    def route(self, source: str, outputs: list) -> None:
        for out in outputs:
            if isinstance(out, ScanOut):
                self.scans_out.setdefault(out.layer, []).append(out.array.copy())
                self.job_scans.setdefault((out.job_id, out.layer), []).append(out.array.copy())
                grid = GridMessage(out.job_id, out.layer, out.array.copy())
                self.publish(("scan", grid), "controller", "supervisor")
                self.publish(("image", scan_image_digest(out.array)), "supervisor")
            elif isinstance(out, MapOut):
                self.maps_out.setdefault(out.layer, []).append(out.array.copy())
                self.job_maps.setdefault((out.job_id, out.layer), []).append(out.array.copy())
                self.publish(("map", GridMessage(out.job_id, out.layer, out.array.copy())), "printer", "supervisor")
            elif isinstance(out, CommandOut):
                self.latest_command = out.command
                self.commands.append(out.command)
                self.post("printer", out.command)
                self.post("controller", out.command)
            elif isinstance(out, Diag):
                self.diags.append((source, out))
                values = {k: _format(v) for k, v in out.values.items()}
                self.publish(("diagnostics", Status(out.level, out.name, out.message, f"/{source}_node", values)),
                             "supervisor")
            elif isinstance(out, Say):
                self.said.append(out)
            elif isinstance(out, Log):
                self.logs.append((source, out))
            elif isinstance(out, SummaryOut):
                self.summaries.append(out)
            elif isinstance(out, Finished):
                self.finished = out

    def deliver(self, envelope: Envelope) -> None:
        role, payload, now, key = envelope.dest, envelope.payload, self.now, envelope.key
        kind, content = payload if isinstance(payload, tuple) else ("command", payload)
        if role == "recorder":
            self.bag.append((kind, content))
            self.post("supervisor", ("recorded", {kind: [key]}))      # the recorder's status report
            return
        if role == "printer":
            out = self.printer.on_map(content, now) if kind == "map" else self.printer.on_command(content, now)
        elif role == "controller":
            out = self.controller.on_scan(content, now) if kind == "scan" \
                else self.controller.on_command(content, now)
        else:
            before = len(self.supervisor.metrics)
            job = self.supervisor
            out = {"scan": lambda: job.on_scan(content, now, key), "map": lambda: job.on_map(content, now, key),
                   "image": lambda: job.on_image(content, now, key),
                   "diagnostics": lambda: job.on_statuses([content], now, key),
                   "recorded": lambda: job.on_recorded(content, now)}[kind]()
            if len(self.supervisor.metrics) > before:
                self.last_progress = now
        self.route(role, out)

    def tick(self) -> None:
        now = self.now
        self.route("printer", self.printer.tick(now) + self.printer.announce(now, READY_COUNTS))
        self.route("controller", self.controller.tick(now) + self.controller.announce(now, READY_COUNTS))
        self.route("supervisor", self.supervisor.tick(now, GraphView(command_readers=2, diagnostics_readers=1)))

    def advance(self, dt: float, adversary: Callable[[Envelope], str] | None = None) -> None:
        """Deliver everything due within ``dt`` (in time order), ticking every 0.1 s.

        ``adversary(envelope)`` decides the fate of each message as it falls due: ``"deliver"``,
        ``"drop"``, ``"duplicate"`` (delivered now and again later) or ``"delay"`` (by 1.5 timeouts).
        """
        end = self.now + dt
        while True:
            due = self.queue[0].at if self.queue else float("inf")
            next_tick = (int(self.now / 0.1 + 1e-9) + 1) * 0.1
            if min(due, next_tick) > end:
                break
            if due <= next_tick:
                envelope = heapq.heappop(self.queue)
                self.now = max(self.now, envelope.at)
                fate = adversary(envelope) if adversary is not None else "deliver"
                if fate == "delay":
                    self.post(envelope.dest, envelope.payload, 1.5 * self.options.layer_timeout_s, envelope.key)
                elif fate != "drop":
                    self.deliver(envelope)
                    if fate == "duplicate":
                        self.post(envelope.dest, envelope.payload, 0.05, envelope.key)
            else:
                self.now = next_tick
                self.tick()
        self.now = end

    def run(self, limit_s: float = 600.0) -> None:
        while self.finished is None and self.now < limit_s:
            self.advance(0.5)

    # -- what happened -----------------------------------------------------------------------
    def jobs(self) -> list[str]:
        """The job ids: the one job, or every build's of a campaign."""
        if not self.builds:
            return [self.options.job_id]
        return [build_job_id(self.options.campaign, b) for b in range(self.builds)]

    def print_log(self, job_id: str | None = None) -> list[int]:
        state = self.stores["printer"].load(job_id or self.options.job_id)
        return [] if state is None else [int(v) for v in state["print_log"].reshape(-1, 3)[:, 0]]

    def recorded_history(self, job_id: str) -> Any:
        """What the recorder holds of a job, as a controller's history source gets it from the bag."""
        from silc_ros.cell.controller_job import JobHistory
        scans: dict[int, np.ndarray] = {}
        maps: dict[int, np.ndarray] = {}
        for kind, content in self.bag:
            if kind in ("scan", "map") and content.job_id == job_id:
                (scans if kind == "scan" else maps).setdefault(content.layer, content.array)
        return JobHistory(scans, maps) if scans else None

    def bag_identities(self, job_id: str | None = None) -> set[tuple[str, int]]:
        """What the recorder holds of a job (default: the one job), as (kind, layer): scans, images (by
        content), maps, per-layer diagnostics and the printer's job diagnostic (``("printer_job", 0)``)."""
        job_id = job_id or self.options.job_id
        digests = {scan_image_digest(c.array): c.layer for k, c in self.bag if k == "scan" and c.job_id == job_id}
        out = set()
        for kind, content in self.bag:
            if kind in ("scan", "map") and content.job_id == job_id:
                out.add((kind, content.layer))
            elif kind == "image" and content in digests:
                out.add(("image", digests[content]))
            elif kind == "diagnostics" and content.name in ("printer/layer", "controller/update") \
                    and content.values.get("job") == job_id:
                out.add((content.name.split("/")[0], int(content.values["layer"])))
            elif kind == "diagnostics" and content.name == "printer/job" and content.values.get("job") == job_id:
                out.add(("printer_job", 0))
        return out

    def simulation(self):
        return simulate(self.design, self.config, self.options.layers, keep_maps=True)

    def campaign_run(self):
        """The headless campaign of the same builds (``run_campaign``, maps and scans kept)."""
        return run_campaign(self.design, self.config, self.options.layers, self.builds, self.reference, self.learner,
                            keep_maps=True)


def _format(value: Any) -> str:
    from silc_ros.cell.messages import format_value
    return format_value(value)
