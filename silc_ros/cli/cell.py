"""``silc-cell``: one printer-cell job as separate processes, recorded to a bag, with a PNG report.

Starts the recorder (``msg-tools record`` of the cell's topics), ``printer_node``,
``controller_node`` and ``supervisor_node`` as separate processes (each in its own
process group), forwards the supervisor's progress lines, waits for it, then stops
the nodes and the recorder with SIGINT (so the bag is finalised) and writes the
report from the recorded data. Ctrl-C / SIGTERM are forwarded; on every exit
path no child process is left behind (process groups are SIGKILLed after a
grace period). The exit code is the job's outcome (the supervisor's exit code;
1 when a node or the recorder died for good, 2 for bad arguments, 130 when interrupted).

Faults: a node that dies mid-job (SIGKILL, crash) is restarted with the same
parameters and durable state, up to ``--max-restarts`` times each; the job goes
on without printing a layer twice. A non-empty bag directory is refused without
``--force``.

Layout of a job directory ``DIR`` (``--bag``)::

    DIR/metadata.yaml, DIR/DIR_0.mcap       the recording (a rosbag2 bag)
    DIR/cell/job.json                       job id, the options that define the job, parts
    DIR/cell/state/<job>.{printer,controller,supervisor}.npz   durable node state
    DIR/cell/summary.json                   the supervisor's summary (every layer so far)
    DIR/resume_<k>/                         the recording of the k-th ``--resume`` (a rosbag2 bag)
    DIR/report.png

``silc-cell --resume DIR`` reindexes parts whose recorder was killed, restarts the
nodes on the job's options and durable state and continues after the last
completed layer, recording to the next ``DIR/resume_<k>``.

DDS stays on loopback (``msg_tools/data/fastdds_loopback.xml``); set
``SILC_DDS_LOOPBACK=0`` for a multi-host cell.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

from msg_tools.bag_writer import BagExistsError, prepare_bag_dir

from ..cell.auth import TOKEN_ENV
from ..cell.jobdir import JobLock, JobLocked, holder_pid
from ..laws.presets import ALGORITHMS, preset_key
from ..model.plant import NOISE_MODES
from ..ros import interface as ri
from ..ros.bag_record import RESUME_PREFIX, bag_parts, merged_record, save_part_key
from ..ros.replay_config import law_params, param
from . import campaign as camp
from .deploy import add_deployment_options, deployment_environment, run_token
from .model_option import add_cell_arguments, cell_controller_params
from .options import add_campaign_arguments, parse_float_list, parse_grid, parse_node_param, parse_test

EXIT_FAILED, EXIT_BAD_ARGS, EXIT_INTERRUPTED = 1, 2, 130
#: Exit codes of the supervisor that are the job's outcome (any other exit is a crash and is restarted).
SUPERVISOR_OUTCOMES = (0, EXIT_FAILED, EXIT_BAD_ARGS, EXIT_INTERRUPTED)
GRACE_S = 10.0
PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM):
    """A ``preexec_fn`` making the child get ``sig`` when this process dies (Linux ``PR_SET_PDEATHSIG``).

    Runs in the child between fork and exec, so it also covers SIGKILL of ``silc-cell``; if the
    parent died before the call, the child exits at once. ``prctl`` is looked up here, in the
    parent, so the child only calls it.
    """
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    parent = os.getpid()

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(EXIT_FAILED)
    return preexec


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="silc-cell", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run one e-jet printer cell job (printer, controller, supervisor, recorder as separate "
                    "ROS 2 processes),\nrecord it to an MCAP bag and write the seed A Fig. 4 report.",
        epilog="examples:\n  silc-cell --test 4 --layers 25 --seed 0 --bag out/cell_test4 --force\n"
               "  silc-cell --test 2 --grid 48x48 --namespace cell1 --bag out/c1 --report out/c1.png\n"
               "  silc-cell --algorithm no_silc --q 1 --s 0.03 --r 0.01 --bag out/nosilc\n"
               "  silc-cell --algorithm silc_mpc_constrained --pattern pad --margin-weight 0.2 --bag out/pad --force\n"
               "  silc-cell --pattern stopping-staircase --grid 48x48 --bag out/stairs --force\n"
               "  silc-cell --builds 3 --pattern pad --layers 25 --bag out/pad_campaign --force   # a print campaign\n"
               "  silc-cell replay out/pad --node controller      # regression: recompute the maps from the bag\n"
               "  silc-cell ctl status                             # job control (silc-cell ctl --help)\n\n"
               "a cell across hosts (README \"Deployment\"; the same SILC_CELL_TOKEN exported on each host):\n"
               "  msg-tools discovery-server --address 10.0.0.3                 # on host C\n"
               "  silc-cell --nodes printer --discovery-server 10.0.0.3:11811 --bag out/j   # host A\n"
               "  silc-cell --nodes controller --discovery-server 10.0.0.3:11811 --bag out/j   # host B\n"
               "  silc-cell --nodes supervisor,recorder --discovery-server 10.0.0.3:11811 --bag out/j   # host C\n\n"
               "DDS runs on loopback unless --discovery-server / --peers (or ROS_DISCOVERY_SERVER, SILC_DDS_PEERS) "
               "select a cell across hosts; SILC_DDS_LOOPBACK=0 leaves DDS to you. ROS_DOMAIN_ID is honoured.")
    p.add_argument("--test", default="4", type=parse_test,
                   help="seed A Table 1 preset 1..6 (default 4: SILC-MPC N=2 P_N=1)")
    p.add_argument("--layers", type=int, default=25, help="layers of the job (default 25)")
    p.add_argument("--seed", type=int, default=0, help="printer random seed (default 0)")
    p.add_argument("--bag", help="bag directory to write (default out/cell-<job id>)")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty bag directory")
    p.add_argument("--namespace", default="", help="ROS namespace of the cell, e.g. cell1 (default: root)")
    p.add_argument("--report", help="PNG report path (default <bag>/report.png)")
    p.add_argument("--no-report", action="store_true", help="do not write the PNG report")
    p.add_argument("--grid", type=parse_grid, default=(100, 100), metavar="ROWSxCOLS", help="grid (default 100x100)")
    p.add_argument("--algorithm", choices=ALGORITHMS,
                   help="law: with --q/--s/--r any of these; with a preset its own law or silc_mpc_constrained")
    p.add_argument("--q", type=parse_float_list, help="error weights q_Δe,q_1,...,q_N (with --s and --r)")
    p.add_argument("--s", type=parse_float_list, help="input weights s_1..s_N")
    p.add_argument("--r", type=parse_float_list, help="input-change weights r_1..r_N")
    p.add_argument("--terminal", type=float, help="terminal weight P_N")
    p.add_argument("--n-mpc", type=int, help="SILC-MPC horizon (checked against the weights)")
    p.add_argument("--pattern", default="flat", metavar="PATTERN",
                   help="desired topography, as silc-sim --pattern: flat, pad, ring, staircase, stopping-staircase, "
                        "or a .npy / grayscale .png heightmap (full scale = 150 nm per layer, black = no film); "
                        "recorded in the bag (job_reference) and kept with the job for --resume (default flat)")
    p.add_argument("--keep-out", metavar="MASK",
                   help=".npy/.png mask of the grid, nonzero = nothing may be printed there (needs silc_mpc, "
                        "i.e. --test 4..6, or silc_mpc_constrained)")
    weights = p.add_mutually_exclusive_group()
    weights.add_argument("--margin-weight", type=float, metavar="M",
                         help="silc_mpc_constrained: weight in [0, 1] of the predicted errors off the film (eq. W1)")
    weights.add_argument("--error-weights", metavar="FILE",
                         help="silc_mpc_constrained: explicit error weight W(x, y) >= 0, .npy or grayscale .png "
                              "(white = 1), one value per pixel")
    p.add_argument("--roughness-weight", type=float, metavar="L",
                   help="silc_mpc_constrained: weight L >= 0 of the film variance of every predicted error (eq. R1)")
    p.add_argument("--noise-mode", choices=NOISE_MODES, help="printer kernel noise mode")
    p.add_argument("--run-to-run", action="store_true", help="seed B run-to-run mode")
    p.add_argument("--printer-param", action="append", default=[], metavar="NAME:=VALUE", type=parse_node_param,
                   help="extra printer_node parameter, repeatable, checked by the node (printer_node --help), "
                        "e.g. interval_halfwidth:=0.25 or kernel_offset:=[...] (25 taps, nm/µm)")
    p.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE", type=parse_node_param,
                   help="extra controller_node parameter, repeatable (controller_node --help), "
                        "e.g. first_pulse_width_us:=700.0")
    p.add_argument("--job-id", help="job id (default generated)")
    p.add_argument("--layer-timeout", type=float, help="supervisor wait per layer, s (default 10; kept by --resume)")
    p.add_argument("--max-retries", type=int, help="re-publication requests per layer (default 3; kept by --resume)")
    p.add_argument("--state-dir", help="durable node state directory (default <bag>/cell/state)")
    p.add_argument("--resume", metavar="DIR",
                   help="continue the interrupted job recorded in DIR (its options come from DIR/cell/job.json; "
                        "the continuation is recorded to DIR/resume_<k>)")
    p.add_argument("--max-restarts", type=int,
                   help="restarts per node (printer, controller, supervisor) that dies or fails mid-job "
                        "(default 3; kept by --resume)")
    p.add_argument("--pace", type=float,
                   help="shortest time between two layers, s (emulated print time; default 0; kept by --resume; "
                        "change it live with: silc-cell ctl pace S)")
    p.add_argument("--summary-json", help="write the supervisor's JSON summary here")
    p.add_argument("--bag-compression", choices=("auto", "zstd", "none"), default="auto",
                   help="MCAP chunk compression of the bag (default auto: zstd up to 512x512, none above, where "
                        "zstd costs the recorder ~50 ms per layer and saves ~40 %% of the bytes: 208 instead of "
                        "357 MB for 25 layers at 1024x1024, benchmarks/bench_cell.py)")
    add_deployment_options(p)
    p.add_argument("--log-level", choices=("debug", "info", "warn", "error"),
                   help="ROS log level of printer and controller (default warn; kept by --resume)")
    p.add_argument("--foxglove", nargs="?", type=int, const=8765, metavar="PORT",
                   help="also serve the cell live to Foxglove (msg-tools foxglove on ws://127.0.0.1:PORT, default "
                        "8765; layout: share/silc_ros/config/foxglove_layout.json, or <bag>/cell/ for this cell). "
                        "The job starts once the bridge is subscribed to every cell topic, so every layer reaches "
                        "it; a bridge that exits (port taken) stops the job")
    add_campaign_arguments(p, "a print campaign: K builds of the same part in one run, one bag; build b (0..K-1) is "
                              "the job <id>-b<b> on a fresh substrate, the controller learns from build to build "
                              "(--b2b-*); kept by --resume (docs/ros_cell.md#print-campaigns)")
    add_cell_arguments(p)
    return p


#: Largest grid (pixels) whose bag ``--bag-compression auto`` compresses (a 512 x 512 map is 1 MiB).
ZSTD_MAX_PIXELS = 512 * 512


def bag_compression(choice: str, grid: tuple[int, int]) -> str:
    """The recorder's ``--compression`` for ``--bag-compression choice`` on ``grid`` (``auto``: by size)."""
    if choice != "auto":
        return choice
    return "zstd" if grid[0] * grid[1] <= ZSTD_MAX_PIXELS else "none"


