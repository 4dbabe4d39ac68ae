"""``silc-cell``: one printer-cell job as separate processes, recorded to a bag, with a PNG report.

Starts the recorder (``msg-tools record`` of the cell's topics), ``printer_node``,
``controller_node`` and ``supervisor_node`` as separate processes (each in its own
process group), forwards the supervisor's progress lines, waits for it, then stops
the nodes and the recorder with SIGINT (so the bag is finalised) and writes the
report from the recorded data. Ctrl-C / SIGTERM are forwarded; on every exit
path no child process is left behind (process groups are SIGKILLed after a
grace period). The exit code is the job's outcome (the supervisor's exit code;
2 for bad arguments, 130 when interrupted).

DDS stays on loopback (``msg_tools/data/fastdds_loopback.xml``); set
``SILC_DDS_LOOPBACK=0`` for a multi-host cell.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Sequence

from . import ros_interface as ri
from .cli.sim import parse_grid
from .plant import NOISE_MODES

EXIT_BAD_ARGS, EXIT_INTERRUPTED = 2, 130
GRACE_S = 10.0


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.replace("[", "").replace("]", "").split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="silc-cell", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run one e-jet printer cell job (printer, controller, supervisor, recorder as separate "
                    "ROS 2 processes),\nrecord it to an MCAP bag and write the seed A Fig. 4 report.",
        epilog="examples:\n  silc-cell --test 4 --layers 25 --seed 0 --bag out/cell_test4 --force\n"
               "  silc-cell --test 2 --grid 48x48 --namespace cell1 --bag out/c1 --report out/c1.png\n"
               "  silc-cell --algorithm no_silc --q 1 --s 0.03 --r 0.01 --bag out/nosilc\n\n"
               "DDS runs on loopback only; SILC_DDS_LOOPBACK=0 opts out (multi-host cells). "
               "ROS_DOMAIN_ID is honoured.")
    p.add_argument("--test", default="4", help="seed A Table 1 preset 1..6 (default 4: SILC-MPC N=2 P_N=1)")
    p.add_argument("--layers", type=int, default=25, help="layers of the job (default 25)")
    p.add_argument("--seed", type=int, default=0, help="printer random seed (default 0)")
    p.add_argument("--bag", help="bag directory to write (default out/cell-<job id>)")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty bag directory")
    p.add_argument("--namespace", default="", help="ROS namespace of the cell, e.g. cell1 (default: root)")
    p.add_argument("--report", help="PNG report path (default <bag>/report.png)")
    p.add_argument("--no-report", action="store_true", help="do not write the PNG report")
    p.add_argument("--grid", type=parse_grid, default=(100, 100), metavar="ROWSxCOLS", help="grid (default 100x100)")
    p.add_argument("--algorithm", choices=("no_silc", "ho_silc", "silc_mpc"), help="override the preset's law")
    p.add_argument("--q", type=_floats, help="error weights q_Δe,q_1,...,q_N (with --s and --r)")
    p.add_argument("--s", type=_floats, help="input weights s_1..s_N")
    p.add_argument("--r", type=_floats, help="input-change weights r_1..r_N")
    p.add_argument("--terminal", type=float, help="terminal weight P_N")
    p.add_argument("--n-mpc", type=int, help="SILC-MPC horizon (checked against the weights)")
    p.add_argument("--noise-mode", choices=NOISE_MODES, help="printer kernel noise mode")
    p.add_argument("--run-to-run", action="store_true", help="seed B run-to-run mode")
    p.add_argument("--job-id", help="job id (default generated)")
    p.add_argument("--layer-timeout", type=float, default=10.0, help="supervisor wait per layer, s (default 10)")
    p.add_argument("--max-retries", type=int, default=3, help="re-publication requests per layer (default 3)")
    p.add_argument("--state-dir", help="durable node state directory (default: a temporary one)")
    p.add_argument("--summary-json", help="write the supervisor's JSON summary here")
    p.add_argument("--log-level", default="warn", choices=("debug", "info", "warn", "error"),
                   help="ROS log level of printer and controller (default warn)")
    return p


def _param(name: str, value: object) -> list[str]:
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, (list, tuple)):
        text = "[" + ",".join(repr(float(v)) for v in value) + "]"
    else:
        text = str(value)
    return ["-p", f"{name}:={text}"]


class Cell:
    """The child processes of one job and their orderly (or forced) shutdown."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self.stop_requested = ""

    def start(self, name: str, cmd: list[str], stdout=None) -> subprocess.Popen:
        proc = subprocess.Popen(cmd, env=self.env, stdout=stdout, stdin=subprocess.DEVNULL,
                                start_new_session=True, text=stdout is not None)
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


