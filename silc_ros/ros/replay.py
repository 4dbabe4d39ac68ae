"""Replay a recorded job into a fresh node and compare its outputs with the recorded ones.

:func:`replay_bag` reads the bag (:func:`~silc_ros.ros.bag_record.merged_record`, every part
of a job directory, any namespace), starts ``controller_node`` or ``printer_node`` as a
process with the recorded configuration (:mod:`silc_ros.ros.replay_config`) in a namespace of
its own (``/silc_replay_<pid>_<n>``, so a running cell on the same domain is not disturbed),
feeds it the recorded inputs in lock step — scans ``0..L`` to a controller, the job command
and maps ``1..L`` to a printer, each one after the node answered the previous — collects what
it publishes, and compares layer by layer
(:func:`silc_ros.cell.replay.compare_layers`).

The node runs standalone with ``job_id``/``layers`` set (no supervisor); the in-process
driver node and the child use the domain and DDS profile of the environment
(``ROS_DOMAIN_ID``, the loopback profile unless ``SILC_DDS_LOOPBACK=0``).
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..cell.record import CellRecord
from ..cell.replay import ReplayComparison, compare_layers
from ..errors import InputError
from ..model.patterns import save_reference
from . import interface as ri
from .bag_record import merged_record
from .replay_config import ReplayConfigError, controller_parameters, param, printer_parameters

NODES = ("controller", "printer")
#: Wait for the fresh node to start and match the driver (s).
STARTUP_TIMEOUT_S = 60.0
_RUNS = itertools.count(1)


class ReplayError(InputError):
    """A replay that cannot start (bag unreadable, configuration missing, node refused it): one line."""


class ReplayInterrupted(ReplayError):
    """SIGINT / SIGTERM during a replay."""


@dataclass(frozen=True)
class ReplayPlan:
    """What a replay does: which node, with which parameters, fed which inputs, compared with which outputs."""

    node: str
    job_id: str
    layers: int
    params: tuple[str, ...]
    inputs: Mapping[int, np.ndarray]
    recorded: Mapping[int, np.ndarray]
    law_source: str = ""

    def describe(self) -> str:
        inputs = "scans" if self.node == "controller" else "maps"
        span = f"{min(self.inputs)}..{max(self.inputs)}" if self.inputs else "none"
        law = f"; law from {self.law_source}" if self.law_source else ""
        return (f"replay: job {self.job_id}, {self.layers} layers: {inputs} {span} into a fresh {self.node}_node"
                f"{law}")


def plan_replay(bag: str | os.PathLike[str], node: str = "controller", *, namespace: str | None = None,
                law: Sequence[str] = (), workdir: str | os.PathLike[str] | None = None) -> ReplayPlan:
    """The replay of ``node`` for the job recorded in ``bag`` (files of the recorded reference go to ``workdir``).

    Raises
    ------
    ReplayError
        With one line saying what is missing.
    """
    if node not in NODES:
        raise ReplayError(f"--node must be one of {', '.join(NODES)}, got {node!r}")
    try:
        record = merged_record(bag, namespace)
    except (OSError, ValueError, KeyError) as exc:
        raise ReplayError(f"cannot read the job in {bag}: {exc}") from None
    if not record.job_id or 0 not in record.scans:
        raise ReplayError(f"{bag} holds no cell job (no substrate scan of a job)")
    if record.custom_data.get("campaign"):
        raise ReplayError(f"{bag} is a print campaign ({record.custom_data.get('builds', '?')} builds of campaign "
                          f"{record.custom_data['campaign']}); a replay restarts one node for one lone job, and a "
                          "build's maps depend on every build before it: compare the campaign with run_campaign "
                          "(silc-sim --builds K) instead, as docs/ros_cell.md#print-campaigns shows")
    if node == "printer" and record.printer_backend == "exchange":
        raise ReplayError(f"{bag} was printed by a real printer (backend exchange, exchange directory "
                          f"{record.exchange_dir or '?'}): its scans are the AFM's, which no fresh printer_node "
                          "reprints; replay --node controller checks the controller on them")
    layers = record.layers or max(record.scans)
    try:
        if node == "controller":
            params, source = controller_parameters(record, bag, law, **_reference_files(record, workdir))
            inputs, recorded = record.scans, record.maps
        else:
            params, source = printer_parameters(record.printer_config), ""
            inputs, recorded = record.maps, record.scans
    except ReplayConfigError as exc:
        raise ReplayError(str(exc)) from None
    params = params + [param("job_id", record.job_id), param("layers", layers)]
    return ReplayPlan(node, record.job_id, layers, tuple(params), dict(inputs), dict(recorded), source)


def _reference_files(record: CellRecord, workdir: str | os.PathLike[str] | None) -> dict[str, str | None]:
    if record.reference is None:
        return {}
    if workdir is None:
        raise ReplayError("the recorded job_reference needs a directory to be written to (workdir)")
    reference = save_reference(Path(workdir) / "reference.npz", record.reference)
    weights = None
    if record.error_weight is not None:
        weights = Path(workdir) / "error_weights.npy"
        np.save(weights, record.error_weight)
    return {"reference_file": str(reference), "weights_file": None if weights is None else str(weights)}


def replay_bag(bag: str | os.PathLike[str], node: str = "controller", *, tol: float = 0.0,
               namespace: str | None = None, law: Sequence[str] = (), timeout_s: float = 30.0,
               env: Mapping[str, str] | None = None, say: Callable[[str], None] | None = None) -> ReplayComparison:
    """Replay ``node`` of the job in ``bag`` and compare every output layer with the recorded one.

    Parameters
    ----------
    bag : path
        A bag or a ``silc-cell`` job directory (with its ``resume_<k>`` parts).
    node : str
        ``"controller"`` (scans in, maps compared, µs) or ``"printer"`` (maps in, scans compared, nm).
    tol : float
        Largest absolute difference that agrees (0: bit for bit).
    namespace : str, optional
        The cell's namespace in the bag (default: the only one).
    law : sequence of str
        ``NAME:=VALUE`` controller parameters replacing the recorded law (bags of older versions).
    timeout_s : float
        Wait for each answer of the node (s); a layer not answered in time is "not replayed".
    env : mapping, optional
        Environment of the node process (default ``os.environ``; the loopback DDS profile is applied).
    say : callable, optional
        Gets progress lines.

    Raises
    ------
    ReplayError
        When the replay cannot start (one line).
    """
    say = say or (lambda _text: None)
    with tempfile.TemporaryDirectory(prefix="silc-replay-") as workdir:
        plan = plan_replay(bag, node, namespace=namespace, law=law, workdir=workdir)
        say(plan.describe())
        replayed = _run(plan, timeout_s, dict(os.environ if env is None else env), Path(workdir), say)
    return compare_layers(plan.recorded, replayed, node=node, job_id=plan.job_id, tol=tol)


def _node_env(env: dict[str, str]) -> dict[str, str]:
    from msg_tools.dds import apply_loopback_profile
    apply_loopback_profile(env)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _run(plan: ReplayPlan, timeout_s: float, env: dict[str, str], workdir: Path,
         say: Callable[[str], None]) -> dict[int, np.ndarray]:
    namespace = f"/silc_replay_{os.getpid()}_{next(_RUNS)}"
    log = workdir / "node.log"
    command = [sys.executable, "-m", f"silc_ros.ros.{plan.node}_node", "--ros-args", "-r", f"__ns:={namespace}",
               "--log-level", "warn", *[arg for item in plan.params for arg in ("-p", item)]]
    from msg_tools.runtime import ros_node
    with open(log, "w") as log_file, ros_node("silc_replay", ["-r", f"__ns:={namespace}"]) as (node, flag):
        driver = _Driver(node, flag)
        proc = subprocess.Popen(command, env=_node_env(env), stdout=log_file, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            if plan.node == "controller":
                driver.started(proc, log, driver.scan_pub)
                return driver.feed_controller(plan, timeout_s, say)
            driver.started(proc, log, driver.map_pub)
            return driver.feed_printer(plan, timeout_s, say)
        finally:
            _stop(proc)
            driver.close()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


class _Driver:
    """The in-process end of a replay: publishes the recorded inputs, collects the node's outputs."""

    def __init__(self, node: Any, flag: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float32MultiArray, String
        self.node, self.flag = node, flag
        qos = ri.data_qos()
        self.scan_pub = node.create_publisher(Float32MultiArray, ri.TOPOGRAPHY_SCAN, qos)
        self.map_pub = node.create_publisher(Float32MultiArray, ri.PULSE_WIDTH_MAP, qos)
        self.command_pub = node.create_publisher(String, ri.JOB_COMMAND, ri.command_qos())
        self.maps: dict[int, np.ndarray] = {}
        self.scans: dict[int, np.ndarray] = {}
        self.updates: set[int] = set()
        node.create_subscription(Float32MultiArray, ri.PULSE_WIDTH_MAP, lambda m: self._keep(self.maps, m), qos)
        node.create_subscription(Float32MultiArray, ri.TOPOGRAPHY_SCAN, lambda m: self._keep(self.scans, m), qos)
        node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, self._on_diagnostics, qos)
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.proc: subprocess.Popen | None = None
        self.log: Path | None = None

    def _keep(self, store: dict[int, np.ndarray], msg: Any) -> None:
        try:
            grid = ri.msg_to_grid(msg)
        except ValueError:
            return
        store.setdefault(grid.layer, grid.array.copy())    # the first answer of every layer

    def _on_diagnostics(self, msg: Any) -> None:
        for status in ri.statuses(msg):
            if status.name == ri.DIAG_CONTROLLER_UPDATE:
                self.updates.add(status.integer("layer"))

    def spin_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not done():
            if self.flag.stopped:
                raise ReplayInterrupted(f"interrupted by {self.flag.signal_name}")
            if self.proc is not None and self.proc.poll() is not None:
                raise ReplayError(f"the node exited with code {self.proc.returncode}: {_last_line(self.log)}")
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0)

    def started(self, proc: subprocess.Popen, log: Path, publisher: Any) -> None:
        """Wait until the node's subscription to ``publisher`` is matched (it is configured and active)."""
        self.proc, self.log = proc, log
        if not self.spin_until(lambda: publisher.get_subscription_count() >= 1, STARTUP_TIMEOUT_S):
            raise ReplayError(f"the node did not subscribe within {STARTUP_TIMEOUT_S:g} s: {_last_line(log)}")

    def _first(self, send: Callable[[], None], done: Callable[[], bool], timeout_s: float) -> bool:
        """``send()`` every 0.5 s until ``done()`` (the first exchange, while the endpoints finish matching)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            send()
            if self.spin_until(done, 0.5):
                return True
        return False

    def feed_controller(self, plan: ReplayPlan, timeout_s: float, say: Callable[[str], None]) -> dict:
        scans = {n: ri.grid_to_msg(a, plan.job_id, n) for n, a in plan.inputs.items()}
        if not self._first(lambda: self.scan_pub.publish(scans[0]), lambda: 1 in self.maps, timeout_s):
            say("replay: no map of layer 1 came back for the substrate scan")
            return self.maps
        for n in range(1, plan.layers + 1):
            if n not in scans:
                say(f"replay: the bag has no scan of layer {n}; stopping there")
                break
            self.scan_pub.publish(scans[n])
            answered = (lambda n=n: n in self.updates and (n + 1 in self.maps or n >= plan.layers))
            if not self.spin_until(answered, timeout_s):
                say(f"replay: no answer to the scan of layer {n} within {timeout_s:g} s; stopping there")
                break
        return self.maps

    def feed_printer(self, plan: ReplayPlan, timeout_s: float, say: Callable[[str], None]) -> dict:
        republish = ri.command_to_msg(ri.JobCommand("republish", plan.job_id, plan.layers, plan.layers))
        if not self._first(lambda: self.command_pub.publish(republish), lambda: 0 in self.scans, timeout_s):
            say("replay: the printer published no substrate scan")
            return self.scans
        for n in range(1, plan.layers + 1):
            if n not in plan.inputs:
                say(f"replay: the bag has no map of layer {n}; stopping there")
                break
            self.map_pub.publish(ri.grid_to_msg(plan.inputs[n], plan.job_id, n))
            if not self.spin_until(lambda n=n: n in self.scans, timeout_s):
                say(f"replay: no scan of layer {n} within {timeout_s:g} s; stopping there")
                break
        return self.scans


def _last_line(log: Path | None) -> str:
    try:
        lines = [line for line in log.read_text().splitlines() if line.strip()] if log else []
    except OSError:
        lines = []
    return lines[-1] if lines else "(no output)"


__all__ = ["NODES", "ReplayError", "ReplayInterrupted", "ReplayPlan", "plan_replay", "replay_bag"]
