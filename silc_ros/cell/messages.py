"""The cell's job messages as plain data: identities, job commands, diagnostic statuses.

No ROS here: these are the decoded forms the job protocol works on (the ROS
adapters in :mod:`silc_ros.ros.interface` convert messages to and from them).

Identity of every map and scan: the label ``"job=<job_id>;layer=<n>"`` of the
leading dimension (see :mod:`silc_ros.ros.interface` for the full layout).

Job commands (``std_msgs/String`` holding a JSON object, parsed with
``json.loads`` only, never evaluated or unpickled)::

    {"command": "start" | "grant" | "republish" | "stop", "job_id": "...", "layers": L,
     "grant": n, "seq": k, "increment_nm": 150.0, "run_to_run": false}

A build of a print campaign (``silc-cell --builds K``) adds ``"campaign": "<id>", "build": b,
"builds": K`` (``b`` = 0..K-1, the printer's ``PrinterConfig.build``); a lone job's command has
none of them (its JSON and tag are those of earlier versions).
"""
from __future__ import annotations

import hashlib
import json
import re
import secrets
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# -- identity ------------------------------------------------------------------------------------
JOB_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_IDENTITY = re.compile(r"^job=(?P<job>[^;=]+);layer=(?P<layer>\d{1,9})(;auth=(?P<auth>[0-9a-f]{1,64}))?$")
ROWS_LABEL, COLS_LABEL = "rows", "cols"

# -- diagnostics status names (DiagnosticStatus.name); hardware_id is the cell's namespace --------
DIAG_PRINTER_LAYER = "printer/layer"
DIAG_PRINTER_INPUT = "printer/input"
DIAG_PRINTER_JOB = "printer/job"
#: A printer on the file exchange (real hardware): the layer it waits for, and why (``silc_ros.cell.exchange``).
DIAG_PRINTER_EXCHANGE = "printer/exchange"
DIAG_CONTROLLER_UPDATE = "controller/update"
DIAG_CONTROLLER_INPUT = "controller/input"
DIAG_CONTROLLER_JOB = "controller/job"
DIAG_PRINTER_READY = "printer/ready"
DIAG_CONTROLLER_READY = "controller/ready"
DIAG_SUPERVISOR_PROGRESS = "supervisor/progress"
DIAG_SUPERVISOR_METRICS = "supervisor/metrics"
DIAG_SUPERVISOR_SUMMARY = "supervisor/summary"
DIAG_SUPERVISOR_INPUT = "supervisor/input"

OK, WARN, ERROR = 0, 1, 2

COMMANDS = ("start", "grant", "republish", "stop")


def check_job_id(job_id: str) -> str:
    """Return ``job_id`` or raise ``ValueError`` unless it matches :data:`JOB_ID_PATTERN`."""
    if not isinstance(job_id, str) or not JOB_ID_PATTERN.match(job_id):
        raise ValueError(f"job id {job_id!r} must match {JOB_ID_PATTERN.pattern}")
    return job_id


def new_job_id() -> str:
    """A fresh job id such as ``job-20261213-075500-3fa2``."""
    return time.strftime("job-%Y%m%d-%H%M%S-") + secrets.token_hex(2)


def identity_label(job_id: str, layer: int, auth: str = "") -> str:
    """``"job=<job_id>;layer=<n>"`` (``";auth=<tag>"`` appended when signed), the label of the leading dimension."""
    return f"job={check_job_id(job_id)};layer={int(layer)}" + (f";auth={auth}" if auth else "")


def parse_label(label: str) -> tuple[str, int, str]:
    """``(job_id, layer, auth)`` of an identity label (``auth`` ``""`` when unsigned); ``ValueError`` if malformed."""
    match = _IDENTITY.match(label or "")
    if not match:
        raise ValueError(f"identity label {label!r} is not 'job=<id>;layer=<n>[;auth=<tag>]'")
    return check_job_id(match["job"]), int(match["layer"]), match["auth"] or ""


def parse_identity(label: str) -> tuple[str, int]:
    """``(job_id, layer)`` of an identity label; ``ValueError`` if malformed."""
    job_id, layer, _auth = parse_label(label)
    return job_id, layer


@dataclass(frozen=True)
class GridMessage:
    """A decoded map or scan: identity plus the ``M x N`` float32 array (``auth``: its tag, ``""`` if none)."""

    job_id: str
    layer: int
    array: np.ndarray
    auth: str = ""



#: The frame of every ``topography_image`` (the AFM).
IMAGE_FRAME_ID = "afm"


def image_fields_digest(encoding: str, height: int, width: int, step: int, frame_id: str, is_bigendian: int,
                        data: Any) -> str:
    """Digest of an image's content (what identifies it: it carries no job or layer of its own).

    ``data``: the pixel bytes; a bytes-like object is hashed in place, anything else as ``bytes(data)``.
    """
    digest = hashlib.sha256(f"{encoding}|{int(height)}|{int(width)}|{int(step)}|{frame_id}|{int(is_bigendian)}|"
                            .encode())
    try:
        digest.update(data)
    except TypeError:
        digest.update(bytes(data))
    return digest.hexdigest()[:32]


def scan_image_digest(scan_nm: np.ndarray) -> str:
    """The digest of the ``topography_image`` the printer publishes for ``scan_nm`` (32FC1, little endian)."""
    arr = np.ascontiguousarray(scan_nm, dtype="<f4")
    return image_fields_digest("32FC1", arr.shape[0], arr.shape[1], 4 * arr.shape[1], IMAGE_FRAME_ID, 0,
                               memoryview(arr.reshape(-1)).cast("B"))


