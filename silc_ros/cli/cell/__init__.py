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
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

from msg_tools.bag_writer import BagExistsError, prepare_bag_dir

from ...cell.jobdir import JobDir, JobLock, JobLocked, holder_pid
from ...errors import ExitCode, InputError
from ...ros import interface as ri
from ...ros.bag_record import bag_parts, merged_record  # noqa: F401 - the readers of a job directory, re-exported
from .. import campaign as camp
from ..deploy import add_deployment_options, deployment_environment, run_token
from ..exchange import add_exchange_options, virtual_lab_command
from ..model_option import add_cell_arguments, cell_controller_params
from ..options import (
    add_campaign_arguments,
    add_grid_option,
    add_law_options,
    add_namespace_option,
    add_pattern_options,
    add_printer_options,
    add_seed_options,
    make_parser,
    parse_node_param,
)
from .job import Job, apply_run_defaults, complete_parts, load_resume, save_reference, validate_job, write_job_file
from .launch import (
    NODES,
    bag_compression,
    cell_commands,
    check_foxglove_port,
    foxglove_command,
    foxglove_layout_json,
    namespace_path,
    recorder_command,
)
from .report import part_pictures, write_job_report
from .supervise import Cell, exit_code, forward

# the names tests and scripts use (silc_ros.cli.cell.X)
_part_pictures, _write_report = part_pictures, write_job_report


def build_parser() -> argparse.ArgumentParser:
    p = make_parser(
        "silc-cell",
        description="Run one e-jet printer cell job (printer, controller, supervisor, recorder as separate "
                    "ROS 2 processes),\nrecord it to an MCAP bag and write its report (the panels of Fig. 4 of "
                    "Afkhami et al. 2022).",
        epilog="examples:\n  silc-cell --test 4 --layers 25 --seed 0 --bag out/cell_test4 --force\n"
               "  silc-cell --test 2 --grid 48x48 --namespace cell1 --bag out/c1 --report out/c1.png\n"
               "  silc-cell --law no_silc --q 1 --s 0.03 --r 0.01 --bag out/nosilc\n"
               "  silc-cell --test 4 --law silc_mpc_constrained --pattern pad --margin-weight 0.2 --bag out/pad\n"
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
    law = p.add_argument_group("update law (one rule in every tool: --test N, or --law with --q --s --r)")
    add_law_options(law)
    job = p.add_argument_group("job")
    job.add_argument("--layers", type=int, default=25, metavar="L", help="layers of the job (default 25)")
    add_grid_option(job)
    add_seed_options(job)
    add_namespace_option(job)
    add_pattern_options(job)
    job.add_argument("--run-to-run", action="store_true",
                     help="the run-to-run experiment of Altın et al. (Sec. VII): every layer is one iteration "
                          "printed on a fresh substrate")
    add_printer_options(job)
    out = p.add_argument_group("bag and report")
    out.add_argument("--bag", metavar="DIR", help="job directory to write, a rosbag2 bag (default out/cell-<job id>)")
    out.add_argument("--force", action="store_true", help="overwrite a non-empty bag directory")
    out.add_argument("--report", metavar="PNG", help="PNG report path (default DIR/report.png)")
    out.add_argument("--no-report", action="store_true", help="do not write the PNG report")
    p.add_argument("--printer-param", action="append", default=[], metavar="NAME:=VALUE", type=parse_node_param,
                   help="extra printer_node parameter, repeatable, checked by the node (printer_node --help), "
                        "e.g. interval_halfwidth:=0.25 or kernel_offset:=[...] (25 taps, nm/µm)")
    p.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE", type=parse_node_param,
                   help="extra controller_node parameter, repeatable (controller_node --help), "
                        "e.g. first_pulse_width_us:=700.0")
    p.add_argument("--job-id", metavar="ID", help="job id (default generated)")
    p.add_argument("--layer-timeout", type=float, metavar="S",
                   help="supervisor wait per layer, s (default 10; kept by --resume)")
    p.add_argument("--max-retries", type=int, metavar="N",
                   help="re-publication requests per layer (default 3; kept by --resume)")
    p.add_argument("--state-dir", metavar="DIR", help="durable node state directory (default <bag>/cell/state)")
    p.add_argument("--resume", metavar="DIR",
                   help="continue the interrupted job recorded in DIR (its options come from DIR/cell/job.json; "
                        "the continuation is recorded to DIR/resume_<k>)")
    p.add_argument("--max-restarts", type=int, metavar="N",
                   help="restarts per node (printer, controller, supervisor) that dies or fails mid-job "
                        "(default 3; kept by --resume)")
    p.add_argument("--pace", type=float, metavar="S",
                   help="shortest time between two layers, s (emulated print time; default 0; kept by --resume; "
                        "change it live with: silc-cell ctl pace S)")
    p.add_argument("--summary-json", metavar="FILE", help="write the supervisor's JSON summary here")
    p.add_argument("--bag-compression", choices=("auto", "zstd", "none"), default="auto",
                   help="MCAP chunk compression of the bag (default auto: zstd up to 512x512, none above, where "
                        "zstd costs the recorder ~50 ms per layer and saves ~40 %% of the bytes: 208 instead of "
                        "357 MB for 25 layers at 1024x1024, benchmarks/bench_cell.py)")
    add_exchange_options(p)
    add_deployment_options(p)
    p.add_argument("--log-level", choices=("debug", "info", "warn", "error"),
                   help="ROS log level of printer and controller (default warn; kept by --resume)")
    p.add_argument("--foxglove", nargs="?", type=int, const=8765, metavar="PORT",
                   help="also serve the cell live to Foxglove (msg-tools foxglove on ws://127.0.0.1:PORT, default "
                        "8765; layout: share/silc_ros/config/foxglove_layout.json, or <bag>/cell/ for this cell). "
                        "The job starts once the bridge is subscribed to every cell topic, so every layer reaches "
                        "it; a bridge that exits (port taken) stops the job")
    add_campaign_arguments(p, "a print campaign: K builds of the same part in one run, one bag; build k (1..K) is "
                              "the job <id>-b<k> on a fresh substrate, the controller learns from build to build "
                              "(--b2b-*); kept by --resume (docs/ros_cell.md#print-campaigns)")
    add_cell_arguments(p)
    return p