def _param(name: str, value: object) -> list[str]:
    return ["-p", param(name, value)]


class Cell:
    """The child processes of one job and their orderly (or forced) shutdown."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self.stop_requested = ""
        self.preexec = die_with_parent(signal.SIGTERM)   # SIGTERM: the recorder finalises the bag

    def start(self, name: str, cmd: list[str], stdout=None) -> subprocess.Popen:
        proc = subprocess.Popen(cmd, env=self.env, stdout=stdout, stdin=subprocess.DEVNULL,
                                start_new_session=True, text=stdout is not None, preexec_fn=self.preexec)
        self.procs[name] = proc
        return proc

    def signal(self, name: str, sig: int) -> None:
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, names: Sequence[str], timeout: float = GRACE_S) -> None:
        """SIGINT ``names`` (process groups), wait, SIGKILL whatever is left."""
        for name in names:
            self.signal(name, signal.SIGINT)
        deadline = time.monotonic() + timeout
        for name in names:
            proc = self.procs.get(name)
            if proc is None:
                continue
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f"silc-cell: {name} did not stop within {timeout:g} s; killing it", file=sys.stderr)
                self.signal(name, signal.SIGKILL)
                proc.wait(timeout=5)

    def kill_all(self) -> None:
        for name in self.procs:
            self.signal(name, signal.SIGKILL)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass


def _forward(stream, prefix: str = "", only: str | None = None,
             seen: tuple[str, threading.Event] | None = None) -> threading.Thread:
    def run() -> None:
        for line in iter(stream.readline, ""):
            if seen is not None and seen[0] in line:
                seen[1].set()
            if only is None or only in line:
                sys.stdout.write(prefix + line)
                sys.stdout.flush()
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


#: Job options stored in ``<bag>/cell/job.json`` and reused by ``--resume`` (they define the job).
JOB_OPTIONS = ("test", "layers", "seed", "namespace", "grid", "algorithm", "q", "s", "r", "terminal", "n_mpc",
               "noise_mode", "run_to_run", "printer_param", "controller_param", "job_id", "state_dir",
               "pattern", "keep_out", "margin_weight", "error_weights", "roughness_weight", *camp.CAMPAIGN_OPTIONS)
#: Files of the job's reference and error weights in ``<bag>/cell/`` (what --resume's nodes read).
REFERENCE_FILE, WEIGHTS_FILE = "reference.npz", "error_weights.npy"
CELL_DIR, JOB_FILE = "cell", "job.json"
NODES = ("printer", "controller", "supervisor")


def job_file(bag: Path) -> Path:
    """``<bag>/cell/job.json``: the job id, the options that define the job, and its parts."""
    return bag / CELL_DIR / JOB_FILE


def _write_job_file(bag: Path, args: argparse.Namespace, parts: list[str]) -> None:
    path = job_file(bag)
    path.parent.mkdir(parents=True, exist_ok=True)
    options = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(args).items() if k in JOB_OPTIONS}
    run = {k: getattr(args, k) for k in RUN_OPTIONS}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"job_id": args.job_id, "options": options, "run_options": run, "parts": parts},
                              indent=2))
    os.replace(tmp, path)


def _load_resume(args: argparse.Namespace) -> tuple[argparse.Namespace, Path, Path, list[str]]:
    """``(args of the job, job bag dir, new part dir, parts)`` for ``--resume DIR`` (json.loads only)."""
    bag = Path(args.resume)
    path = job_file(bag)
    if not bag.is_dir():
        raise ValueError(f"cannot resume {bag}: no such directory")
    if not path.exists():
        raise ValueError(f"cannot resume {bag}: no job was started there (no {path}: the cell stopped before "
                         "recording began); start it again without --resume")
    try:
        job = json.loads(path.read_text())
        options = dict(job["options"])
        parts = list(job["parts"])
        run = dict(job.get("run_options", {}))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"cannot resume {bag}: {path} is unreadable ({exc})") from None
    for name in camp.CAMPAIGN_OPTIONS:       # a job of an earlier version: not a campaign, whatever is given now
        options.setdefault(name, "lpv" if name == "b2b_model" else None)
    unknown = set(options) - set(JOB_OPTIONS)
    if unknown:
        raise ValueError(f"cannot resume {bag}: unknown options {sorted(unknown)} in {path}")
    if options.get("grid") is not None:
        options["grid"] = tuple(int(v) for v in options["grid"])
    for key, value in options.items():
        setattr(args, key, value)
    apply_run_defaults(args, run)
    ri.check_job_id(args.job_id)
    numbers = [int(p.name[len(RESUME_PREFIX):]) for p in bag_parts(bag)[1:]]
    part = bag / f"{RESUME_PREFIX}{max(numbers, default=0) + 1}"
    return args, bag, part, parts


def _complete_parts(bag: Path) -> None:
    """Reindex every part of the job whose recorder was killed (no summary/footer)."""
    from msg_tools.bag_reader import find_mcap_file, has_footer
    from msg_tools.bag_writer import recorder_alive
    from msg_tools.reindex import reindex
    for part in bag_parts(bag):
        try:
            mcap = find_mcap_file(part)
        except (FileNotFoundError, OSError):
            continue
        if mcap.is_file() and recorder_alive(mcap):
            raise JobLocked(part, 0)
        if mcap.is_file() and not has_footer(mcap):
            result = reindex(part)
            print(f"silc-cell: {part} was incomplete (recorder killed); reindexed: {result.message_count} "
                  f"messages recovered, original kept as {result.backup_path}", flush=True)


def _part_pictures(record) -> dict:
    """The part's pictures of a recorded job for ``write_report``: its scans, ``g_d(L)``, the pitch."""
    printed = [layer for layer in record.scans if layer >= 1]
    if 0 not in record.scans or not printed:
        return {}
    reference = record.job_reference()       # the recorded reference (a pattern), or the flat film
    last = 1 if record.run_to_run else max(printed)
    pattern = record.custom_data.get("pattern", "flat")
    return {"scans_nm": record.scans, "desired_nm": reference.total_nm(last),
            "pitch_um": float(record.printer_config.get("pitch_um", 1.0)),
            "part_label": f"the part: AFM scans of {len(printed)} layers recorded in the bag"
                          + ("" if pattern == "flat" else f" (pattern {pattern})")}