# -- job commands --------------------------------------------------------------------------------
@dataclass(frozen=True)
class JobCommand:
    """A parsed job command (see the module docstring)."""

    command: str
    job_id: str
    layers: int
    grant: int = 0
    seq: int = 0
    increment_nm: float = 150.0
    run_to_run: bool = False
    auth: str = ""
    campaign: str = ""         # the campaign this job is a build of ("" = a lone job)
    build: int = 0             # its build index 0..builds-1 (PrinterConfig.build)
    builds: int = 0            # builds of the campaign (0 for a lone job)

    def __post_init__(self) -> None:
        if self.command not in COMMANDS:
            raise ValueError(f"unknown command {self.command!r}; expected one of {COMMANDS}")
        check_job_id(self.job_id)
        for name in ("layers", "grant", "seq"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be a nonnegative integer, got {value!r}")
        if self.layers < 1 or self.grant > self.layers:
            raise ValueError(f"need 1 <= layers and grant <= layers, got layers={self.layers} grant={self.grant}")
        if not np.isfinite(self.increment_nm) or self.increment_nm <= 0:
            raise ValueError(f"increment_nm must be positive, got {self.increment_nm!r}")
        for name in ("build", "builds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be a nonnegative integer, got {value!r}")
        if self.campaign:
            check_job_id(self.campaign)
            if not self.build < self.builds:
                raise ValueError(f"build index {self.build} of a campaign of {self.builds} builds "
                                 "(need build < builds)")
        elif self.build or self.builds:
            raise ValueError("build and builds need a campaign")

    def fields(self) -> dict[str, Any]:
        """The command's fields without its tag (what the tag covers)."""
        fields = {"command": self.command, "job_id": self.job_id, "layers": self.layers, "grant": self.grant,
                  "seq": self.seq, "increment_nm": self.increment_nm, "run_to_run": self.run_to_run}
        if self.campaign:
            fields.update(campaign=self.campaign, build=self.build, builds=self.builds)
        return fields

    def to_json(self) -> str:
        """The JSON text of this command (what ``std_msgs/String.data`` carries)."""
        return json.dumps({**self.fields(), **({"auth": self.auth} if self.auth else {})})


def parse_command(text: str) -> JobCommand:
    """Parse a job command JSON text; ``ValueError`` for anything malformed."""
    if len(text) > 4096:
        raise ValueError(f"job command of {len(text)} characters is too long")
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"job command is not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise ValueError("job command must be a JSON object")
    unknown = set(obj) - {"command", "job_id", "layers", "grant", "seq", "increment_nm", "run_to_run", "auth",
                          "campaign", "build", "builds"}
    if unknown:
        raise ValueError(f"job command has unknown fields {sorted(unknown)}")
    try:
        increment = float(obj.get("increment_nm", 150.0))
    except (TypeError, ValueError):
        raise ValueError("increment_nm must be a number") from None
    run_to_run = obj.get("run_to_run", False)
    if not isinstance(run_to_run, bool):
        raise ValueError("run_to_run must be true or false")
    auth, campaign = obj.get("auth", ""), obj.get("campaign", "")
    if not isinstance(auth, str) or not isinstance(campaign, str):
        raise ValueError("auth and campaign must be strings")
    return JobCommand(command=str(obj.get("command")), job_id=obj.get("job_id"), layers=obj.get("layers"),
                      grant=obj.get("grant", 0), seq=obj.get("seq", 0), increment_nm=increment,
                      run_to_run=run_to_run, auth=auth, campaign=campaign, build=obj.get("build", 0),
                      builds=obj.get("builds", 0))


# -- diagnostics ---------------------------------------------------------------------------------
def format_value(value: Any) -> str:
    """A KeyValue string: floats with ``repr`` (round-trips exactly), others with ``str``."""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    return str(value)


@dataclass(frozen=True)
class Status:
    """A decoded ``DiagnosticStatus``."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: dict[str, str] = field(default_factory=dict)

    def number(self, key: str, default: float = float("nan")) -> float:
        try:
            return float(self.values[key])
        except (KeyError, ValueError):
            return default

    def integer(self, key: str, default: int = -1) -> int:
        try:
            return int(self.values[key])
        except (KeyError, ValueError):
            return default


def belongs(hardware_id: str, namespace: str) -> bool:
    """Whether a status with ``hardware_id`` comes from the cell in ``namespace`` (``"/"`` = root).

    Cells write their namespace (``/cell1``); older bags wrote the node's full name (``/cell1/printer_node``).
    """
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    return hardware_id == ns or (hardware_id.rsplit("/", 1)[0] or "/") == ns


def collect_layer_reports(reports: list[Status], job_id: str, model_uncertainty: dict[int, float],
                          update_ms: dict[int, float]) -> list[Status]:
    """File the per-layer printer/controller reports of ``job_id`` (first one per layer wins).

    Returns the other statuses of the job (errors, progress) for the caller.
    """
    others = []
    for status in reports:
        if status.values.get("job", "") not in (job_id, ""):
            continue
        layer = status.integer("layer")
        if status.name == DIAG_PRINTER_LAYER:
            model_uncertainty.setdefault(layer, status.number("model_uncertainty"))
        elif status.name == DIAG_CONTROLLER_UPDATE:
            update_ms.setdefault(layer, status.number("update_ms"))
        else:
            others.append(status)
    return others
