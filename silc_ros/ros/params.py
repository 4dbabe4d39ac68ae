"""Parameter declaration, validation and ``--help`` of the cell's nodes, and their common ``main``.

Every node declares its parameters from a table of :class:`ParamSpec` (name,
default, type, unit, help). The same table prints ``--help`` and validates the
values at start-up: a bad value stops the node with one clear message and exit
code 2 before anything is published.

Command line of every node::

    NODE [--help] [--params-file FILE] [--ros-args -p name:=value -r __ns:=/cell1 ...]

A bare ``--params-file FILE`` is translated to ``--ros-args --params-file FILE``;
everything from ``--ros-args`` on goes to rclpy unchanged.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from ..errors import ExitCode, InputError
from ..model.calibration import PulseCalibration
from ..model.kernels import DEFAULT_KERNEL_SUM_NM_PER_UM, gaussian_kernel
from ..model.plant import NOISE_MODES, PrinterConfig

#: More than this many unexpected callback exceptions within the window end the node (exit code 70).
INTERNAL_ERRORS_TOLERATED, INTERNAL_ERROR_WINDOW_S = 5, 10.0


class ParameterError(InputError):
    """A parameter value is invalid (the node exits with code 2)."""


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter: ``kind`` is ``int``, ``float``, ``bool``, ``str``, ``floats`` or ``strings``.

    ``live``: the parameter may change while the node runs (``ros2 param set``) and takes effect;
    every other parameter is fixed while a job can run (the on-set callback refuses it with a reason).
    """

    name: str
    default: Any
    kind: str
    unit: str
    help: str
    choices: tuple = ()
    live: bool = False

    def choices_text(self) -> str:
        """The allowed values as a person reads them: ``'', lpv, h0`` (the empty string quoted)."""
        return ", ".join("''" if choice == "" else str(choice) for choice in self.choices)

    def describe(self) -> str:
        default = "unset" if self.default is None else repr(self.default)
        unit = f", {self.unit}" if self.unit else ""
        choices = f"; one of {self.choices_text()}" if self.choices else ""
        live = "; can change while running" if self.live else ""
        return f"  {self.name} ({self.kind}{unit}, default {default}): {self.help}{choices}{live}"


def coerce(spec: ParamSpec, value: Any) -> Any:
    """``value`` as the spec's kind; :class:`ParameterError` if it cannot be."""
    name = spec.name
    if value is None:
        return None
    try:
        if spec.kind == "int":
            if isinstance(value, bool) or not float(value).is_integer():
                raise ValueError
            result: Any = int(value)
        elif spec.kind == "float":
            if isinstance(value, bool):
                raise ValueError
            result = float(value)
            if not math.isfinite(result):
                raise ParameterError(f"parameter {name} must be finite, got {value!r}")
        elif spec.kind == "bool":
            if isinstance(value, str) and value.lower() in ("true", "false"):
                value = value.lower() == "true"
            if not isinstance(value, bool):
                raise ValueError
            result = value
        elif spec.kind == "str":
            result = str(value)
        elif spec.kind == "floats":
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                value = [value]
            if isinstance(value, (str, bytes)) or any(isinstance(v, bool) for v in value):
                raise ValueError
            result = np.asarray(list(value), dtype=float)
            if result.ndim != 1 or not np.all(np.isfinite(result)):
                raise ParameterError(f"parameter {name} must be a list of finite numbers, got {value!r}")
            result = tuple(float(v) for v in result)
        elif spec.kind == "strings":
            if isinstance(value, str):
                value = [v for v in value.split(",") if v]
            if any(not isinstance(v, str) for v in value):
                raise ValueError
            result = tuple(value)
        else:  # pragma: no cover - programming error
            raise AssertionError(spec.kind)
    except ParameterError:
        raise
    except (TypeError, ValueError):
        raise ParameterError(f"parameter {name} must be of type {spec.kind}, got {value!r}") from None
    if spec.choices and result not in spec.choices:
        raise ParameterError(f"parameter {name} must be one of {spec.choices_text()}, got {result!r}")
    return result


