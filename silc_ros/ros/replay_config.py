"""A node's configuration from a recorded job: the ``-p NAME:=VALUE`` parameters that restart it as recorded.

* **printer_node**: from the configuration the printer reported in the bag (the
  ``printer/job`` diagnostic's ``printer_config``, in every bag the cell ever wrote),
  checked by building the printer from the parameters and comparing.
* **controller_node**: the law and grid from, in this order, the parameters given
  by the caller (``law``), the bag's ``custom_data`` ``controller_params`` (what
  ``silc-cell`` records), the job's ``cell/job.json`` beside the bag (``silc-cell``
  job directories of older versions), and the printer's grid; the reference and the
  error weights from the bag's ``job_reference`` (files written by the caller).

:func:`law_params` turns ``silc-cell``'s law options into controller parameters, for
``silc-cell`` itself and for replays of job directories.
"""
from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from ..cell.jobdir import JobDir
from ..cell.record import CellRecord
from ..errors import InputError
from ..laws.presets import preset_key
from ..model.plant import PrinterConfig
from ..model.references import DEFAULT_INCREMENT_NM
from .params import ParameterError, coerce, printer_config_from_values


class ReplayConfigError(InputError):
    """The bag does not say enough to restart the node (one line: what is missing, what to give)."""


def param_text(value: Any) -> str:
    """``value`` as rcl parses a ``-p NAME:=VALUE`` (floats with ``repr``, so they round-trip exactly)."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ",".join(repr(float(v)) for v in np.ravel(np.asarray(value, dtype=float))) + "]"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def param(name: str, value: Any) -> str:
    """``NAME:=VALUE`` of one node parameter."""
    return f"{name}:={param_text(value)}"


#: PrinterConfig.as_dict() keys that are node parameters of the same name.
_PRINTER_FIELDS = ("rows", "cols", "seed", "noise_mode", "noise_variance", "interval_halfwidth", "repetitive_error",
                   "spreading_per_nm", "substrate_roughness_nm", "substrate_correlation_px", "scan_noise_nm",
                   "pitch_um", "run_to_run")
_CALIBRATION = {"reference_pulse_us": "reference_pulse_us", "reference_volume_fl": "reference_volume_fl",
                "exponent": "calibration_exponent", "min_pulse_us": "min_pulse_us", "max_pulse_us": "max_pulse_us"}


def printer_parameters(printer_config: Mapping[str, Any]) -> list[str]:
    """``printer_node`` parameters that rebuild the recorded ``PrinterConfig.as_dict()`` exactly.

    Raises
    ------
    ReplayConfigError
        For a configuration the node cannot be given, or that the parameters would not reproduce.
    """
    if not printer_config:
        raise ReplayConfigError("the bag has no printer configuration (no printer/job diagnostic with "
                                "printer_config): it was not recorded by silc-cell")
    config = dict(printer_config)
    params = [param(name, config[name]) for name in _PRINTER_FIELDS if name in config]
    params += [param(node_name, config["calibration"][key]) for key, node_name in _CALIBRATION.items()]
    params.append(param("kernel", config["kernel_nm_per_um"]))
    if config.get("kernel_offset_nm_per_um") is not None:
        params.append(param("kernel_offset", config["kernel_offset_nm_per_um"]))
    from .printer_node import SPECS
    rebuilt = printer_config_from_values(parameter_values(SPECS, params)).as_dict()
    defaults = PrinterConfig().as_dict()      # a key an older version did not record had its default value
    differ = sorted(k for k in set(rebuilt) | set(config)
                    if _canonical(rebuilt.get(k)) != _canonical(config.get(k, defaults.get(k))))
    if differ:
        raise ReplayConfigError(f"printer_node cannot be configured as recorded: {', '.join(differ)} "
                                "have no printer_node parameter")
    return params


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


def parameter_values(specs: Sequence[Any], params: Sequence[str]) -> dict[str, Any]:
    """The values a node with ``specs`` takes from ``NAME:=VALUE`` items (YAML values, as rcl parses them)."""
    values = {spec.name: spec.default for spec in specs}
    by_name = {spec.name: spec for spec in specs}
    for item in params:
        name, _, text = item.partition(":=")
        if name not in by_name:
            raise ReplayConfigError(f"the recorded parameter {name!r} is not a parameter of this version's node")
        try:
            values[name] = coerce(by_name[name], yaml.safe_load(text))
        except (ParameterError, yaml.YAMLError) as exc:
            raise ReplayConfigError(f"the recorded parameter {item!r} is refused: {exc}") from None
    return values


def parse_params_text(text: str) -> list[str]:
    """``NAME:=VALUE`` items of a ``-p a:=1 -p b:=2`` text (what ``silc-cell`` records as custom data)."""
    words = shlex.split(text)
    if len(words) % 2 or any(flag != "-p" for flag in words[::2]):
        raise ReplayConfigError(f"recorded node parameters {text!r} are not of the form -p NAME:=VALUE ...")
    return words[1::2]


def law_params(options: Mapping[str, Any]) -> list[str]:
    """Controller parameters of ``silc-cell``'s law options (``test``, ``algorithm``, ``q``, ``s``, ``r``, ...)."""
    params = [param("preset", preset_key(options.get("test") or "4"))]
    for name in ("algorithm", "q", "s", "r", "terminal", "n_mpc", "margin_weight", "roughness_weight"):
        if options.get(name) is not None:
            params.append(param(name, options[name]))
    return params + list(options.get("controller_param") or [])


