"""The cell's ROS interface: topic names, QoS, the job/layer identity convention, conversions, messages.

This module is the only place where these live; the nodes, ``silc-cell``, the
report and the tests import them from here. See ``docs/ros_cell.md``.

Topics (relative names, so ``--ros-args -r __ns:=/cellN`` and remapping work)
-----------------------------------------------------------------------------
==================  ==============================  ======================  ====================
topic               type                            publisher               subscribers
==================  ==============================  ======================  ====================
``job_command``     std_msgs/String (JSON)          supervisor              printer, controller
``pulse_width_map`` std_msgs/Float32MultiArray, µs  controller              printer
``topography_scan`` std_msgs/Float32MultiArray, nm  printer                 controller, supervisor
``topography_image`` sensor_msgs/Image 32FC1, nm    printer                 (viewers)
``diagnostics``     diagnostic_msgs/DiagnosticArray printer, controller,    supervisor
                                                    supervisor
``job_reference``   std_msgs/Float64MultiArray, nm  controller              (recorder, replay,
                                                                            report, viewers)
==================  ==============================  ======================  ====================

``job_reference`` is the reference the controller works with (the desired
increment ``Δg_d``, film and keep-out masks, the layer at which each pixel
stops growing, and the constrained law's error weight ``W`` when it has one),
published once per job, transient-local, so every bag records the job's
desired part: dims ``[{label: "job=<job_id>;reference", size: 1},
{label: "increment_nm,film,keep_out,stop_layer[,error_weight]", size: P},
{rows, M}, {cols, N}]`` (float64; ``stop_layer`` is ``inf`` where a pixel never
stops).

Layout and identity of every map and scan
-----------------------------------------
Row-major ``float32`` with three dimensions, sizes and strides as the
MultiArray documentation prescribes (``stride[i] = size[i] * ... * size[-1]``,
``data_offset = 0``), so a generic consumer decodes a ``1 x M x N`` array::

    dim[0] = {label: "job=<job_id>;layer=<n>", size: 1, stride: M*N}
    dim[1] = {label: "rows",                    size: M, stride: M*N}
    dim[2] = {label: "cols",                    size: N, stride: N}

The leading unit dimension carries the identity, so every message names its
job and layer by itself (duplicates are dropped, bags replay without side
information) and the layout stays valid for any consumer that ignores labels.
A map of layer ``n`` is the input that prints layer ``n``; the scan of layer
``n`` is taken after printing it; the scan of layer 0 is the substrate.
``job_id`` matches :data:`JOB_ID_PATTERN` (no ``;`` or ``=``, safe as a file name).

The ``topography_image`` is the same scan for image viewers (``32FC1``, nm,
``step = 4 * cols``, ``header.frame_id = "afm"``); it is published right after
the scan it copies and carries no identity of its own.

QoS
---
* Maps, scans, images and diagnostics: **reliable**, volatile, keep-last
  :data:`DATA_DEPTH`. Reliable because a layer cannot be undone or recovered: a
  lost map stalls the printer, a lost scan leaves the controller (and the
  metrics) without the measurement of a printed layer. The supervisor's
  retries recover from a loss, but only after a timeout; reliability makes the
  normal path lossless. Volatile because recovery goes through explicit,
  idempotent re-publication (a restarted node must never be fed another
  run's history). A reliable writer also serves best-effort readers (viewers).
* ``job_command``: reliable, **transient-local**, keep-last
  :data:`COMMAND_DEPTH`, so a node that (re)starts late gets the job in force:
  every command carries the whole job state (job id, layer count, layers
  granted), so the latest one alone is enough.

Job commands, identities and diagnostic statuses as plain data live in
:mod:`silc_ros.cell.messages` (re-exported here for the nodes).
"""
from __future__ import annotations

import json
from typing import Any, Iterable, Mapping

import numpy as np

from msg_tools.arrays import (
    multiarray_to_numpy,
    numpy_to_float32_multiarray,
    numpy_to_float64_multiarray,
    numpy_to_image,
)