def _new_or_resumed(args: argparse.Namespace) -> Job:
    """The job of the command line: a new one (its id drawn unless given) or ``--resume DIR``'s next part."""
    if args.resume:
        return load_resume(args)
    args.job_id = ri.check_job_id(args.job_id) if args.job_id else \
        camp.new_campaign_id() if camp.is_campaign(args) else ri.new_job_id()
    bag = Path(args.bag or f"out/cell-{args.job_id}")
    return Job(JobDir(bag), bag)


def _finished(job: Job, args: argparse.Namespace) -> str:
    """What says a resumed job is already done (its summary in the job directory), else ``""``."""
    summary = job.dir.summary()
    if not summary or summary.get("job_id") != args.job_id or summary.get("outcome") != "done":
        return ""
    if summary.get("campaign"):
        what = f"campaign {args.job_id} ({summary.get('completed_builds')}/{summary.get('builds')} builds)"
    else:
        what = f"job {args.job_id} ({summary.get('completed_layers')}/{summary.get('layers')} layers)"
    return f"{what} in {job.dir.path} is done"


def _check_free(job: Job) -> None:
    """:class:`InputError` naming the running cell that holds the job directory (if one does)."""
    holder = holder_pid(job.dir.path)
    if holder:
        raise InputError(str(JobLocked(job.dir.path, max(holder, 0))))


