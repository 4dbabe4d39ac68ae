"""The printer's job protocol: exactly-once printing of granted, well-formed maps (no ROS, no clock).

:class:`PrinterJob` owns an :class:`~silc_ros.model.plant.EjetPrinter` per job and
decides, for every decoded event, what the printer does:

* a **job command** (``start`` / ``grant`` / ``republish`` / ``stop``) makes its job
  active (restored from the durable state, or on a fresh substrate), raises the
  granted layer, and answers ``start``/``republish`` with the latest scan; the job
  of build ``b`` of a campaign prints on ``config.with_(build=b)`` (a fresh
  substrate and fresh noise every build; build 0 is a lone job's printer);
* a **map** of job ``j`` layer ``n`` is printed only if ``j`` is the active job,
  ``n = printed + 1``, ``n <= granted`` and ``n <= layers`` and the map is within
  the pulse-width limits; a map not yet granted waits (pending); a duplicate of
  the last printed layer is refused and that layer's scan re-published (so retries
  are idempotent); stale, future, wrong-job and malformed maps are refused with a
  reason, and nothing is printed;
* after a print the state is saved (before the scan is published), so a printer
  killed at any point prints no layer twice; the scan is not stored, it is
  reproduced from the restored topography;
* a printer restored mid-job re-publishes its latest scan once a map writer and a
  scan reader are matched (``tick(now, matched=...)``), or after
  :data:`DEFER_LIMIT_S`;
* while it is idle (no job, or no input for :data:`IDLE_READY_S`) it announces
  ``printer/ready`` with its writers' matched-reader counts (the supervisor's
  start gate);
* a printer that **follows the maps** (``follow_maps``: standalone, no job
  given) and has no active job takes the job of a layer-1 map from its identity
  label: a fresh substrate (its scan is published first), every layer granted,
  the layer count unknown; a map of a later layer of a job it does not have is
  refused with one line saying what is missing.

Every method returns the outputs of :mod:`silc_ros.cell.events`.
"""
from __future__ import annotations

import json
from typing import Any, Mapping

import numpy as np

from ..model.plant import EjetPrinter, PrinterConfig, check_pulse_width_map
from .auth import UNSIGNED, CellKey
from .durable_state import scalar
from .events import INFO, Diag, Log, Output, ScanOut, StateStore, refusal
from .messages import (
    DIAG_PRINTER_INPUT,
    DIAG_PRINTER_JOB,
    DIAG_PRINTER_LAYER,
    DIAG_PRINTER_READY,
    ERROR,
    OK,
    WARN,
    GridMessage,
    JobCommand,
)

#: A node with an active job but no data input for this long announces ``<role>/ready`` again (s).
IDLE_READY_S = 1.0
#: A printer restored mid-job re-publishes its latest scan at the latest this long after activation (s).
DEFER_LIMIT_S = 5.0
#: Layers granted to a job followed from its maps (no supervisor grants anything; every layer may print).
FOLLOWED_GRANT = 2**31 - 1


def config_fingerprint(config: PrinterConfig) -> str:
    """Canonical JSON of the printer configuration (a resumed job must use the same one)."""
    return json.dumps(config.as_dict(), sort_keys=True)


def ready_status(role: str, job_id: str | None, counts: Mapping[str, int]) -> Diag:
    """The ``<role>/ready`` status: matched readers per writer, and the job when busy."""
    job = {} if job_id is None else {"job": job_id}
    text = f"{role} ready" + ("" if job_id is None else f", idle in job {job_id}")
    return Diag(OK, f"{role}/ready", text, {**counts, **job})