def _write_report(bag: Path, report: Path, namespace: str, title: str, summary: Path) -> None:
    from ..model.metrics import LayerMetrics
    from ..report import write_report
    try:
        record = merged_record(bag, namespace)
        metrics = record.metrics()
        source = "bag"
        if summary.exists():   # layers lost with a killed recorder: the supervisor measured them live
            live = [LayerMetrics(**m) for m in json.loads(summary.read_text()).get("metrics", [])]
            if len(live) > len(metrics):
                metrics, source = live, "supervisor summary (some layers are missing from the bag)"
        if not metrics:
            raise ValueError("no printed layer recorded")
        png = write_report(metrics, report, title, **_part_pictures(record))
        print(f"silc-cell: report ({len(metrics)} layers, from the {source}): {png}", flush=True)
    except (ValueError, OSError, KeyError, TypeError) as exc:
        print(f"silc-cell: no report: {exc}", file=sys.stderr)


FOXGLOVE_UNITS = {ri.TOPOGRAPHY_SCAN: "nm", ri.TOPOGRAPHY_IMAGE: "nm", ri.PULSE_WIDTH_MAP: "us"}
FOXGLOVE_LAYOUT = "foxglove_layout.json"


def foxglove_layout_json(namespace: str) -> str:
    """The Foxglove layout of the cell in ``namespace`` (``config/foxglove_layout.json`` is the root one's)."""
    from msg_tools.foxglove import field_name, grid_topic, status_key, values_topic

    from ..report.foxglove_layout import CellTopics, cell_layout
    diagnostics = ri.topic_path(namespace, ri.DIAGNOSTICS)
    return cell_layout(CellTopics(
        grid=grid_topic(ri.topic_path(namespace, ri.TOPOGRAPHY_SCAN)),
        image=ri.topic_path(namespace, ri.TOPOGRAPHY_IMAGE), values=values_topic(diagnostics),
        diagnostics=diagnostics, job_command=ri.topic_path(namespace, ri.JOB_COMMAND),
        metrics=status_key(ri.DIAG_SUPERVISOR_METRICS), progress=status_key(ri.DIAG_SUPERVISOR_PROGRESS),
        grid_field=field_name(FOXGLOVE_UNITS[ri.TOPOGRAPHY_SCAN]), hardware_id="/" + namespace.strip("/")))