def _claim(job: Job, force: bool) -> JobLock:
    """The job directory, made (a new job) and locked for this run; :class:`InputError` when it cannot be had."""
    _check_free(job)
    if not job.resumed:
        try:
            prepare_bag_dir(job.dir.path, force=force)
        except BagExistsError:
            raise InputError(f"bag directory {job.dir.path} exists and is not empty (use --force to overwrite)") \
                from None
    try:
        lock = JobLock(job.dir.path)         # held until this process ends (released by the kernel)
    except JobLocked as exc:
        raise InputError(str(exc)) from None
    if job.resumed:
        try:
            complete_parts(job.dir)
        except JobLocked as exc:
            lock.release()
            raise InputError(f"{exc} (its recorder is still writing; nothing was reindexed)") from None
    return lock


def _start_foxglove(cell: Cell, port: int, namespace: str, job_dir: JobDir, recording: threading.Event) -> None:
    """The Foxglove bridge as one more child; the cell's layout goes to ``DIR/cell/`` once the recorder records."""
    def write_layout() -> None:
        if recording.wait(timeout=60):
            job_dir.cell_dir.mkdir(parents=True, exist_ok=True)
            job_dir.foxglove_layout.write_text(foxglove_layout_json(namespace))
            print(f"silc-cell: Foxglove layout of this cell: {job_dir.foxglove_layout}", flush=True)
    threading.Thread(target=write_layout, daemon=True).start()
    proc = cell.start("foxglove", foxglove_command(port, namespace), stdout=subprocess.PIPE)
    forward(proc.stdout, "silc-cell: ", only="foxglove: serving")


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["ctl"]:
        from .ctl import ctl_main
        return ctl_main(argv[1:])
    if argv[:1] == ["replay"]:
        from ..replay import main as replay_main
        return replay_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        job = _new_or_resumed(args)
        _check_free(job)                      # a running cell on the directory first: its job is not done
        done = job.resumed and _finished(job, args)
        if done:
            print(f"silc-cell: {done}; nothing to resume, nothing started", flush=True)
            return ExitCode.OK
        cell_controller_params(args)          # --model / --calibration-job: controller parameters
        apply_run_defaults(args)
        design, reference, error_weights = validate_job(args, job.dir, job.resumed)
        env = dict(os.environ)
        deployment_environment(args, env)     # loopback, or the multi-host switch (msg_tools.dds)
        # this run's key: the cell's processes sign what they publish and refuse what is unsigned
        token = run_token(args, env)         # kept in the job directory (0600) once the recorder runs
        if args.foxglove is not None:
            check_foxglove_port(args.foxglove)
        lock = _claim(job, args.force)
    except ValueError as exc:                # InputError, and the DDS switches' ValueError (msg_tools.dds)
        print(f"silc-cell: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    try:
        return _run(args, job, design, reference, error_weights, env, token)
    finally:
        lock.release()


def _run(args: argparse.Namespace, job: Job, design, reference, error_weights, env: dict[str, str],
         token: str | None) -> int:
    """Start this host's processes of the cell, watch them until the job ends, stop them, write the report."""
    bag, job_id = job.dir.path, args.job_id
    report = None if args.no_report else Path(args.report) if args.report else job.dir.report
    summary_json = Path(args.summary_json).resolve() if args.summary_json else job.dir.summary_file.resolve()
    package_root = str(Path(__file__).resolve().parents[3])   # the directory holding silc_ros
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    hosted = tuple(args.nodes)                 # the processes of the cell that run on this host
    serving = "supervisor" not in hosted       # then this host serves its nodes until stopped
    # kept with the bag (so --resume finds it); a given --state-dir is stored in the job file
    state_dir = args.state_dir or str(job.dir.state_dir.resolve())
    commands = cell_commands(args, job.dir, state_dir, summary_json, job.resumed)
    cell = Cell(env, max_restarts=args.max_restarts)
    previous = {sig: signal.signal(sig, lambda signum, _frame: cell.interrupt(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    recording = threading.Event()
    written: list[bool] = []

    def write_job_once(with_reference: bool = True) -> None:
        if written or not recording.is_set():
            return
        write_job_file(job, args)
        if with_reference:
            save_reference(job.dir, reference, error_weights)
        if token is not None:
            job.dir.save_part_key(job.part, token)
        written.append(True)
    try:
        rows, cols = args.grid
        what = f"resuming into {job.part}" if job.resumed else f"bag {bag}"
        kind = f"campaign {job_id}: {args.builds} builds of" if camp.is_campaign(args) else f"job {job_id}:"
        if serving:     # the job (and its id) is the supervisor's host's
            kind, what = f"serving {', '.join(hosted)}:", f"job directory {bag}, until Ctrl-C / SIGTERM"
        print(f"silc-cell: {kind} {design.label}, {args.layers} layers, grid {rows}x{cols}, seed {args.seed}, "
              f"namespace {namespace_path(args.namespace)}, ROS_DOMAIN_ID {env.get('ROS_DOMAIN_ID', '0')}; {what}",
              flush=True)
        if "recorder" in hosted:   # the recorder creates its (empty) part directory itself and refuses a non-empty one
            rec = cell.start("recorder", recorder_command(args, job.part, design, commands), stdout=subprocess.PIPE)
            forward(rec.stdout, "silc-cell: ", only="record: wrote", seen=("record: recording", recording))
        if args.foxglove is not None:
            _start_foxglove(cell, args.foxglove, args.namespace, job.dir, recording)
        if args.virtual_lab:       # the simulated printer PC + AFM on the exchange directory (docs/hardware.md)
            cell.start("lab", virtual_lab_command(args))
        for name in NODES:
            if name in hosted:
                cell.launch(name, commands.command(name))
        supervisor_code = cell.watch(serving, on_tick=write_job_once)
        write_job_once(with_reference=False)
        time.sleep(0.2)   # let the last samples reach the recorder
        cell.stop(["printer", "controller"])
        cell.stop(["recorder", "foxglove", "lab"])
        code = exit_code(cell.reasons, supervisor_code, serving)
        _say_outcome(args, job, cell, code, time.monotonic() - started, serving, hosted, bool(written))
        if report is not None and (bag / "metadata.yaml").exists():
            _report(args, job, design, report, summary_json)
        return code
    finally:
        cell.kill_all()
        for sig, old in previous.items():
            signal.signal(sig, old)


def _say_outcome(args: argparse.Namespace, job: Job, cell: Cell, code: int, wall_s: float, serving: bool,
                 hosted: Sequence[str], job_written: bool) -> None:
    restarted = ", ".join(f"{n} {k}x" for n, k in cell.restarted().items())
    kind = f"serving {', '.join(hosted)}" if serving else \
        f"campaign {args.job_id}" if camp.is_campaign(args) else f"job {args.job_id}"
    outcome = ("stopped" if serving else "done") if code == ExitCode.OK else f"FAILED (exit code {code})"
    print(f"silc-cell: {kind} {outcome} in {wall_s:.1f} s{'; restarted ' + restarted if restarted else ''}; "
          f"{'job directory' if serving else 'bag'}: {job.dir.path}", flush=True)
    if code == ExitCode.BAD_INPUT:
        print("silc-cell: a node refused the job's configuration (its line above says why); fix the options "
              "and start the job again", file=sys.stderr, flush=True)
    elif code != ExitCode.OK and job_written:
        print(f"silc-cell: continue it with: silc-cell --resume {job.dir.path}", flush=True)


def _report(args: argparse.Namespace, job: Job, design, report: Path, summary_json: Path) -> None:
    if camp.is_campaign(args):
        camp.write_campaign_report(job.dir.path, report, args.namespace, args.job_id, args.builds, args.layers,
                                   f"{design.label} + build-to-build ({args.b2b_model}), seed {args.seed}",
                                   summary_json)
    else:
        write_job_report(job.dir.path, report, args.namespace,
                         f"{design.label if not args.algorithm else args.algorithm} — job {args.job_id}, "
                         f"seed {args.seed}", summary_json)


__all__ = ["bag_compression", "bag_parts", "build_parser", "foxglove_layout_json", "main", "merged_record",
           "validate_job"]