def _forward(stream, prefix: str = "", only: str | None = None) -> threading.Thread:
    def run() -> None:
        for line in iter(stream.readline, ""):
            if only is None or only in line:
                sys.stdout.write(prefix + line)
                sys.stdout.flush()
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .presets import preset
    try:
        design = preset(args.test)
        job_id = ri.check_job_id(args.job_id) if args.job_id else ri.new_job_id()
        if args.layers < 1:
            raise ValueError("--layers must be at least 1")
        if any(v is not None for v in (args.q, args.s, args.r)) and None in (args.q, args.s, args.r):
            raise ValueError("--q, --s and --r go together")
    except ValueError as exc:
        print(f"silc-cell: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGS
    bag = Path(args.bag or f"out/cell-{job_id}")
    if bag.exists() and (not bag.is_dir() or any(bag.iterdir())) and not args.force:
        print(f"silc-cell: bag directory {bag} exists and is not empty (use --force to overwrite)", file=sys.stderr)
        return EXIT_BAD_ARGS
    report = None if args.no_report else Path(args.report) if args.report else bag / "report.png"

    from msg_tools.dds import apply_loopback_profile
    env = dict(os.environ)
    apply_loopback_profile(env)
    package_root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"

    own_state = args.state_dir is None
    state_dir = tempfile.mkdtemp(prefix="silc-cell-state-") if own_state else args.state_dir
    rows, cols = args.grid
    ns = ri.topic_path(args.namespace, "")[:-1] or "/"
    ros_common = ["--ros-args", "-r", f"__ns:={ns}"]
    grid = _param("rows", rows) + _param("cols", cols) + _param("run_to_run", args.run_to_run)
    job = _param("state_dir", state_dir)
    printer = ros_common + ["--log-level", args.log_level] + grid + job + _param("seed", args.seed)
    if args.noise_mode:
        printer += _param("noise_mode", args.noise_mode)
    controller = ros_common + ["--log-level", args.log_level] + grid + job + _param("preset", design_key(args.test))
    for name, value in (("algorithm", args.algorithm), ("q", args.q), ("s", args.s), ("r", args.r),
                        ("terminal", args.terminal), ("n_mpc", args.n_mpc)):
        if value is not None:
            controller += _param(name, value)
    supervisor = ros_common + _param("layers", args.layers) + _param("job_id", job_id) \
        + _param("extra_subscribers", 1) + _param("run_to_run", args.run_to_run) \
        + _param("layer_timeout_s", float(args.layer_timeout)) + _param("max_retries", args.max_retries)
    if args.summary_json:
        supervisor += _param("summary_json", str(Path(args.summary_json).resolve()))
    topics = [ri.topic_path(args.namespace, t) for t in ri.CELL_TOPICS]
    py = sys.executable

    cell = Cell(env)
    interrupted: list[str] = []

    def on_signal(signum: int, _frame: object) -> None:
        interrupted.append(signal.Signals(signum).name)
        cell.signal("supervisor", signal.SIGINT)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    code = 1
    try:
        print(f"silc-cell: job {job_id}: {design.label}, {args.layers} layers, grid {rows}x{cols}, seed {args.seed}, "
              f"namespace {ns}, ROS_DOMAIN_ID {env.get('ROS_DOMAIN_ID', '0')}", flush=True)
        rec = cell.start("recorder", [py, "-m", "msg_tools.cli", "record", "-o", str(bag), "--force", *topics],
                         stdout=subprocess.PIPE)
        _forward(rec.stdout, "silc-cell: ", only="record: wrote")
        cell.start("printer", [py, "-m", "silc_ros.printer_node", *printer])
        cell.start("controller", [py, "-m", "silc_ros.controller_node", *controller])
        sup = cell.start("supervisor", [py, "-m", "silc_ros.supervisor_node", *supervisor])
        while True:
            try:
                code = sup.wait(timeout=0.2)
                break
            except subprocess.TimeoutExpired:
                pass
            for name in ("recorder", "printer", "controller"):
                rc = cell.procs[name].poll()
                if rc is not None and not interrupted:
                    print(f"silc-cell: {name} exited early with code {rc}; stopping the job", file=sys.stderr)
                    interrupted.append(f"{name} exit")
                    cell.signal("supervisor", signal.SIGINT)
        time.sleep(0.2)   # let the last samples reach the recorder
        cell.stop(["printer", "controller"])
        cell.stop(["recorder"])
        if interrupted and interrupted[0].startswith("SIG"):
            code = EXIT_INTERRUPTED
        elif interrupted:          # a node died under the supervisor
            code = code or 1
        wall = time.monotonic() - started
        print(f"silc-cell: job {job_id} {'done' if code == 0 else f'FAILED (exit code {code})'} in {wall:.1f} s; "
              f"bag: {bag}", flush=True)
        if report is not None and (bag / "metadata.yaml").exists():
            from .report import report_from_bag
            try:
                png, metrics = report_from_bag(bag, report, namespace=args.namespace,
                                               title=f"{design.label if not args.algorithm else args.algorithm}"
                                                     f" — job {job_id}, seed {args.seed}")
                print(f"silc-cell: report ({len(metrics)} layers): {png}", flush=True)
            except (ValueError, OSError) as exc:
                print(f"silc-cell: no report: {exc}", file=sys.stderr)
        return code
    finally:
        cell.kill_all()
        for sig, old in previous.items():
            signal.signal(sig, old)
        if own_state:
            shutil.rmtree(state_dir, ignore_errors=True)


def design_key(test: str) -> str:
    """``"4"`` or ``"test4"`` → ``"test4"``."""
    return f"test{test}" if str(test).isdigit() else str(test)


if __name__ == "__main__":
    sys.exit(main())
