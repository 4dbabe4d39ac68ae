"""The command lines of one cell: the three nodes, the recorder, the Foxglove bridge, and the bag's metadata.

Nothing here starts a process (:mod:`.supervise` does); :func:`cell_commands` turns the job's
options into the ``--ros-args`` of every node, the same for a new job and a resumed one.
"""
from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

from ...cell.auth import TOKEN_ENV
from ...cell.jobdir import JobDir
from ...errors import InputError
from ...laws.design import DEFAULT_PRESET
from ...laws.presets import preset_key
from ...ros import interface as ri
from ...ros.replay_config import law_params, param
from .. import campaign as camp
from ..exchange import exchange_printer_params
from ..options import printer_options

#: The nodes of a cell, in the order they start.
NODES = ("printer", "controller", "supervisor")
#: Largest grid (pixels) whose bag ``--bag-compression auto`` compresses (a 512 x 512 map is 1 MiB).
ZSTD_MAX_PIXELS = 512 * 512
#: Node parameters that depend on the machine or the run, not on the job (left out of the bag's metadata).
LOCAL_PARAMS = ("state_dir", "history_bag", "autostart", "pattern", "keep_out", "error_weights", "exchange_dir",
                "qa_dir")
#: Units of the cell's grids in the Foxglove bridge.
FOXGLOVE_UNITS = {ri.TOPOGRAPHY_SCAN: "nm", ri.TOPOGRAPHY_IMAGE: "nm", ri.PULSE_WIDTH_MAP: "us"}


def bag_compression(choice: str, grid: tuple[int, int]) -> str:
    """The recorder's ``--compression`` for ``--bag-compression choice`` on ``grid`` (``auto``: by size)."""
    if choice != "auto":
        return choice
    return "zstd" if grid[0] * grid[1] <= ZSTD_MAX_PIXELS else "none"


def _param(name: str, value: object) -> list[str]:
    return ["-p", param(name, value)]


def namespace_path(namespace: str) -> str:
    """``cell1`` → ``/cell1``; the root namespace is ``/``."""
    return ri.topic_path(namespace, "")[:-1] or "/"


def _saved_file(path: Path, resumed: bool) -> str | None:
    """A file saved in the job directory when a resumed job started (its reference, its weights)."""
    return str(path.resolve()) if resumed and path.exists() else None


def _absolute(path: str | None) -> str | None:
    return None if path is None else str(Path(path).resolve())


def reference_params(args: argparse.Namespace, job_dir: JobDir, resumed: bool) -> tuple[list[str], list[str]]:
    """``(controller, supervisor)`` parameters of the job's reference and error weights.

    A new job passes the pattern as given (files as absolute paths; each node builds the reference
    with the same function); a resumed job the files saved in ``DIR/cell/`` when it started.
    """
    saved = _saved_file(job_dir.reference_file, resumed) if args.pattern != "flat" or args.keep_out else None
    if saved:
        pattern, keep_out = saved, None
    else:
        file = args.pattern.lower().endswith((".npy", ".png", ".npz"))
        pattern, keep_out = (_absolute(args.pattern) if file else args.pattern), _absolute(args.keep_out)
    weights = None if args.error_weights is None else \
        _saved_file(job_dir.weights_file, resumed) or _absolute(args.error_weights)
    common = [] if pattern == "flat" and keep_out is None else _param("pattern", pattern)
    if keep_out is not None:
        common += _param("keep_out", keep_out)
    return common + ([] if weights is None else _param("error_weights", weights)), common


@dataclass(frozen=True)
class CellCommands:
    """The ``--ros-args`` of the three nodes of one job and the full command line of each."""

    printer: list[str]
    controller: list[str]
    supervisor: list[str]

    def command(self, name: str) -> list[str]:
        """The command line that starts node ``name`` (``printer``, ``controller``, ``supervisor``)."""
        return [sys.executable, "-m", f"silc_ros.ros.{name}_node", *getattr(self, name)]


def cell_commands(args: argparse.Namespace, job_dir: JobDir, state_dir: str, summary_json: Path,
                  resumed: bool) -> CellCommands:
    """The nodes' command lines of the job ``args`` in ``job_dir``."""
    rows, cols = args.grid
    ros_common = ["--ros-args", "-r", f"__ns:={namespace_path(args.namespace)}"]
    grid = _param("rows", rows) + _param("cols", cols) + _param("run_to_run", args.run_to_run)
    job = _param("state_dir", state_dir)
    managed = _param("autostart", False)       # the supervisor drives their lifecycle
    printer = ros_common + ["--log-level", args.log_level] + grid + job + managed + _param("seed", args.seed)
    for name, value in printer_options(args).items():     # the printer options of every front end
        printer += _param(name, value)
    printer += exchange_printer_params(args, job_dir)
    for item in args.printer_param:
        printer += ["-p", item]
    controller_reference, supervisor_reference = reference_params(args, job_dir, resumed)
    controller = ros_common + ["--log-level", args.log_level] + grid + job + managed \
        + _param("history_bag", str(job_dir.path.resolve())) + controller_reference \
        + [arg for item in law_params(vars(args)) + camp.controller_params(args) for arg in ("-p", item)]
    supervisor = ros_common + _param("layers", args.layers) + _param("rows", rows) + _param("cols", cols) \
        + _param("job_id", args.job_id) \
        + _param("extra_subscribers", 1 + (args.foxglove is not None)) + _param("run_to_run", args.run_to_run) \
        + _param("layer_timeout_s", float(args.layer_timeout)) + _param("max_retries", args.max_retries) \
        + job + _param("pace_s", float(args.pace)) + _param("summary_json", str(summary_json)) \
        + ["-p", "managed_nodes:=[printer_node,controller_node]"] + supervisor_reference \
        + _param("recorder_status", ri.topic_path(args.namespace, ri.RECORDER_STATUS)) \
        + [arg for item in camp.supervisor_params(args) for arg in ("-p", item)]
    return CellCommands(printer, controller, supervisor)


