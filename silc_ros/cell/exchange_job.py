"""The printer protocol on real hardware: maps out through the exchange directory, AFM scans in (no ROS, no clock).

:class:`ExchangePrinterJob` is :class:`~silc_ros.cell.printer_job.PrinterJob` with the print step
replaced by the file exchange of :mod:`silc_ros.cell.exchange`. Every rule of the printer
protocol holds unchanged (granted, next-in-sequence, within-limits maps only; duplicates,
stale, future, wrong-job maps refused; signatures checked); what differs is what "print" is.

States of a layer ``n`` (``n = 0`` is the bare substrate, requested when a job starts)::

    granted map ──send──▶ SENT ──DONE + good file──▶ SCANNED (published, state saved)
                           │ ▲
                           │ └── file changed ──┐
                           ▼                    │
              no DONE: WAITING / ARRIVING ─ DONE, bad file: BAD (one ERROR naming file + reason)
              after scan_timeout_s: LATE (one ERROR), still waiting

* **send**: the map is written to the outbox (``READY`` last) and the handover logged and saved
  before anything else; a map whose ``READY`` exists is never written again (a restarted
  printer reads what was handed over from the outbox: the exchange directory is durable state).
* **wait**: :meth:`tick` polls the inbox (time is an input; nothing blocks). While it waits the
  printer reports ``printer/exchange`` every :data:`HEARTBEAT_S` with the layer and the state, so
  the supervisor extends the layer's deadline instead of asking for re-publication and aborting
  (a real scan takes minutes); a missing, partial or unreadable scan is one ERROR diagnostic
  naming the file and the reason, and the job stays at that layer until a good file arrives.
* **scanned**: the file goes through the :class:`~silc_ros.cell.exchange_scan.ScanPipeline`
  (read, level, register against the expected topography = previous scan + the nominal
  deposit of the map, resample); the result is saved (the scan cannot be reproduced from a
  model), its QA picture written, and it is published exactly as the simulated printer
  publishes its scan, with the placement (background RMS, rotation, shift, correlation) in the
  ``printer/layer`` diagnostic. Exactly once: the scan of a layer is accepted only while it is
  the layer awaited; a restarted printer that finds a scan already accepted does not take it
  again, and one that finds a scan arrived while it was down takes it now.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import scipy.ndimage as ndi

from ..model.plant import EjetPrinter, PrinterConfig
from ..scan import GridGeometry
from .auth import CellKey
from .durable_state import scalar
from .events import INFO, Diag, Log, Output, StateStore
from .exchange import (
    DEFAULT_SCAN_TIMEOUT_S,
    KIND_MAP,
    KIND_SUBSTRATE,
    ExchangeError,
    ExchangeLayout,
    Manifest,
    find_scan,
    inbox_signature,
    read_sent_map,
    send_layer,
)
from .exchange_scan import PlacedScan, ScanPipeline
from .messages import DIAG_PRINTER_EXCHANGE, DIAG_PRINTER_JOB, ERROR, OK, WARN
from .printer_job import PrinterJob, config_fingerprint

#: While waiting for a scan the printer reports ``printer/exchange`` this often (s).
HEARTBEAT_S = 1.0
#: The inbox is looked at no more often than this (s).
POLL_S = 0.25
#: The backend written to the state (a job cannot switch between backends midway).
BACKEND = "exchange"

#: What the latest scan's placement found, kept with it (``printer/layer`` diagnostics of re-publications).
PLACEMENT_KEYS = ("background_rms_nm", "rotation_deg", "shift_dy_um", "shift_dx_um", "correlation")
WAITING, ARRIVING, BAD, LATE = "waiting", "arriving", "bad_file", "late"


@dataclass
class ExchangeCursor:
    """The printer's position in the job: ``layer`` = last layer whose scan was accepted (``PrinterJob.printed``)."""

    layer: int = 0


@dataclass
class ScanWait:
    """The wait for the scan of one sent layer (``since`` is set at the first tick after sending)."""

    layer: int
    since: float | None = None
    state: str = WAITING
    reason: str = ""
    path: str = ""
    bad_signature: tuple | None = None   # the inbox content last found bad (read again once it changes)
    late_reported: bool = False
    next_poll: float = -float("inf")
    next_heartbeat: float = -float("inf")