def declare_parameters(node: Any, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node`` (dynamically typed, so ``-p x:=1`` works for a float) and read it."""
    from rcl_interfaces.msg import ParameterDescriptor

    values = {}
    for spec in specs:
        default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
        if spec.kind == "strings" and not default:
            default = ""      # an empty list has no ROS type; "" means none
        descriptor = ParameterDescriptor(description=f"{spec.help} [{spec.unit}]" if spec.unit else spec.help,
                                         dynamic_typing=True)
        param = node.declare_parameter(spec.name, default, descriptor)
        value = param.value
        if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
            value = list(value)
        values[spec.name] = coerce(spec, value)
    check_unknown_parameters(node, specs)
    return values


def check_unknown_parameters(node: Any, specs: Sequence[ParamSpec]) -> None:
    """:class:`ParameterError` naming a given parameter the node does not have, and the closest known name.

    rclpy silently ignores overrides (``-p``, ``--params-file``) of undeclared parameters;
    ``Node._parameter_overrides`` (the overrides rcl resolved for this node) is the only place
    that still has them.
    """
    import difflib
    known = {spec.name for spec in specs} | set(node._parameters)
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - known)
    if unknown:
        name = unknown[0]
        close = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else f"; {node.get_name()} --help lists its parameters"
        more = f" (and {len(unknown) - 1} more: {', '.join(unknown[1:])})" if len(unknown) > 1 else ""
        raise ParameterError(f"unknown parameter {name!r}{more}{hint}")


def live_parameter_callback(node: Any, specs: Sequence[ParamSpec], apply: Callable[[str, Any], str],
                            fixed_now: Callable[[], str]) -> Callable[[list], Any]:
    """An on-set-parameters callback: ``live`` parameters are validated and ``apply``-ed, others refused.

    ``fixed_now()`` says why a fixed parameter cannot change now (``""``: it can, e.g. a lifecycle
    node that is unconfigured takes it at the next ``configure``); ``apply(name, value)`` returns
    ``""`` or the reason it refuses the value.
    """
    from rcl_interfaces.msg import SetParametersResult
    by_name = {spec.name: spec for spec in specs}

    def callback(parameters: list) -> Any:
        for param in parameters:
            spec = by_name.get(param.name)
            if spec is None:
                continue
            value = param.value
            if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
                value = list(value)
            try:
                value = coerce(spec, value)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if not spec.live:
                why = fixed_now()
                if why:
                    return SetParametersResult(successful=False,
                                               reason=f"parameter {param.name} cannot change {why}")
                node.param_values[param.name] = value
                continue
            reason = apply(param.name, value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            node.param_values[param.name] = value
        return SetParametersResult(successful=True)
    return callback


LOG_LEVEL_SPEC = ParamSpec("log_level", "", "str", "",
                           "logger severity of this node ('' = from --log-level)",
                           ("", "debug", "info", "warn", "error", "fatal"), live=True)
AUTOSTART_SPEC = ParamSpec("autostart", True, "bool", "",
                           "configure and activate at start-up (false: wait for a lifecycle manager, e.g. the "
                           "supervisor, or msg-tools lifecycle set)")


def set_log_level(node: Any, level: str) -> str:
    """Apply the ``log_level`` parameter (``""`` keeps the current one); returns ``""``."""
    if level:
        from rclpy.logging import LoggingSeverity
        node.get_logger().set_level(getattr(LoggingSeverity, level.upper()))
    return ""


# -- shared parameter groups --------------------------------------------------------------------
_CAL = PulseCalibration()

GRID_SPECS = (
    ParamSpec("rows", 100, "int", "px", "grid rows M"),
    ParamSpec("cols", 100, "int", "px", "grid columns N"),
)
KERNEL_SPECS = (
    ParamSpec("kernel_size", 5, "int", "px", "odd side of the Gaussian droplet kernel h0"),
    ParamSpec("kernel_sigma_x_px", 0.75, "float", "px", "Gaussian spread along columns"),
    ParamSpec("kernel_sigma_y_px", 0.7, "float", "px", "Gaussian spread along rows"),
    ParamSpec("kernel_skew", 0.0, "float", "", "kernel asymmetry in [0, 1)"),
    ParamSpec("kernel_total_nm_per_um", DEFAULT_KERNEL_SUM_NM_PER_UM, "float", "nm/µm",
              "sum of the kernel taps (flat-film height for f = 1 µm)"),
    ParamSpec("kernel", None, "floats", "nm/µm",
              "explicit kernel taps, row-major, square with odd side (overrides the Gaussian)"),
)
CALIBRATION_SPECS = (
    ParamSpec("reference_pulse_us", _CAL.reference_pulse_us, "float", "µs", "calibration reference pulse width"),
    ParamSpec("reference_volume_fl", _CAL.reference_volume_fl, "float", "fL", "droplet volume at the reference pulse"),
    ParamSpec("calibration_exponent", _CAL.exponent, "float", "", "volume ∝ pulse width ** exponent"),
    ParamSpec("min_pulse_us", _CAL.min_pulse_us, "float", "µs", "smallest pulse width the printer accepts"),
    ParamSpec("max_pulse_us", _CAL.max_pulse_us, "float", "µs", "largest pulse width the printer accepts"),
)
JOB_SPECS = (
    ParamSpec("run_to_run", False, "bool", "",
              "the run-to-run experiment of Altın et al. (every iteration on a fresh substrate)"),
    ParamSpec("state_dir", "", "str", "path",
              "directory of the durable per-job state ('' = none: a restarted node starts over)"),
    ParamSpec("job_id", "", "str", "",
              "activate this job at start-up without waiting for a job command ('' = follow job_command)"),
    ParamSpec("layers", 0, "int", "layers",
              "layer count of the job given by job_id (0 = taken from job_command)"),
)
REFERENCE_SPECS = (
    ParamSpec("pattern", "flat", "str", "",
              "desired topography: flat, pad, ring, staircase, stopping_staircase, a .npy / grayscale .png "
              "heightmap (full scale = increment_nm per layer), or a .npz reference (silc-cell's "
              "DIR/cell/reference.npz, silc-cell replay's)"),
    ParamSpec("keep_out", "", "str", "path", ".npy / .png mask of the grid, nonzero = nothing may be printed "
              "('' = none)"),
)
_DEFAULTS = PrinterConfig()
PLANT_SPECS = (
    ParamSpec("noise_variance", _DEFAULTS.noise_variance, "float", "", "variance of the relative kernel noise Δh_l"),
    ParamSpec("noise_mode", _DEFAULTS.noise_mode, "str", "", "kernel noise per layer, per droplet or interval",
              NOISE_MODES),
    ParamSpec("interval_halfwidth", _DEFAULTS.interval_halfwidth, "float", "nm/µm",
              "half width of the interval kernel noise (noise_mode interval)"),
    ParamSpec("repetitive_error", _DEFAULTS.repetitive_error, "float", "", "repetitive kernel error Δh_rep / h0"),
    ParamSpec("kernel_offset", None, "floats", "nm/µm",
              "repetitive tap offsets added to every droplet's kernel, row-major, the kernel's shape "
              "(e.g. worst_vertex.offset_nm_per_um of silc-rmc --json: a vertex of h0 ± aσ; empty = none)"),
    ParamSpec("spreading_per_nm", _DEFAULTS.spreading_per_nm, "float", "1/nm", "LPV spreading coefficient κ"),
    ParamSpec("substrate_roughness_nm", _DEFAULTS.substrate_roughness_nm, "float", "nm", "substrate roughness"),
    ParamSpec("substrate_correlation_px", _DEFAULTS.substrate_correlation_px, "float", "px",
              "substrate roughness correlation length"),
    ParamSpec("scan_noise_nm", _DEFAULTS.scan_noise_nm, "float", "nm", "AFM scan noise standard deviation"),
    ParamSpec("pitch_um", _DEFAULTS.pitch_um, "float", "µm", "droplet pitch"),
    ParamSpec("seed", 0, "int", "", "random seed of substrate, kernel noise and scan noise"),
)


#: Rough working set of printer or controller per pixel: the printer keeps ~K² float64 grids per
#: kernel tap plus a few dozen float64/complex grids (scan, FFTs, law spectra, checkpoints).
WORKING_GRIDS = 32


def available_memory_bytes() -> int:
    """Physical memory available now (``/proc/meminfo`` MemAvailable, else sysconf); 0 if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return 0


def check_grid_memory(rows: int, cols: int, kernel_side: int, available: int | None = None) -> None:
    """:class:`ParameterError` if a ``rows x cols`` grid with a ``kernel_side`` kernel cannot fit in memory."""
    if rows < 1 or cols < 1:
        raise ParameterError(f"grid must be at least 1x1, got {rows}x{cols}")
    need = rows * cols * 8 * (kernel_side * kernel_side + WORKING_GRIDS)
    available = available_memory_bytes() if available is None else available
    if available and need > available // 2:
        raise ParameterError(f"grid {rows}x{cols} with a {kernel_side}x{kernel_side} kernel needs about "
                             f"{need / 2**30:.1f} GiB, more than half of the {available / 2**30:.1f} GiB "
                             "of memory available")


def kernel_from_values(values: dict[str, Any]) -> np.ndarray:
    """The nominal kernel h0 from the kernel parameters."""
    try:
        for name in ("kernel_sigma_x_px", "kernel_sigma_y_px", "kernel_total_nm_per_um"):
            if not values["kernel"] and values[name] <= 0:
                raise ParameterError(f"parameter {name} must be positive, got {values[name]!r}")
        if values["kernel"]:
            taps = np.asarray(values["kernel"], dtype=float)
            side = int(round(math.sqrt(taps.size)))
            if side * side != taps.size or side % 2 == 0:
                raise ParameterError(f"parameter kernel has {taps.size} taps; it must be a square with odd side")
            return taps.reshape(side, side)
        return gaussian_kernel(values["kernel_size"], values["kernel_sigma_x_px"], values["kernel_sigma_y_px"],
                               values["kernel_total_nm_per_um"], values["kernel_skew"])
    except ParameterError:
        raise
    except ValueError as exc:
        raise ParameterError(f"kernel parameters: {exc}") from None


def printer_config_from_values(values: dict[str, Any]) -> PrinterConfig:
    """A validated :class:`PrinterConfig` from grid, kernel, calibration and (optional) plant parameters."""
    try:
        kernel = kernel_from_values(values)
        check_grid_memory(values["rows"], values["cols"], kernel.shape[0])
        calibration = PulseCalibration(values["reference_pulse_us"], values["reference_volume_fl"],
                                       values["calibration_exponent"], values["min_pulse_us"],
                                       values["max_pulse_us"])
        plant = {spec.name: values[spec.name] for spec in PLANT_SPECS if spec.name in values}
        offset = plant.pop("kernel_offset", None)
        if offset:
            offset = np.asarray(offset, dtype=float)
            if offset.size != kernel.size:
                raise ParameterError(f"parameter kernel_offset has {offset.size} taps; the kernel has "
                                     f"{kernel.size} ({kernel.shape[0]}x{kernel.shape[1]})")
            plant["kernel_offset"] = offset.reshape(kernel.shape)
        return PrinterConfig(rows=values["rows"], cols=values["cols"], kernel=kernel,
                             run_to_run=values.get("run_to_run", False), calibration=calibration, **plant)
    except ParameterError:
        raise
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def reference_from_values(values: dict[str, Any], shape: tuple[int, int]) -> Any:
    """The job's reference of the ``pattern``/``keep_out``/``increment_nm`` parameters (as silc-sim builds it)."""
    from ..model.patterns import job_reference
    try:
        return job_reference(values["pattern"], shape, values["increment_nm"], values["keep_out"] or None)
    except (OSError, ValueError) as exc:
        raise ParameterError(f"parameter pattern/keep_out: {exc}") from None


def startup_job(values: dict[str, Any]) -> tuple[str, int] | None:
    """``(job_id, layers)`` of the ``job_id``/``layers`` parameters, or ``None`` when no job is given."""
    from .interface import check_job_id
    if not values["job_id"]:
        return None
    if values["layers"] < 1:
        raise ParameterError("parameter job_id needs layers >= 1")
    try:
        return check_job_id(values["job_id"]), values["layers"]
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


# -- command line -------------------------------------------------------------------------------
def help_text(prog: str, description: str, specs: Sequence[ParamSpec], examples: Sequence[str] = ()) -> str:
    lines = [f"usage: {prog} [--help] [--params-file FILE] [--ros-args -p NAME:=VALUE ... -r __ns:=/NS]", "",
             description.strip(), "", "parameters (set with -p NAME:=VALUE or a params file):"]
    lines += [spec.describe() for spec in specs]
    lines += ["", "options:",
              "  -h, --help            show this help and exit",
              "  --params-file FILE    ROS 2 parameter YAML (same as --ros-args --params-file FILE)",
              "  --ros-args ...        standard ROS arguments: -p, -r, --log-level, --params-file",
              "", "environment: ROS_DOMAIN_ID; SILC_DDS_LOOPBACK=0 lets DDS use every interface "
              "(default: loopback only)",
              "", "examples:"]
    lines += [f"  {prog} {example}" for example in examples]
    return "\n".join(lines)


def split_argv(argv: Sequence[str]) -> tuple[bool, list[str]]:
    """``(wants_help, rclpy_args)``: handles ``--help`` and bare ``--params-file``; others are errors."""
    argv = list(argv)
    ros: list[str] = []
    wants_help = False
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--ros-args":
            ros += argv[i:]
            break
        if arg in ("-h", "--help"):
            wants_help = True
        elif arg == "--params-file" or arg.startswith("--params-file="):
            if "=" in arg:
                path = arg.split("=", 1)[1]
            elif i + 1 < len(argv):
                i += 1
                path = argv[i]
            else:
                raise ParameterError("--params-file needs a FILE")
            ros += ["--ros-args", "--params-file", path, "--"]
        else:
            raise ParameterError(f"unknown argument {arg!r} (node parameters go after --ros-args -p NAME:=VALUE)")
        i += 1
    return wants_help, ros


def _rcl_error_line(exc: BaseException) -> str:
    """rcl's message without its C source locations (``..., at /project/src/parse.c:782``)."""
    text = str(exc).replace("failed to initialize rcl: ", "")
    return text.split(", at /")[0]


def check_params_files(ros_args: Sequence[str]) -> None:
    """:class:`ParameterError` (one line) for a ``--params-file`` that is missing or not ROS parameter YAML."""
    import yaml
    for i, arg in enumerate(ros_args[:-1]):
        if arg != "--params-file":
            continue
        path = ros_args[i + 1]
        try:
            with open(path, encoding="utf-8") as f:
                data = yaml.safe_load(f)
        except OSError as exc:
            raise ParameterError(f"cannot read params file {path}: {exc.strerror}") from None
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" line {mark.line + 1}" if mark is not None else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ParameterError(f"params file {path}{where}: not valid YAML ({problem})") from None
        if not isinstance(data, dict) or not all(isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict)
                                                 for v in data.values()):
            raise ParameterError(f"params file {path} is not ROS 2 parameter YAML "
                                 "(NODE_NAME: {ros__parameters: {NAME: VALUE}}, NODE_NAME may be /**)")