from ..cell.auth import UNSIGNED, CellKey
from ..cell.messages import (  # noqa: F401
    COLS_LABEL,
    COMMANDS,
    DIAG_CONTROLLER_INPUT,
    DIAG_CONTROLLER_JOB,
    DIAG_CONTROLLER_READY,
    DIAG_CONTROLLER_UPDATE,
    DIAG_PRINTER_INPUT,
    DIAG_PRINTER_JOB,
    DIAG_PRINTER_LAYER,
    DIAG_PRINTER_READY,
    DIAG_SUPERVISOR_INPUT,
    DIAG_SUPERVISOR_METRICS,
    DIAG_SUPERVISOR_PROGRESS,
    DIAG_SUPERVISOR_SUMMARY,
    ERROR,
    IMAGE_FRAME_ID,
    OK,
    ROWS_LABEL,
    WARN,
    GridMessage,
    JobCommand,
    Status,
    belongs,
    check_job_id,
    collect_layer_reports,
    format_value,
    identity_label,
    image_fields_digest,
    new_job_id,
    parse_command,
    parse_identity,
    parse_label,
)
from ..model.patterns import reference_from_planes, reference_planes

# -- topics --------------------------------------------------------------------------------------
JOB_COMMAND = "job_command"
PULSE_WIDTH_MAP = "pulse_width_map"
TOPOGRAPHY_SCAN = "topography_scan"
TOPOGRAPHY_IMAGE = "topography_image"
DIAGNOSTICS = "/diagnostics"      # absolute, as ROS diagnostic aggregators expect; hardware_id = the cell's namespace
RECORDER_STATUS = "recorder_status"
JOB_REFERENCE = "job_reference"
CELL_TOPICS = (JOB_COMMAND, PULSE_WIDTH_MAP, TOPOGRAPHY_SCAN, TOPOGRAPHY_IMAGE, DIAGNOSTICS, JOB_REFERENCE)

DATA_DEPTH = 10
COMMAND_DEPTH = 10

# -- maps and scans ------------------------------------------------------------------------------
def grid_to_msg(array: np.ndarray, job_id: str, layer: int, key: CellKey | None = None) -> Any:
    """``Float32MultiArray`` of an ``M x N`` map or scan in the cell's layout (no per-element loop).

    With the cell's ``key`` the identity label carries the message's tag (``;auth=<tag>``).
    """
    arr = np.asarray(array, dtype=np.float32)
    if arr.ndim != 2:
        raise ValueError(f"a map or scan is 2-D, got shape {arr.shape}")
    auth = key.grid_tag(job_id, layer, arr) if key is not None else ""
    return numpy_to_float32_multiarray(arr[None], [identity_label(job_id, layer, auth), ROWS_LABEL, COLS_LABEL])


def msg_to_grid(msg: Any, shape: tuple[int, int] | None = None) -> GridMessage:
    """Decode and validate a map or scan; ``ValueError`` with a clear reason for any layout problem.

    ``shape``, when given, is the ``(rows, cols)`` the receiver expects. Values are
    not checked here (NaN/Inf or limits are the receiver's business).
    """
    dims = list(msg.layout.dim)
    if len(dims) != 3:
        raise ValueError(f"layout has {len(dims)} dimensions, expected 3 (identity, rows, cols)")
    job_id, layer, auth = parse_label(dims[0].label)
    if dims[1].label != ROWS_LABEL or dims[2].label != COLS_LABEL:
        raise ValueError(f"layout labels {[d.label for d in dims[1:]]} are not ['rows', 'cols']")
    sizes = [int(d.size) for d in dims]
    rows, cols = sizes[1], sizes[2]
    if sizes[0] != 1 or rows < 1 or cols < 1:
        raise ValueError(f"layout sizes {sizes} are not [1, rows >= 1, cols >= 1]")
    expected_strides = [rows * cols, rows * cols, cols]
    strides = [int(d.stride) for d in dims]
    if strides != expected_strides:
        raise ValueError(f"layout strides {strides} are not row-major {expected_strides}")
    if int(msg.layout.data_offset) != 0:
        raise ValueError(f"layout data_offset is {msg.layout.data_offset}, expected 0")
    if len(msg.data) != rows * cols:
        raise ValueError(f"data has {len(msg.data)} values, layout says {rows}x{cols} = {rows * cols}")
    if shape is not None and (rows, cols) != tuple(shape):
        raise ValueError(f"grid is {rows}x{cols}, expected {shape[0]}x{shape[1]}")
    return GridMessage(job_id, layer, multiarray_to_numpy(msg)[0], auth)