class ExchangePrinterJob(PrinterJob):
    """Printer protocol over the exchange directory (see the module docstring).

    Parameters
    ----------
    config : PrinterConfig
        The printer's grid, kernel (nominal deposit for the expected topography), calibration
        (pulse limits of the manifest). No noise of it is used: the hardware prints.
    layout : ExchangeLayout
        The exchange directory.
    pipeline : ScanPipeline
        Arrived scan -> grid scan (reader, levelling, registration, resampling).
    scan_timeout_s : float
        A layer's scan not there after this long is reported late (once); the wait goes on.
    origin_um : (float, float)
        Print-frame position of the centre of grid pixel (0, 0), µm (written to the manifest).
    store, pid, follow_maps, key
        As :class:`PrinterJob`.
    run_qa : callable, optional
        ``run_qa(work)`` runs the writing of a layer's QA picture (about 2 s of matplotlib): the node
        gives a worker thread, so the wait is not blocked; ``None``: no QA pictures.
    """

    def __init__(self, config: PrinterConfig, *, layout: ExchangeLayout, pipeline: ScanPipeline,
                 scan_timeout_s: float = DEFAULT_SCAN_TIMEOUT_S, origin_um: tuple[float, float] = (0.0, 0.0),
                 store: StateStore | None = None, pid: int = 0, follow_maps: bool = False,
                 key: CellKey | None = None, run_qa: Callable[[Callable[[], Any]], Any] | None = None) -> None:
        if not scan_timeout_s > 0:
            raise ValueError(f"scan_timeout_s must be positive, got {scan_timeout_s}")
        super().__init__(config, store=store, pid=pid, follow_maps=follow_maps, key=key)
        self.layout = layout
        self.pipeline = pipeline
        self.scan_timeout_s = float(scan_timeout_s)
        self.geometry = GridGeometry(config.rows, config.cols, config.pitch_um * 1e3)
        self.origin_um = (float(origin_um[0]), float(origin_um[1]))
        self.model: EjetPrinter | None = None
        self.sent = -1                       # last layer handed over (-1: not even the substrate)
        self.waiting: ScanWait | None = None
        self.placement: dict[str, Any] = {}
        self.next_send = -float("inf")
        self.run_qa = run_qa

    # -- job ---------------------------------------------------------------------------------
    def activate(self, job_id: str, now: float, build: int = 0) -> tuple[bool, list[Output]]:
        """Make ``job_id`` active: resume from its state and the exchange directory, or request the substrate scan."""
        config = self.config.with_(build=build) if build != self.config.build else self.config
        self.job_fingerprint = config_fingerprint(config)
        ok, state, out = self._load(job_id)
        if not ok:
            return False, out
        if state is not None and ("backend" not in state or str(scalar(state, "backend")) != BACKEND):
            return False, self._refuse(f"job {job_id}", f"state {self.store.where(job_id)} was written by the "
                                       "simulated printer: a job cannot change its backend midway")
        try:
            sent_layers = self.layout.sent_layers(job_id)
        except OSError as exc:
            return False, self._refuse(f"job {job_id}", f"exchange directory {self.layout.root}: {exc}")
        sent = max(sent_layers, default=-1)
        scanned = -1
        if state is not None:
            scanned = int(scalar(state, "layer")) if bool(scalar(state, "scanned")) else -1
            self.last_scan = np.asarray(state["scan_nm"], dtype=np.float32) if state["scan_nm"].size else None
            self.last_uncertainty = float(scalar(state, "model_uncertainty"))
            self.last_increment = float(scalar(state, "mean_increment_nm"))
            self.print_log = [tuple(int(v) for v in row) for row in state["print_log"].reshape(-1, 3)]
            self.placement = dict(zip(PLACEMENT_KEYS, (float(v) for v in state["placement"])))
        else:
            self.last_scan, self.print_log, self.placement = None, [], {}
            self.last_uncertainty = self.last_increment = float("nan")
        if sent > scanned + 1 or (sent_layers and sent_layers != list(range(sent + 1))):
            return False, self._refuse(f"job {job_id}", f"the outbox {self.layout.outbox(job_id, 0).parent} holds "
                                       f"layers {sent_layers} but the printer's state has scans up to layer "
                                       f"{scanned}: the state or the exchange directory belongs to another run")
        self.job_id, self.pending = job_id, None
        self.printer = ExchangeCursor(max(scanned, 0))
        self.model = EjetPrinter(config)
        self.sent, self.granted, self.waiting = sent, 0, None
        resumed = state is not None or sent >= 0
        if sent < 0:
            out += self._send(0, None, 0)          # a new job: the bare substrate is scanned first
        elif sent > scanned:
            self.waiting = ScanWait(sent)
            out.append(Log(INFO, f"job {job_id}: layer {sent} was handed over before the restart; waiting for its "
                                 f"scan in {self.layout.inbox(job_id, sent)}"))
        if resumed:
            out.append(Log(INFO, f"job {job_id}: resumed from durable state and {self.layout.root}: scans up to "
                                 f"layer {scanned}, handed over up to layer {sent}"))
        out.append(Diag(OK, DIAG_PRINTER_JOB, f"job {job_id} active at layer {self.printer.layer} (exchange)",
                        {"job": job_id, "layer": self.printer.layer, "resumed": resumed, "seed": self.config.seed,
                         "printer_config": self.job_fingerprint, "backend": BACKEND,
                         "exchange_dir": str(self.layout.root), **({"build": build} if build else {})}))
        if scanned >= 1 or (scanned == 0 and state is not None):
            self.deferred_until = now + 5.0     # a restored printer re-offers its scan once heard (PrinterJob.tick)
        return True, out

    def state(self) -> dict[str, Any]:
        """Durable state: accepted scans (the latest one itself: it comes from an instrument, not a model)."""
        scan = self.last_scan if self.last_scan is not None else np.zeros((0, 0), np.float32)
        placement = [self.placement.get(k, float("nan")) for k in PLACEMENT_KEYS]
        return {"job_id": self.job_id, "backend": BACKEND, "layer": self.printer.layer,
                "scanned": self.last_scan is not None,
                "sent": self.sent, "scan_nm": scan, "model_uncertainty": self.last_uncertainty,
                "mean_increment_nm": self.last_increment, "config_json": self.job_fingerprint,
                "print_log": np.asarray(self.print_log, dtype=np.int64).reshape(-1, 3),
                "placement": np.asarray(placement, dtype=float), "exchange_dir": str(self.layout.root)}

    # -- send --------------------------------------------------------------------------------
    def _manifest(self, layer: int) -> Manifest:
        cal = self.config.calibration
        return Manifest(job_id=self.job_id, layer=layer, kind=KIND_MAP if layer else KIND_SUBSTRATE,
                        rows=self.config.rows, cols=self.config.cols, pitch_um=self.config.pitch_um,
                        origin_um=self.origin_um, min_pulse_us=cal.min_pulse_us, max_pulse_us=cal.max_pulse_us,
                        sha256="0" * 64 if layer else "")

    def _send(self, layer: int, pulse: np.ndarray | None, wall_ns: int) -> list[Output]:
        try:
            where = send_layer(self.layout, self._manifest(layer), pulse)
        except OSError as exc:
            self.pending = (layer, pulse) if pulse is not None else None
            return [Log("error", f"job {self.job_id}: cannot write layer {layer} to the outbox: {exc}"),
                    Diag(ERROR, DIAG_PRINTER_EXCHANGE, f"cannot write layer {layer} to the outbox "
                         f"{self.layout.outbox(self.job_id, layer)}: {exc}",
                         {"job": self.job_id, "layer": layer, "state": "send_failed", "reason": str(exc)})]
        self.sent = layer
        self.print_log.append((layer, self.pid, int(wall_ns)))
        if self.store is not None:
            self.store.save(self.job_id, self.state())
        self.waiting = ScanWait(layer)
        what = "substrate scan requested" if layer == 0 else f"layer {layer} handed over"
        return [Log(INFO, f"job {self.job_id}: {what}: {where}")]

    def try_print(self, wall_ns: int = 0) -> list[Output]:
        """Hand the pending map over if it is granted and the previous layer's scan is in."""
        if self.pending is None or self.printer is None or self.pending[0] > self.granted:
            return []
        layer, pulse = self.pending
        if layer <= self.sent:                   # handed over already (a re-offered map, a restart)
            self.pending = None
            return self._already_sent(layer, pulse)
        if layer != self.printer.layer + 1 or self.last_scan is None or self.sent != layer - 1:
            return []                            # the previous layer's scan is not in yet: the map waits
        self.pending = None
        return self._send(layer, pulse, wall_ns)

    def _already_sent(self, layer: int, pulse: np.ndarray) -> list[Output]:
        try:
            _, handed = read_sent_map(self.layout, self.job_id, layer)
        except ExchangeError as exc:
            return self._refuse(f"map of job {self.job_id} layer {layer}", f"handed over already, and {exc}", layer)
        same = handed is not None and np.array_equal(np.asarray(handed, np.float32), np.asarray(pulse, np.float32))
        reason = f"layer {layer} was handed over already ({self.layout.outbox(self.job_id, layer)}); " + \
            ("waiting for its scan" if same else "this map differs from the one handed over and is not sent")
        return self._refuse(f"map of job {self.job_id} layer {layer}", reason, layer, WARN if same else ERROR)

    # -- wait --------------------------------------------------------------------------------
    def tick(self, now: float, *, matched: bool = True) -> list[Output]:
        """Deferred re-publication, and the wait for the awaited scan (poll, heartbeat, late report)."""
        out = super().tick(now, matched=matched)
        if self.printer is not None and self.sent < 0 and now >= self.next_send:
            self.next_send = now + HEARTBEAT_S     # the substrate request could not be written: try again
            out += self._send(0, None, 0)
        wait = self.waiting
        if wait is None or self.printer is None:
            return out
        if wait.since is None:
            wait.since = now
        if now >= wait.next_poll:
            wait.next_poll = now + POLL_S
            out += self._poll(wait, now)
        if self.waiting is wait and now >= wait.next_heartbeat:
            wait.next_heartbeat = now + HEARTBEAT_S
            out.append(self._heartbeat(wait, now))
        return out

    def _heartbeat(self, wait: ScanWait, now: float) -> Diag:
        waited = now - (wait.since if wait.since is not None else now)
        what = "the substrate scan" if wait.layer == 0 else f"the scan of layer {wait.layer}"
        text = f"waiting for {what} ({waited:.0f} s, {wait.state}" + (f": {wait.reason}" if wait.reason else "") + ")"
        return Diag(WARN if wait.state in (BAD, LATE) else OK, DIAG_PRINTER_EXCHANGE, text,
                    {"job": self.job_id, "layer": wait.layer, "state": wait.state, "waited_s": round(waited, 1),
                     "reason": wait.reason, "file": wait.path, "inbox": str(self.layout.inbox(self.job_id, wait.layer)),
                     "scan_timeout_s": self.scan_timeout_s})

    def _problem(self, wait: ScanWait, state: str, path: str, reason: str) -> list[Output]:
        wait.state, wait.path, wait.reason = state, path, reason
        text = f"scan of job {self.job_id} layer {wait.layer}: {path}: {reason}; the job waits at this layer"
        return [Log("error", text), Diag(ERROR, DIAG_PRINTER_EXCHANGE, text,
                                         {"job": self.job_id, "layer": wait.layer, "state": state, "file": path,
                                          "reason": reason})]

    def _poll(self, wait: ScanWait, now: float) -> list[Output]:
        signature = inbox_signature(self.layout, self.job_id, wait.layer)
        if wait.bad_signature is not None and signature == wait.bad_signature:
            return []                            # the bad file has not changed: reported once already
        try:
            arrived = find_scan(self.layout, self.job_id, wait.layer)
        except ExchangeError as exc:
            wait.bad_signature = signature
            return self._problem(wait, BAD, str(exc.path), exc.reason)
        if arrived is None:
            files = [f"{name} ({size} bytes)" for name, size, _ in signature]
            if wait.state != BAD:
                wait.state, wait.reason = (ARRIVING, f"{', '.join(files)} present, no DONE yet") if files \
                    else (WAITING, "")
            if not wait.late_reported and wait.since is not None and now - wait.since >= self.scan_timeout_s:
                wait.late_reported = True
                missing = f"no DONE in {self.layout.inbox(self.job_id, wait.layer)}" + \
                    (f" ({', '.join(files)} present: partial?)" if files else " (the directory is empty or missing)")
                return self._problem(wait, LATE, str(self.layout.inbox(self.job_id, wait.layer)),
                                     f"not complete after {self.scan_timeout_s:g} s: {missing}")
            return []
        try:
            placed = self.pipeline(arrived, self._expected(wait.layer), self.geometry)
        except (ValueError, OSError) as exc:     # ScanFileError, the readers' errors, I/O
            wait.bad_signature = signature
            path = str(getattr(exc, "path", arrived.path))
            return self._problem(wait, BAD, path, getattr(exc, "reason", None) or str(exc))
        if placed.scan_nm.shape != self.config.shape or not np.all(np.isfinite(placed.scan_nm)):
            wait.bad_signature = signature
            return self._problem(wait, BAD, str(arrived.path), f"placed scan is {placed.scan_nm.shape} or not finite")
        return self._accept(wait, arrived.path, placed)

    def _expected(self, layer: int) -> np.ndarray | None:
        """Expected topography of ``layer``: the previous scan + the nominal deposit h0 ⊛ f of its map."""
        if layer == 0 or self.last_scan is None:
            return None
        _, pulse = read_sent_map(self.layout, self.job_id, layer)
        deposit = ndi.convolve(self.config.calibration.input_um(pulse), np.asarray(self.config.kernel, float),
                               mode="wrap")
        return self.last_scan.astype(float) + deposit

    def _accept(self, wait: ScanWait, path: Any, placed: PlacedScan) -> list[Output]:
        layer = wait.layer
        previous = self.last_scan
        scan = np.asarray(placed.scan_nm, dtype=np.float32)
        if layer >= 1 and previous is not None:
            self.last_uncertainty = self.model.model_uncertainty(self.model.lpv_kernels(previous.astype(float)))
            self.last_increment = float(np.mean(scan.astype(float) - previous))
        self.placement = {k: v for k, v in placed.values().items() if k in PLACEMENT_KEYS}
        self.last_scan, self.printer.layer, self.waiting = scan, layer, None
        if self.store is not None:
            self.store.save(self.job_id, self.state())
        out: list[Output] = [Log(INFO, f"job {self.job_id}: scan of layer {layer} accepted from {path}")]
        qa = self.layout.qa_picture(self.job_id, layer)
        writes_qa = placed.write_qa is not None and self.run_qa is not None
        if writes_qa:
            def work(write=placed.write_qa, path=qa) -> None:
                path.parent.mkdir(parents=True, exist_ok=True)
                write(path)
            self.run_qa(work)
        out.append(Diag(OK, DIAG_PRINTER_EXCHANGE, f"scan of layer {layer} placed: background "
                        f"{placed.background_rms_nm:.2f} nm RMS, rotation {placed.rotation_deg:.3f}°, shift (dy, dx) "
                        f"({placed.shift_um[0]:.2f}, {placed.shift_um[1]:.2f}) µm, correlation "
                        f"{placed.correlation:.4f}",
                        {"job": self.job_id, "layer": layer, "state": "scanned", "file": str(path),
                         "qa_picture": str(qa) if writes_qa else "", **placed.values()}))
        return out + self.publish_latest(republished=False) + self.try_print()

    def publish_latest(self, republished: bool = True) -> list[Output]:
        """The latest accepted scan, as the simulated printer publishes it; its diagnostic carries the placement."""
        out = super().publish_latest(republished)
        return [Diag(o.level, o.name, o.message, {**o.values, **self.placement, "backend": BACKEND})
                if isinstance(o, Diag) else o for o in out]


__all__ = ["BACKEND", "HEARTBEAT_S", "ExchangeCursor", "ExchangePrinterJob", "ScanWait"]