def node_main(prog: str, description: str, specs: Sequence[ParamSpec], factory: Callable[..., Any],
              argv: Sequence[str] | None = None, examples: Sequence[str] = ()) -> int:
    """Common ``main`` of the nodes: help, loopback DDS, init, spin until done or signal, clean shutdown.

    ``factory(context=...)`` builds the node; it may raise :class:`ParameterError`. A lifecycle
    node with ``autostart`` is configured and activated here; a failed ``configure`` (its
    parameter values) ends it with exit code 2 like a bad parameter at construction.
    The node's ``done`` attribute (optional) ends the spin, its ``exit_code`` is returned.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        wants_help, ros_args = split_argv(argv)
        if not wants_help:
            check_params_files(ros_args)
    except ParameterError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    if wants_help:
        print(help_text(prog, description, specs, examples))
        return ExitCode.OK

    from msg_tools.dds import apply_loopback_profile
    from msg_tools.runtime import StopFlag, spin_until

    try:
        apply_loopback_profile()
    except ValueError as exc:            # a bad DDS switch (ROS_DISCOVERY_SERVER, SILC_DDS_*): one line
        print(f"{prog}: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    flag = StopFlag()
    previous = {sig: signal.signal(sig, lambda s, _f: flag.stop(signal.Signals(s).name))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    node = None
    code = ExitCode.OK
    try:
        try:
            rclpy.init(args=[prog, *ros_args], context=context, signal_handler_options=SignalHandlerOptions.NO)
        except Exception as exc:  # noqa: BLE001 - rcl's argument errors (RCLError) are usage errors
            print(f"{prog}: bad ROS arguments: {_rcl_error_line(exc)}", file=sys.stderr, flush=True)
            return ExitCode.BAD_INPUT
        try:
            node = factory(context=context)
            if hasattr(node, "autostart_transitions"):
                node.autostart_transitions()
        except ParameterError as exc:
            print(f"{prog}: parameter error: {exc}", file=sys.stderr, flush=True)
            return ExitCode.BAD_INPUT
        recent: list[float] = []
        while True:
            try:
                spin_until(node, flag, done=lambda: bool(getattr(node, "done", False)))
                break
            except Exception as exc:  # noqa: BLE001 - e.g. rclpy's lifecycle service refusing a request
                now = time.monotonic()
                recent = [t for t in recent if now - t < INTERNAL_ERROR_WINDOW_S] + [now]
                if len(recent) > INTERNAL_ERRORS_TOLERATED:   # a crash is a bug: its traceback, a code to restart on
                    traceback.print_exc()
                    print(f"{prog}: internal error; exiting with code {ExitCode.INTERNAL}", file=sys.stderr, flush=True)
                    return ExitCode.INTERNAL
                print(f"{prog}: ERROR: internal error in a callback, ignored: {exc!r}", file=sys.stderr, flush=True)
        code = int(getattr(node, "exit_code", ExitCode.OK))
        if flag.stopped and not getattr(node, "done", False):
            if hasattr(node, "on_interrupt"):
                node.on_interrupt(flag.signal_name)
            code = ExitCode.INTERRUPTED if hasattr(node, "on_interrupt") else ExitCode.OK
    finally:
        if node is not None:
            node.destroy_node()
        try:
            rclpy.shutdown(context=context)
        except Exception:  # noqa: BLE001 - already shut down
            pass
        for sig, old in previous.items():
            signal.signal(sig, old)
    return code