def _start_foxglove(cell: Cell, port: int, namespace: str, bag: Path, recording: threading.Event) -> None:
    """The Foxglove bridge as one more child serving the cell's topics (scans, images in nm; maps in µs).

    The cell's layout goes to ``<bag>/cell/foxglove_layout.json`` once the recorder has made the bag.
    """
    layout = bag / CELL_DIR / FOXGLOVE_LAYOUT

    def write_layout() -> None:
        if recording.wait(timeout=60):
            layout.parent.mkdir(parents=True, exist_ok=True)
            layout.write_text(foxglove_layout_json(namespace))
            print(f"silc-cell: Foxglove layout of this cell: {layout}", flush=True)
    threading.Thread(target=write_layout, daemon=True).start()
    command = [sys.executable, "-m", "msg_tools.cli", "foxglove", "--port", str(port),
               *(f"--unit={ri.topic_path(namespace, topic)}={unit}" for topic, unit in FOXGLOVE_UNITS.items()),
               *(ri.topic_path(namespace, topic) for topic in ri.CELL_TOPICS)]
    proc = cell.start("foxglove", command, stdout=subprocess.PIPE)
    _forward(proc.stdout, "silc-cell: ", only="foxglove: serving")


# -- silc-cell ctl: job control from a second terminal ---------------------------------------------
CTL_VERBS = ("status", "pause", "resume", "abort", "pace")