def _node_params_text(args: list[str]) -> str:
    """``-p a:=1 -p b:=2`` of a node's ``-p`` arguments, without :data:`LOCAL_PARAMS` (shell-quoted)."""
    items = [args[i + 1] for i in range(len(args) - 1) if args[i] == "-p"]
    return " ".join(f"-p {shlex.quote(item)}" for item in items if item.partition(":=")[0] not in LOCAL_PARAMS)


def job_custom_data(args: argparse.Namespace, design, commands: CellCommands) -> list[str]:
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
            "test": "" if args.q is not None else preset_key(args.test or DEFAULT_PRESET),
            "law": design.label or design.algorithm,
            "pattern": pattern, "namespace": namespace_path(args.namespace),
            "printer_params": _node_params_text(commands.printer),
            "controller_params": _node_params_text(commands.controller),
            "silc_ros_version": package_version}
    if camp.is_campaign(args):         # a campaign's jobs are its builds: <id>-b1 ..
        del data["job_id"]
        data = {**camp.custom_data(args), **data}
    return [arg for key, value in data.items() for arg in ("--custom-data", f"{key}={value}")]


def recorder_command(args: argparse.Namespace, part: Path, design, commands: CellCommands) -> list[str]:
    """``msg-tools record`` of the cell's topics into ``part`` (it makes the directory, refuses a non-empty one)."""
    topics = [ri.topic_path(args.namespace, t) for t in ri.CELL_TOPICS]
    return [sys.executable, "-m", "msg_tools.cli", "record", "-o", str(part), *topics,
            "--compression", bag_compression(args.bag_compression, args.grid),
            "--status-topic", ri.topic_path(args.namespace, ri.RECORDER_STATUS), "--status-key-env", TOKEN_ENV,
            *job_custom_data(args, design, commands)]


def check_foxglove_port(port: int) -> None:
    """:class:`InputError` (one line) when the bridge could not serve on ``port`` of loopback: checked before
    anything starts, so a port in use stops nothing half-started."""
    import socket

    from msg_tools.foxglove import DEFAULT_HOST
    if not 0 <= port < 65536:
        raise InputError(f"--foxglove {port}: a port is 1..65535 (0: any free port)")
    if port == 0:                    # the bridge takes a free port of its own and says which
        return
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)     # as a server binds: TIME_WAIT is free
        try:
            probe.bind((DEFAULT_HOST, port))
        except OSError as exc:
            raise InputError(f"--foxglove {port}: cannot serve on {DEFAULT_HOST}:{port}: {exc.strerror}; "
                             "stop what serves there or choose another port (--foxglove PORT)") from None


def foxglove_command(port: int, namespace: str) -> list[str]:
    """``msg-tools foxglove`` serving the cell's topics (scans, images in nm; maps in µs) on ``port``."""
    return [sys.executable, "-m", "msg_tools.cli", "foxglove", "--port", str(port),
            *(f"--unit={ri.topic_path(namespace, topic)}={unit}" for topic, unit in FOXGLOVE_UNITS.items()),
            *(ri.topic_path(namespace, topic) for topic in ri.CELL_TOPICS)]


def foxglove_layout_json(namespace: str) -> str:
    """The Foxglove layout of the cell in ``namespace`` (``config/foxglove_layout.json`` is the root one's)."""
    from msg_tools.foxglove import field_name, grid_topic, status_key, values_topic

    from ...report.foxglove_layout import CellTopics, cell_layout
    diagnostics = ri.topic_path(namespace, ri.DIAGNOSTICS)
    return cell_layout(CellTopics(
        grid=grid_topic(ri.topic_path(namespace, ri.TOPOGRAPHY_SCAN)),
        image=ri.topic_path(namespace, ri.TOPOGRAPHY_IMAGE), values=values_topic(diagnostics),
        diagnostics=diagnostics, job_command=ri.topic_path(namespace, ri.JOB_COMMAND),
        metrics=status_key(ri.DIAG_SUPERVISOR_METRICS), progress=status_key(ri.DIAG_SUPERVISOR_PROGRESS),
        grid_field=field_name(FOXGLOVE_UNITS[ri.TOPOGRAPHY_SCAN]), hardware_id="/" + namespace.strip("/")))


__all__ = ["NODES", "CellCommands", "bag_compression", "cell_commands", "check_foxglove_port", "foxglove_command",
           "foxglove_layout_json", "job_custom_data", "namespace_path", "recorder_command", "reference_params"]