def _job_file_params(bag: Path) -> list[str] | None:
    job_dir = JobDir(bag)
    if not job_dir.job_file.is_file():
        return None
    try:
        options = job_dir.read_job()["options"]
    except InputError as exc:
        raise ReplayConfigError(str(exc)) from None
    if options.get("pattern", "flat") != "flat" or options.get("keep_out"):
        return None          # a patterned job of this version records its law in the bag itself
    return law_params(options)


def controller_parameters(record: CellRecord, bag: str | Path, law: Sequence[str] = (), *,
                          reference_file: str | None = None, weights_file: str | None = None) -> tuple[list[str], str]:
    """``(controller_node parameters, where the law came from)`` of the recorded job.

    ``law`` (``NAME:=VALUE`` items) replaces the recorded law; ``reference_file`` / ``weights_file``
    hold the recorded ``job_reference`` (see :func:`silc_ros.model.patterns.save_reference`).
    """
    recorded = record.custom_data.get("controller_params")
    if law:
        params, source = list(law), "the command line"
    elif recorded is not None:
        params, source = parse_params_text(recorded), "the bag's custom_data controller_params"
    else:
        from_job = _job_file_params(Path(bag))
        if from_job is None:
            raise ReplayConfigError(
                f"{bag} records no controller configuration (a bag of an older silc-cell: no controller_params "
                "in its custom_data, no cell/job.json beside it); give the law as silc-cell takes it, "
                "e.g. --test 4, or --law ho_silc --q 1,1 --s 0.03 --r 0.01")
        params, source = from_job, str(JobDir(bag).job_file)
    given = {item.partition(":=")[0] for item in params}
    grid = [param(name, record.printer_config[name]) for name in ("rows", "cols", "run_to_run")
            if name not in given and name in record.printer_config]
    if record.increment_nm != DEFAULT_INCREMENT_NM and "increment_nm" not in given:
        grid.append(param("increment_nm", record.increment_nm))
    files = [param("pattern", reference_file)] if reference_file else []
    files += [param("error_weights", weights_file)] if weights_file else []
    from .controller_node import SPECS
    parameter_values(SPECS, grid + params + files)            # every name and value as the node takes it
    return grid + params + files, source


__all__ = ["ReplayConfigError", "controller_parameters", "law_params", "param", "param_text", "parameter_values",
           "parse_params_text", "printer_parameters"]