def build_ctl_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="silc-cell ctl", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Control the job of a running cell through its supervisor's services "
                    "(std_srvs/srv/Trigger ~/status, ~/pause, ~/resume, ~/abort; pace sets the live "
                    "parameter pace_s).",
        epilog="examples:\n  silc-cell ctl status\n  silc-cell ctl pause --namespace cell1\n"
               "  silc-cell ctl resume --namespace cell1\n  silc-cell ctl pace 0.5\n  silc-cell ctl abort\n\n"
               "exit code: 0 done, 1 refused by the supervisor, 2 no supervisor answered.")
    p.add_argument("verb", choices=CTL_VERBS, help="what to do")
    p.add_argument("value", nargs="?", type=float, help="for pace: seconds between two layers")
    p.add_argument("--namespace", default="", help="ROS namespace of the cell, e.g. cell1 (default: root)")
    p.add_argument("--timeout", type=float, default=10.0, help="wait for the supervisor, s (default 10)")
    return p


def ctl_main(argv: Sequence[str]) -> int:
    args = build_ctl_parser().parse_args(argv)
    if (args.verb == "pace") != (args.value is not None):
        print("silc-cell ctl: pace takes one value in seconds (and only pace takes a value)", file=sys.stderr)
        return EXIT_BAD_ARGS
    from msg_tools.lifecycle import call_service as _call
    from msg_tools.runtime import ros_node
    service = ri.topic_path(args.namespace, f"supervisor_node/{'set_parameters' if args.verb == 'pace' else args.verb}")
    with ros_node("silc_cell_ctl") as (node, flag):
        if args.verb == "pace":
            from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
            from rcl_interfaces.srv import SetParameters
            request = SetParameters.Request(parameters=[Parameter(name="pace_s", value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=float(args.value)))])
            result = _call(node, flag, SetParameters, service, request, args.timeout)
            answer = None if result is None else (result.results[0].successful,
                                                  f"pace_s = {args.value:g} s" if result.results[0].successful
                                                  else result.results[0].reason)
        else:
            from std_srvs.srv import Trigger
            result = _call(node, flag, Trigger, service, Trigger.Request(), args.timeout)
            answer = None if result is None else (result.success, result.message)
    if answer is None:
        print(f"silc-cell ctl: no supervisor answered on {service} within {args.timeout:g} s "
              "(is the cell running? same ROS_DOMAIN_ID and --namespace?)", file=sys.stderr)
        return EXIT_BAD_ARGS
    ok, message = answer
    if args.verb == "status" and ok:
        status = json.loads(message)
        nodes = ", ".join(f"{k} {v}" for k, v in status.pop("nodes", {}).items())
        if status.get("campaign"):       # a build of a campaign: its index, and which of how many it is
            status["build"] = f"{status['build']} (build {status['build'] + 1} of {status.pop('builds')}, " \
                              f"{status.pop('completed_builds', 0)} done)"
        for key, value in status.items():
            if value not in ("", None):
                print(f"{key}: {value}")
        if nodes:
            print(f"nodes: {nodes}")
    else:
        print(message, file=sys.stdout if ok else sys.stderr)
    return 0 if ok else EXIT_FAILED


def validate_job(args: argparse.Namespace):
    """``(design, reference, error weights)`` of the job's options, every option checked before any process starts.

    Uses the one reference builder (:func:`~silc_ros.model.patterns.job_reference`) and the one
    design builder (:func:`~silc_ros.laws.design.build_design`) of ``silc-sim``, and the printer
    configuration the nodes will build, so a bad combination is one line and exit 2 here, not a
    node failing its ``configure``.
    """
    from ..laws.design import DesignOptions, build_design
    from ..loop.simulator import design_law
    from ..model.patterns import job_reference, read_error_weights
    from ..model.plant import PrinterConfig
    if args.layers < 1:
        raise ValueError("--layers must be at least 1")
    camp.validate_campaign(args)
    if args.max_restarts < 0 or args.pace < 0 or args.max_retries < 0 or args.layer_timeout <= 0:
        raise ValueError("--max-restarts, --max-retries and --pace must be nonnegative, --layer-timeout positive")
    explicit = any(v is not None for v in (args.q, args.s, args.r))
    rows, cols = args.grid
    try:
        config = PrinterConfig(rows=rows, cols=cols, seed=args.seed, run_to_run=args.run_to_run,
                               **({"noise_mode": args.noise_mode} if args.noise_mode else {}))
    except ValueError as exc:
        raise ValueError(f"--grid {rows}x{cols}: {exc}") from None
    saved, saved_weights = _saved_file(args, REFERENCE_FILE), _saved_file(args, WEIGHTS_FILE)
    try:
        reference = job_reference(saved or args.pattern, config.shape, keep_out=None if saved else args.keep_out)
        weights = None if args.error_weights is None else read_error_weights(saved_weights or args.error_weights)
    except OSError as exc:
        raise ValueError(f"--pattern/--keep-out/--error-weights: {exc}") from None
    options = DesignOptions(preset=None if explicit else args.test, algorithm=args.algorithm,
                            q=args.q, s=args.s, r=args.r, terminal=args.terminal, n_mpc=args.n_mpc,
                            margin_weight=args.margin_weight, error_weight_map=weights,
                            roughness_weight=args.roughness_weight or 0.0)
    design = build_design(options, calibration=config.calibration, reference=reference)
    try:
        design_law(design, config)
    except ValueError as exc:
        raise ValueError(f"the law cannot be designed on a {rows}x{cols} grid: {exc}") from None
    return design, reference, weights