class PrinterJob:
    """Printer protocol for one process lifetime (rebuild it on the same store to "restart").

    Parameters
    ----------
    config : PrinterConfig
        The printer (grid, kernel, calibration, noise, seed).
    store : StateStore, optional
        Durable state of the role (``None``: a restarted printer starts over).
    pid : int
        Process id written to the print log (audit of "printed exactly once").
    follow_maps : bool
        Without an active job, take the job of a layer-1 map (see the module docstring).
    key : CellKey, optional
        The cell run's key: maps and job commands without its tag are refused (foreign publishers).
    """

    role = "printer"

    def __init__(self, config: PrinterConfig, *, store: StateStore | None = None, pid: int = 0,
                 follow_maps: bool = False, key: CellKey | None = None) -> None:
        from ..model.deposition import warm_up
        warm_up()      # load (or compile) the printer's kernels now, at configure, not when a job's first layer waits
        self.config = config
        self.follow_maps = bool(follow_maps)
        self.store = store
        self.pid = int(pid)
        self.key = key
        self.fingerprint = config_fingerprint(config)
        self.job_fingerprint = self.fingerprint       # of the active job's printer (a campaign build's differs)
        self.job_diag: Diag | None = None             # the active job's printer/job diagnostic (sent again on request)
        self.job_id: str | None = None
        self.layers = 0
        self.granted = 0
        self.printer: EjetPrinter | None = None
        self.last_scan: np.ndarray | None = None
        self.last_uncertainty = float("nan")
        self.last_increment = float("nan")
        self.pending: tuple[int, np.ndarray] | None = None
        self.print_log: list[tuple[int, int, int]] = []   # (layer, pid, wall time ns) of every print
        self.deferred_until: float | None = None
        self.last_activity = -float("inf")
        self.accepting = True

    @property
    def printed(self) -> int:
        return self.printer.layer if self.printer is not None else 0

    def _refuse(self, what: str, reason: str, layer: Any = "?", level: int = ERROR) -> list[Output]:
        return refusal(DIAG_PRINTER_INPUT, what, reason, level=level,
                       log_suffix=f"; nothing printed (job {self.job_id or '-'}, printed layers {self.printed})",
                       job=self.job_id or "", layer=layer, printed_layers=self.printed)

    # -- job ---------------------------------------------------------------------------------
    def _load(self, job_id: str) -> tuple[bool, dict | None, list[Output]]:
        if self.store is None:
            return True, None, []
        try:
            state = self.store.load(job_id)
        except ValueError as exc:
            return False, None, self._refuse(f"job {job_id}", str(exc))
        if state is not None and (str(scalar(state, "config_json")) != self.job_fingerprint
                                  or str(scalar(state, "job_id")) != job_id):
            return False, None, self._refuse(f"job {job_id}", f"state {self.store.where(job_id)} was written "
                                             "with another configuration or job")
        return True, state, []

    def activate(self, job_id: str, now: float, build: int = 0) -> tuple[bool, list[Output]]:
        """Make ``job_id`` the active job: resume it from durable state, or start on a fresh substrate.

        ``build``: the job is build ``build`` of a campaign (0: a lone job, or a campaign's first build).
        """
        config = self.config.with_(build=build) if build != self.config.build else self.config
        self.job_fingerprint = config_fingerprint(config)
        ok, state, out = self._load(job_id)
        if not ok:
            return False, out
        printer = EjetPrinter(config)
        if state is not None:
            printer.restore(int(scalar(state, "layer")), state["topography_nm"])
            # the scan of a layer is reproducible from its topography (older states also stored it)
            scan = np.asarray(state["scan_nm"], dtype=np.float32) if "scan_nm" in state else printer.scan()
            self.last_uncertainty = float(scalar(state, "model_uncertainty"))
            self.last_increment = float(scalar(state, "mean_increment_nm"))
            log = state.get("print_log")
            self.print_log = [tuple(int(v) for v in row) for row in log.reshape(-1, 3)] if log is not None else []
            out.append(Log(INFO, f"job {job_id}: resumed from durable state after layer {printer.layer}"))
        else:
            scan = printer.scan()
            self.last_uncertainty = self.last_increment = float("nan")
            self.print_log = []
            out.append(Log(INFO, f"job {job_id}: new job on a fresh substrate"))
        self.job_id, self.printer, self.last_scan, self.pending = job_id, printer, scan, None
        self.granted = 0
        self.job_diag = Diag(OK, DIAG_PRINTER_JOB, f"job {job_id} active at layer {printer.layer}",
                             {"job": job_id, "layer": printer.layer, "resumed": state is not None,
                              "seed": self.config.seed, "printer_config": self.job_fingerprint,
                              **({"build": build} if build else {})})
        out.append(self.job_diag)
        if state is not None and printer.layer > 0:
            self.deferred_until = now + DEFER_LIMIT_S   # answer once the controller can hear the scan
        return True, out

    def start_job(self, job_id: str, layers: int, now: float) -> list[Output]:
        """Activate ``job_id`` without a supervisor (every layer granted) and publish its latest scan."""
        ok, out = self.activate(job_id, now)
        if ok:
            self.layers = self.granted = layers
            self.deferred_until = None
            out += self.publish_latest()
        return out

    def on_command(self, cmd: JobCommand, now: float) -> list[Output]:
        """A job command (transient-local: a restarted printer gets the one in force)."""
        if self.key is not None and not self.key.command_ok(cmd):
            return self._refuse(f"job command {cmd.command} of job {cmd.job_id}", UNSIGNED)
        if cmd.command == "stop":
            if cmd.job_id != self.job_id:
                return []
            self.job_id, self.printer, self.pending, self.deferred_until = None, None, None, None
            return [Log(INFO, f"job {cmd.job_id}: stopped")]
        out: list[Output] = []
        newly = cmd.job_id != self.job_id
        if newly:
            ok, out = self.activate(cmd.job_id, now, cmd.build)
            if not ok:
                return out
        self.layers = cmd.layers
        self.granted = max(self.granted, cmd.grant)
        if newly and self.deferred_until is not None:
            pass                                       # restored mid-job: tick() publishes once matched
        elif newly or cmd.command in ("start", "republish"):
            out += self.publish_latest()
            if not newly and self.job_diag is not None:
                out.append(self.job_diag)              # a supervisor (or its recorder) may have missed it
        return out + self.try_print()

    def on_bad_command(self, reason: str) -> list[Output]:
        """A job command that cannot be parsed."""
        return self._refuse("job command", reason)

    # -- maps --------------------------------------------------------------------------------
    def on_bad_map(self, label: str, reason: str, now: float) -> list[Output]:
        """A map whose layout cannot be decoded."""
        return self._refuse(f"map [{label}]", f"bad layout: {reason}")

    def on_map(self, grid: GridMessage, now: float, wall_ns: int = 0) -> list[Output]:
        """A decoded map; prints it if it is the next granted layer of the active job."""
        what, n = f"map of job {grid.job_id} layer {grid.layer}", grid.layer
        if self.key is not None and not self.key.grid_ok(grid):
            return self._refuse(what, UNSIGNED, n)
        self.last_activity = now
        if not self.accepting:
            return [Log(INFO, f"ignored {what}: the printer is inactive (lifecycle)")]
        if self.job_id is None and self.follow_maps:
            if n != 1:
                return self._refuse(what, f"no active job, and job {grid.job_id} starts with its layer-1 map, "
                                          "which this printer has not seen: play the bag from its start, or give the "
                                          f"job (-p job_id:={grid.job_id} -p layers:=L, or play .../job_command too)",
                                    n)
            ok, out = self.activate(grid.job_id, now)
            if not ok:
                return out
            self.layers, self.granted = 0, FOLLOWED_GRANT
            return out + [Log(INFO, f"job {grid.job_id}: followed from its layer-1 map (no job command); every "
                                    "layer granted, the layer count is unknown")] \
                + self.publish_latest(republished=False) + self.on_map(grid, now, wall_ns)
        if self.job_id is None:
            return self._refuse(what, "no active job", n)
        if grid.job_id != self.job_id:
            return self._refuse(what, f"wrong job (active job is {self.job_id})", n)
        printed = self.printed
        if n < 1:
            return self._refuse(what, "maps start at layer 1 (layer 0 is the substrate)", n)
        if n == printed:
            # a re-offered map (restarted controller, retry): normal recovery, WARN not ERROR
            return self._refuse(what, f"duplicate: layer {n} is already printed; re-published its scan", n, WARN) \
                + self.publish_latest()
        if n < printed:
            return self._refuse(what, f"stale: layer {n} is older than the last printed layer {printed}", n, WARN)
        if n > printed + 1:
            return self._refuse(what, f"from the future: the next layer is {printed + 1}", n)
        if self.layers and n > self.layers:          # layers 0: a followed job, layer count unknown
            return self._refuse(what, f"beyond the job's {self.layers} layers", n)
        try:
            check_pulse_width_map(grid.array, self.config.shape, self.config.calibration)
        except ValueError as exc:
            return self._refuse(what, str(exc), n)
        self.pending = (n, np.asarray(grid.array, dtype=np.float32).copy())
        return self.try_print(wall_ns)

    def try_print(self, wall_ns: int = 0) -> list[Output]:
        """Print the pending map if the supervisor granted its layer (state saved before the scan goes out)."""
        if self.pending is None or self.printer is None or self.pending[0] > self.granted:
            return []
        layer, pulse = self.pending
        self.pending = None
        if layer != self.printer.layer + 1:
            return []
        printed = self.printer.print_layer(pulse)
        self.last_scan = self.printer.scan()
        self.last_uncertainty = printed.model_uncertainty
        self.last_increment = printed.mean_increment_nm
        self.print_log.append((layer, self.pid, int(wall_ns)))
        if self.store is not None:
            self.store.save(self.job_id, self.state())
        return [Log("debug", f"job {self.job_id}: printed layer {layer}")] + self.publish_latest(republished=False)

    def state(self) -> dict[str, Any]:
        """The durable state of the active job (plain numbers, strings and arrays).

        Not the latest scan: :meth:`EjetPrinter.scan` reproduces it from the layer and topography bit
        for bit (4 MB less to write per layer at 1024 x 1024).
        """
        return {"job_id": self.job_id, "layer": self.printer.layer, "topography_nm": self.printer.topography_nm,
                "model_uncertainty": self.last_uncertainty,
                "mean_increment_nm": self.last_increment, "config_json": self.job_fingerprint,
                "print_log": np.asarray(self.print_log, dtype=np.int64).reshape(-1, 3)}

    def publish_latest(self, republished: bool = True) -> list[Output]:
        """The scan of the last printed layer and (from layer 1) its diagnostic."""
        if self.printer is None or self.last_scan is None:
            return []
        layer = self.printer.layer
        out: list[Output] = [ScanOut(self.job_id, layer, self.last_scan, republished)]
        if layer >= 1:
            out.append(Diag(OK, DIAG_PRINTER_LAYER, f"{'re-published' if republished else 'printed'} layer {layer}",
                            {"job": self.job_id, "layer": layer, "layers": self.layers,
                             "model_uncertainty": self.last_uncertainty, "mean_increment_nm": self.last_increment,
                             "republished": republished}))
        return out

    # -- time --------------------------------------------------------------------------------
    def tick(self, now: float, *, matched: bool = True) -> list[Output]:
        """Deferred re-publication of a restored printer (``matched``: a map writer and a scan reader exist)."""
        if self.deferred_until is None or not (matched or now >= self.deferred_until):
            return []
        self.deferred_until = None
        return self.publish_latest()

    def announce(self, now: float, counts: Mapping[str, int]) -> list[Output]:
        """``printer/ready`` while idle (the supervisor's start and restart gate)."""
        if self.job_id is None or now - self.last_activity >= IDLE_READY_S:
            return [ready_status(self.role, self.job_id, counts)]
        return []


__all__ = ["DIAG_PRINTER_READY", "IDLE_READY_S", "PrinterJob", "config_fingerprint", "ready_status"]