def scan_image(scan_nm: np.ndarray, stamp: Any = None) -> Any:
    """``sensor_msgs/Image`` (32FC1, nm, step = 4 * cols, frame ``afm``, ``header.stamp``) of a scan."""
    msg = numpy_to_image(np.asarray(scan_nm, dtype=np.float32), "32FC1", frame_id=IMAGE_FRAME_ID)
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


def reference_to_msg(reference: Any, job_id: str, error_weight: np.ndarray | None = None,
                     key: CellKey | None = None) -> Any:
    """``Float64MultiArray`` of a job's reference (see the module docstring), exact to the bit.

    With the cell's ``key`` the identity label ends in ``;auth=<tag>`` (HMAC over the planes).
    """
    names, planes = reference_planes(reference, error_weight)
    label = f"job={check_job_id(job_id)};reference"
    if key is not None:
        label += f";auth={key.reference_tag(job_id, names, planes)}"
    return numpy_to_float64_multiarray(planes[None], [label, ",".join(names), ROWS_LABEL, COLS_LABEL])


def msg_to_reference(msg: Any, name: str = "reference") -> tuple[str, Any, np.ndarray | None, str]:
    """``(job_id, reference, error weight or None, auth tag or "")`` of a ``job_reference`` message.

    ``ValueError`` if malformed.
    """
    dims = list(msg.layout.dim)
    label = dims[0].label if dims else ""
    identity, _, auth = label.partition(";auth=")
    if len(dims) != 4 or not identity.startswith("job=") or not identity.endswith(";reference"):
        raise ValueError(f"job_reference layout {[d.label for d in dims]} is not "
                         "[job=<id>;reference[;auth=<tag>], planes, rows, cols]")
    job_id = check_job_id(identity[len("job="):-len(";reference")])
    planes = multiarray_to_numpy(msg)
    if planes.shape[0] != 1:
        raise ValueError(f"job_reference holds {planes.shape[0]} references, expected 1")
    reference, weight = reference_from_planes(dims[1].label.split(","), planes[0], name)
    return job_id, reference, weight, auth


def image_digest(msg: Any) -> str:
    """:func:`~silc_ros.cell.messages.image_fields_digest` of a received ``sensor_msgs/Image``."""
    return image_fields_digest(msg.encoding, msg.height, msg.width, msg.step, msg.header.frame_id,
                               msg.is_bigendian, msg.data)


def sample_key(info: Any) -> tuple[int, int] | None:
    """The identity of one DDS sample in rclpy's message info: (source timestamp ns, publication sequence number).

    The same sample has the same key in every reader (the recorder reports the keys it wrote).
    """
    if not isinstance(info, dict):
        return None
    stamp, seq = info.get("source_timestamp"), info.get("publication_sequence_number")
    return None if stamp is None or seq is None else (int(stamp), int(seq))