def _saved_file(args: argparse.Namespace, name: str) -> str | None:
    """``<bag>/cell/<name>`` of a resumed job that has it (its reference or weights when it started)."""
    if not args.resume:
        return None
    path = Path(args.resume) / CELL_DIR / name
    return str(path.resolve()) if path.exists() else None


def _absolute(path: str | None) -> str | None:
    return None if path is None else str(Path(path).resolve())


def reference_params(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """``(controller, supervisor)`` parameters of the job's reference and error weights.

    A new job passes the pattern as given (files as absolute paths; each node builds the reference
    with the same function); a resumed job the files saved in ``<bag>/cell/`` when it started.
    """
    saved = _saved_file(args, REFERENCE_FILE) if args.pattern != "flat" or args.keep_out else None
    if saved:
        pattern, keep_out = saved, None
    else:
        file = args.pattern.lower().endswith((".npy", ".png", ".npz"))
        pattern, keep_out = (_absolute(args.pattern) if file else args.pattern), _absolute(args.keep_out)
    weights = None if args.error_weights is None else _saved_file(args, WEIGHTS_FILE) or _absolute(args.error_weights)
    common = [] if pattern == "flat" and keep_out is None else _param("pattern", pattern)
    if keep_out is not None:
        common += _param("keep_out", keep_out)
    return common + ([] if weights is None else _param("error_weights", weights)), common


def _save_reference(bag: Path, reference, weights) -> None:
    """Keep the job's reference (and error weights) in ``<bag>/cell/`` for ``--resume`` (once)."""
    import numpy as np

    from ..model.patterns import save_reference
    if not (bag / CELL_DIR / REFERENCE_FILE).exists():
        save_reference(bag / CELL_DIR / REFERENCE_FILE, reference)
    if weights is not None and not (bag / CELL_DIR / WEIGHTS_FILE).exists():
        np.save(bag / CELL_DIR / WEIGHTS_FILE, np.asarray(weights, dtype=float))


def job_custom_data(args: argparse.Namespace, design, printer: list[str], controller: list[str]) -> list[str]:
    """``--custom-data KEY=VALUE`` of the recorder: the job's metadata, so a bag knows its job by itself.

    ``printer_params`` / ``controller_params`` are the nodes' job-defining parameters in the
    ``-p NAME:=VALUE`` form (paste them after ``--ros-args``); the reference itself is the bag's
    ``job_reference`` topic.
    """
    from importlib.metadata import PackageNotFoundError, version
    try:
        package_version = version("silc_ros")
    except PackageNotFoundError:
        package_version = "unknown"
    pattern = args.pattern + (f" + keep-out {Path(args.keep_out).name}" if args.keep_out else "")
    data = {"job_id": args.job_id, "layers": args.layers, "seed": args.seed, "grid": f"{args.grid[0]}x{args.grid[1]}",
            "test": "" if args.q is not None else preset_key(args.test), "law": design.label or design.algorithm,
            "pattern": pattern, "namespace": ri.topic_path(args.namespace, "")[:-1] or "/",
            "printer_params": _node_params_text(printer), "controller_params": _node_params_text(controller),
            "silc_ros_version": package_version}
    if camp.is_campaign(args):         # a campaign's jobs are its builds: <id>-b0 ..
        del data["job_id"]
        data = {**camp.custom_data(args), **data}
    return [arg for key, value in data.items() for arg in ("--custom-data", f"{key}={value}")]


#: Node parameters that depend on the machine or the run, not on the job (left out of the bag's metadata).
LOCAL_PARAMS = ("state_dir", "history_bag", "autostart", "pattern", "keep_out", "error_weights")


def _node_params_text(args: list[str]) -> str:
    """``-p a:=1 -p b:=2`` of a node's ``-p`` arguments, without :data:`LOCAL_PARAMS` (shell-quoted)."""
    import shlex
    items = [args[i + 1] for i in range(len(args) - 1) if args[i] == "-p"]
    return " ".join(f"-p {shlex.quote(item)}" for item in items if item.partition(":=")[0] not in LOCAL_PARAMS)


#: Run options (not part of the job's definition) that ``--resume`` carries over unless given again.
RUN_OPTIONS = {"pace": 0.0, "layer_timeout": 10.0, "max_retries": 3, "max_restarts": 3, "log_level": "warn"}


def apply_run_defaults(args: argparse.Namespace, stored: dict | None = None) -> None:
    """Fill the run options not given on the command line: from the job (``--resume``), else the defaults."""
    for name, default in RUN_OPTIONS.items():
        if getattr(args, name) is None:
            setattr(args, name, (stored or {}).get(name, default))


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["ctl"]:
        return ctl_main(argv[1:])
    if argv[:1] == ["replay"]:
        from .replay import main as replay_main
        return replay_main(argv[1:])
    args = build_parser().parse_args(argv)
    resume_parts: list[str] | None = None
    try:
        if args.resume:
            args, bag, part, resume_parts = _load_resume(args)
        else:
            args.job_id = ri.check_job_id(args.job_id) if args.job_id else \
                camp.new_campaign_id() if camp.is_campaign(args) else ri.new_job_id()
            bag = part = Path(args.bag or f"out/cell-{args.job_id}")
        cell_controller_params(args)
        apply_run_defaults(args)
        design, reference, error_weights = validate_job(args)
        job_id = args.job_id
        env = dict(os.environ)
        deployment_environment(args, env)     # loopback, or the multi-host switch (msg_tools.dds)
        # this run's key: the cell's processes sign what they publish and refuse what is unsigned
        token = run_token(args, env)         # kept in the job directory (0600) once the recorder runs
    except ValueError as exc:
        print(f"silc-cell: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGS
    holder = holder_pid(bag)
    if holder:
        print(f"silc-cell: {JobLocked(bag, max(holder, 0))}", file=sys.stderr)
        return EXIT_BAD_ARGS
    if resume_parts is None:
        try:
            prepare_bag_dir(bag, force=args.force)
        except BagExistsError:
            print(f"silc-cell: bag directory {bag} exists and is not empty (use --force to overwrite)",
                  file=sys.stderr)
            return EXIT_BAD_ARGS
    try:
        lock = JobLock(bag)                   # held until this process ends (released by the kernel)
    except JobLocked as exc:
        print(f"silc-cell: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGS
    if resume_parts is not None:
        try:
            _complete_parts(bag)
        except JobLocked as exc:
            lock.release()
            print(f"silc-cell: {exc} (its recorder is still writing; nothing was reindexed)", file=sys.stderr)
            return EXIT_BAD_ARGS
    report = None if args.no_report else Path(args.report) if args.report else bag / "report.png"
    summary_json = Path(args.summary_json).resolve() if args.summary_json else \
        (bag / CELL_DIR / "summary.json").resolve()

    package_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    hosted = tuple(args.nodes)                 # the processes of the cell that run on this host
    serving = "supervisor" not in hosted       # then this host serves its nodes until stopped

    # kept with the bag (so --resume finds it); a given --state-dir is stored in the job file
    state_dir = args.state_dir or str((bag / CELL_DIR / "state").resolve())
    rows, cols = args.grid
    ns = ri.topic_path(args.namespace, "")[:-1] or "/"
    ros_common = ["--ros-args", "-r", f"__ns:={ns}"]
    grid = _param("rows", rows) + _param("cols", cols) + _param("run_to_run", args.run_to_run)
    job = _param("state_dir", state_dir)
    managed = _param("autostart", False)       # the supervisor drives their lifecycle
    printer = ros_common + ["--log-level", args.log_level] + grid + job + managed + _param("seed", args.seed)
    if args.noise_mode:
        printer += _param("noise_mode", args.noise_mode)
    for item in args.printer_param:
        printer += ["-p", item]
    controller_reference, supervisor_reference = reference_params(args)
    controller = ros_common + ["--log-level", args.log_level] + grid + job + managed \
        + _param("history_bag", str(bag.resolve())) + controller_reference \
        + [arg for item in law_params(vars(args)) + camp.controller_params(args) for arg in ("-p", item)]
    supervisor = ros_common + _param("layers", args.layers) + _param("rows", rows) + _param("cols", cols) \
        + _param("job_id", job_id) \
        + _param("extra_subscribers", 1 + (args.foxglove is not None)) + _param("run_to_run", args.run_to_run) \
        + _param("layer_timeout_s", float(args.layer_timeout)) + _param("max_retries", args.max_retries) \
        + job + _param("pace_s", float(args.pace)) + _param("summary_json", str(summary_json)) \
        + ["-p", "managed_nodes:=[printer_node,controller_node]"] + supervisor_reference \
        + _param("recorder_status", ri.topic_path(args.namespace, ri.RECORDER_STATUS)) \
        + [arg for item in camp.supervisor_params(args) for arg in ("-p", item)]
    topics = [ri.topic_path(args.namespace, t) for t in ri.CELL_TOPICS]
    py = sys.executable
    commands = {"printer": [py, "-m", "silc_ros.ros.printer_node", *printer],
                "controller": [py, "-m", "silc_ros.ros.controller_node", *controller],
                "supervisor": [py, "-m", "silc_ros.ros.supervisor_node", *supervisor]}

    cell = Cell(env)
    interrupted: list[str] = []
    restarts = dict.fromkeys(NODES, 0)

    def on_signal(signum: int, _frame: object) -> None:
        interrupted.append(signal.Signals(signum).name)
        cell.signal("supervisor", signal.SIGINT)

    def launch(name: str) -> subprocess.Popen:
        proc = cell.start(name, commands[name])
        print(f"silc-cell: started {name}_node (pid {proc.pid})", flush=True)
        return proc

    def respawn(name: str, rc: int) -> bool:
        """Restart a node that died (killed, crashed) while the job runs; False once out of restarts."""
        how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exited with code {rc}"
        if rc == EXIT_BAD_ARGS or restarts[name] >= args.max_restarts or interrupted:
            return False
        restarts[name] += 1
        print(f"silc-cell: {name}_node {how}; restarting it with its durable state "
              f"(restart {restarts[name]}/{args.max_restarts})", file=sys.stderr, flush=True)
        launch(name)
        return True

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    code = 1
    recording = threading.Event()
    try:
        what = f"resuming into {part}" if resume_parts is not None else f"bag {bag}"
        kind = f"campaign {job_id}: {args.builds} builds of" if camp.is_campaign(args) else f"job {job_id}:"
        if serving:     # the job (and its id) is the supervisor's host's
            kind, what = f"serving {', '.join(hosted)}:", f"job directory {bag}, until Ctrl-C / SIGTERM"
        print(f"silc-cell: {kind} {design.label}, {args.layers} layers, grid {rows}x{cols}, seed {args.seed}, "
              f"namespace {ns}, ROS_DOMAIN_ID {env.get('ROS_DOMAIN_ID', '0')}; {what}", flush=True)
        # the recorder creates its (empty) part directory itself and refuses a non-empty one
        record = [py, "-m", "msg_tools.cli", "record", "-o", str(part), *topics,
                  "--compression", bag_compression(args.bag_compression, args.grid),
                  "--status-topic", ri.topic_path(args.namespace, ri.RECORDER_STATUS), "--status-key-env", TOKEN_ENV,
                  *job_custom_data(args, design, printer, controller)]
        rec = cell.start("recorder", record, stdout=subprocess.PIPE) if "recorder" in hosted else None
        if rec is not None:
            _forward(rec.stdout, "silc-cell: ", only="record: wrote", seen=("record: recording", recording))
        if args.foxglove is not None:
            _start_foxglove(cell, args.foxglove, args.namespace, bag, recording)
        for name in NODES:
            if name in hosted:
                launch(name)
        parts = (resume_parts or []) + [str(part.relative_to(bag)) if part != bag else "."]
        job_written = False
        while True:
            if not job_written and recording.is_set():
                _write_job_file(bag, args, parts)
                _save_reference(bag, reference, error_weights)
                if token is not None:
                    save_part_key(bag, part, token)
                job_written = True
            if serving and interrupted:      # stopped by a signal, or a node lost for good
                code = 0 if interrupted[0].startswith("SIG") and len(interrupted) == 1 else \
                    EXIT_BAD_ARGS if any(i.endswith(" configuration") for i in interrupted) else EXIT_FAILED
                break
            rc = cell.procs["supervisor"].poll() if not serving else None
            if rc is not None:
                if rc not in SUPERVISOR_OUTCOMES and respawn("supervisor", rc):
                    continue
                code = rc
                break
            for name in ("recorder", "printer", "controller", "foxglove"):
                rc = cell.procs[name].poll() if name in cell.procs else None
                if rc is not None and not interrupted:
                    if name not in ("recorder", "foxglove") and respawn(name, rc):
                        continue
                    if rc == EXIT_BAD_ARGS and name != "recorder":
                        interrupted.append(f"{name}_node configuration")
                    else:
                        print(f"silc-cell: {name} exited early with code {rc}; stopping the job", file=sys.stderr)
                        interrupted.append(f"{name} exit")
                    cell.signal("supervisor", signal.SIGINT)
            time.sleep(0.1)
        if not job_written and recording.is_set():
            _write_job_file(bag, args, parts)
            if token is not None:
                save_part_key(bag, part, token)
        time.sleep(0.2)   # let the last samples reach the recorder
        cell.stop(["printer", "controller"])
        cell.stop(["recorder", "foxglove"])
        configuration = code == EXIT_BAD_ARGS or any(i.endswith(" configuration") for i in interrupted)
        if serving:
            pass                   # decided above
        elif interrupted and interrupted[0].startswith("SIG"):
            code = EXIT_INTERRUPTED
        elif configuration:        # a node refused its parameters: resuming cannot help
            code = EXIT_BAD_ARGS
        elif interrupted:          # a node died under the supervisor and could not be restarted
            code = EXIT_FAILED
        wall = time.monotonic() - started
        restarted = ", ".join(f"{n} {k}x" for n, k in restarts.items() if k)
        kind = f"serving {', '.join(hosted)}" if serving else \
            f"campaign {job_id}" if camp.is_campaign(args) else f"job {job_id}"
        outcome = ("stopped" if serving else "done") if code == 0 else f"FAILED (exit code {code})"
        print(f"silc-cell: {kind} {outcome} in {wall:.1f} s"
              f"{'; restarted ' + restarted if restarted else ''}; {'job directory' if serving else 'bag'}: {bag}",
              flush=True)
        if code == EXIT_BAD_ARGS:
            print("silc-cell: a node refused the job's configuration (its line above says why); fix the options "
                  "and start the job again", file=sys.stderr, flush=True)
        elif code != 0 and job_written:
            print(f"silc-cell: continue it with: silc-cell --resume {bag}", flush=True)
        if report is not None and (bag / "metadata.yaml").exists() and camp.is_campaign(args):
            camp.write_campaign_report(bag, report, args.namespace, job_id, args.builds,
                                       f"{design.label} + build-to-build ({args.b2b_model}), seed {args.seed}",
                                       summary_json)
        elif report is not None and (bag / "metadata.yaml").exists():
            _write_report(bag, report, args.namespace,
                          f"{design.label if not args.algorithm else args.algorithm} — job {job_id}, seed {args.seed}",
                          summary_json)
        return code
    finally:
        cell.kill_all()
        lock.release()
        for sig, old in previous.items():
            signal.signal(sig, old)


if __name__ == "__main__":
    sys.exit(main())