def parse_recorder_status(text: str, roles: Mapping[str, str], key: CellKey | None) -> dict[str, list[tuple]]:
    """The samples a ``msg-tools record --status-topic`` status reports, by role of ``roles`` (topic -> role).

    With the cell's ``key`` the status must carry the recorder's tag (``--status-key-env``); ``ValueError``
    for anything malformed or unsigned.
    """
    from msg_tools.record import status_auth
    if len(text) > 1_000_000:
        raise ValueError(f"status of {len(text)} characters is too long")
    try:
        fields = json.loads(text)
        recorded = fields["recorded"]
    except (ValueError, KeyError, TypeError):
        raise ValueError("not a recorder status (JSON with 'recorded')") from None
    if not isinstance(recorded, dict):
        raise ValueError("'recorded' is not an object")
    if key is not None and fields.get("auth") != status_auth(key.secret.hex().encode(), fields):
        raise ValueError(UNSIGNED)
    out: dict[str, list[tuple]] = {}
    for topic, samples in recorded.items():
        role = roles.get(topic)
        if role is None or not isinstance(samples, list):
            continue
        try:
            out[role] = [(int(stamp), int(seq)) for stamp, seq in samples]
        except (TypeError, ValueError):
            raise ValueError(f"the samples of {topic} are not [stamp, seq] pairs") from None
    return out


def label_of(msg: Any) -> str:
    """The identity label of a (possibly malformed) map or scan, ``"?"`` if it has none."""
    try:
        return str(msg.layout.dim[0].label) if len(msg.layout.dim) else "?"
    except (AttributeError, IndexError, TypeError):
        return "?"


# -- QoS -----------------------------------------------------------------------------------------
def data_qos(depth: int = DATA_DEPTH) -> Any:
    """Maps, scans, images, diagnostics: reliable, volatile, keep-last :data:`DATA_DEPTH` (or ``depth``)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def command_qos() -> Any:
    """Job commands: reliable, transient-local, keep-last :data:`COMMAND_DEPTH` (late joiners)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=COMMAND_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def reference_qos() -> Any:
    """The job reference: reliable, transient-local, keep-last 1 (a late joiner gets the job's reference)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


# -- diagnostics ---------------------------------------------------------------------------------
def diagnostic_array(statuses: Iterable[tuple[int, str, str, Mapping[str, Any]]], hardware_id: str,
                     stamp: Any = None, key: CellKey | None = None) -> Any:
    """``DiagnosticArray`` of ``(level, name, message, values)`` tuples (each signed with ``key``: value ``auth``)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    msg = DiagnosticArray()
    if stamp is not None:
        msg.header.stamp = stamp
    signed = [(level, name, message, {**values, "auth": key.status_tag(level, name, message, hardware_id, values)}
               if key is not None else values) for level, name, message, values in statuses]
    msg.status = [DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hardware_id,
                                   values=[KeyValue(key=k, value=format_value(v)) for k, v in values.items()])
                  for level, name, message, values in signed]
    return msg


def command_to_msg(command: JobCommand, key: CellKey | None = None) -> Any:
    """``std_msgs/String`` carrying the JSON of a job command (signed with ``key``)."""
    from std_msgs.msg import String
    return String(data=(key.sign_command(command) if key is not None else command).to_json())


def publish_status(node: Any, publisher: Any, level: int, name: str, message: str, *, cell_key: CellKey | None = None,
                   **values: Any) -> None:
    """Publish one status of ``node`` on ``publisher``: hardware_id = the node's namespace (its cell), stamped now."""
    publisher.publish(diagnostic_array([(level, name, message, values)], node.get_namespace(),
                                       node.get_clock().now().to_msg(), cell_key))


def statuses(msg: Any) -> list[Status]:
    """The statuses of a ``DiagnosticArray`` as :class:`Status` objects."""
    out = []
    for s in msg.status:
        level = s.level[0] if isinstance(s.level, (bytes, bytearray)) else int(s.level)
        out.append(Status(int(level), s.name, s.message, s.hardware_id, {kv.key: kv.value for kv in s.values}))
    return out


def topic_path(namespace: str, topic: str) -> str:
    """Fully qualified name of a cell topic in ``namespace`` (``""`` or ``"/"`` = root; absolute topics stay)."""
    if topic.startswith("/"):
        return topic
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{topic}"
