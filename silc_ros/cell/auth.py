"""Who may speak in a cell: a per-run key known only to the cell's processes, and message tags (HMAC).

The installed rclpy (7.1) gives a subscriber no publisher GID in its message info
(only timestamps and sequence numbers), and the Fast DDS library in these wheels
has no security plugins, so the cell authenticates its own messages: ``silc-cell``
draws a fresh random key for every run (:func:`new_token`) and hands it to its
children in the environment (:data:`TOKEN_ENV`; never on a command line, in a
parameter or in a message). Every map, scan, job command, diagnostic status and
recorder status the cell publishes carries a tag, HMAC-SHA256 of its content
under that key, truncated to 128 bits:

* maps and scans: ``;auth=<tag>`` appended to the identity label of ``dim[0]``
  (``job=<id>;layer=<n>;auth=<tag>``), over the label and the float32 data;
* job commands: the JSON field ``auth``, over the other fields;
* diagnostic statuses: the key/value ``auth``, over level, name, message,
  hardware id and the other values;
* recorder status: the field ``auth`` (``msg-tools record --status-key-env``).

A node with a key refuses (one ERROR line and diagnostic) anything without a valid
tag, so a message from another participant never displaces the genuine one.
Limits: the tag proves the message was made by a process holding the key, not
when: a recorded genuine message can be replayed, and the protocol treats a
replay as the duplicate it is (printing stays exactly once); the key of a run
dies with it (a resumed job gets a new one). Nothing is secret on the wire
(anyone on the domain can read the data), flooding a topic still costs
re-publication requests, and the lifecycle, parameter and job-control services
are not covered: keep cells on their own domain or discovery server.
"""
from __future__ import annotations

import dataclasses
import hashlib
import hmac
import json
import os
import secrets
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .messages import GridMessage, JobCommand, Status, format_value

#: Environment variable that carries the run's key (hex) to the cell's processes.
TOKEN_ENV = "SILC_CELL_TOKEN"
TAG_HEX = 32
#: The reason given when a message lacks a valid tag.
UNSIGNED = "not signed with this cell's key (another participant on the domain?)"


def new_token() -> str:
    """A fresh random key (256 bits, hex)."""
    return secrets.token_hex(32)


@dataclass(frozen=True)
class CellKey:
    """The key of one cell run; makes and checks the tags of its messages."""

    secret: bytes

    def __post_init__(self) -> None:
        if len(self.secret) < 16:
            raise ValueError("a cell key needs at least 128 bits")

    @classmethod
    def from_hex(cls, text: str) -> "CellKey":
        try:
            return cls(bytes.fromhex(text))
        except ValueError:
            raise ValueError(f"{TOKEN_ENV} must be hex (at least 32 digits)") from None

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> "CellKey | None":
        """The key in :data:`TOKEN_ENV`, ``None`` when the process runs without one (standalone)."""
        text = (os.environ if environ is None else environ).get(TOKEN_ENV, "")
        return cls.from_hex(text) if text else None

    def tag(self, *parts: bytes) -> str:
        mac = hmac.new(self.secret, digestmod=hashlib.sha256)
        for part in parts:
            mac.update(len(part).to_bytes(8, "little"))
            mac.update(part)
        return mac.hexdigest()[:TAG_HEX]

    def check(self, tag: str, *parts: bytes) -> bool:
        return isinstance(tag, str) and hmac.compare_digest(tag, self.tag(*parts))

    # -- maps and scans ------------------------------------------------------------------------
    def grid_tag(self, job_id: str, layer: int, array: np.ndarray) -> str:
        data = np.ascontiguousarray(array, dtype="<f4")
        return self.tag(b"grid", f"{job_id};{int(layer)};{data.shape}".encode(), _bytes_view(data))

    def grid_ok(self, grid: GridMessage) -> bool:
        return self.check(grid.auth, b"grid", f"{grid.job_id};{int(grid.layer)};{np.shape(grid.array)}".encode(),
                          _bytes_view(np.ascontiguousarray(grid.array, dtype="<f4")))

    # -- job references ------------------------------------------------------------------------
    def reference_tag(self, job_id: str, names: tuple[str, ...] | list[str], planes: np.ndarray) -> str:
        data = np.ascontiguousarray(planes, dtype="<f8")
        return self.tag(b"reference", f"{job_id};{','.join(names)};{data.shape}".encode(), data.tobytes())

    def reference_ok(self, job_id: str, reference: Any, error_weight: np.ndarray | None, auth: str) -> bool:
        from ..model.patterns import reference_planes
        names, planes = reference_planes(reference, error_weight)
        return self.check(auth, b"reference", f"{job_id};{','.join(names)};{np.shape(planes)}".encode(),
                          np.ascontiguousarray(planes, dtype="<f8").tobytes())

    # -- job commands --------------------------------------------------------------------------
    def fields_tag(self, kind: str, fields: Mapping[str, Any]) -> str:
        return self.tag(kind.encode(), _canonical({k: v for k, v in fields.items() if k != "auth"}))

    def sign_command(self, cmd: JobCommand) -> JobCommand:
        return dataclasses.replace(cmd, auth=self.fields_tag("command", cmd.fields()))

    def command_ok(self, cmd: JobCommand) -> bool:
        return self.check(cmd.auth, b"command", _canonical(cmd.fields()))

    # -- diagnostics ---------------------------------------------------------------------------
    def status_tag(self, level: int, name: str, message: str, hardware_id: str, values: Mapping[str, Any]) -> str:
        text = {k: format_value(v) for k, v in values.items() if k != "auth"}
        return self.fields_tag("status", {"level": int(level), "name": name, "message": message,
                                          "hardware_id": hardware_id, "values": text})

    def status_ok(self, status: Status) -> bool:
        return self.check(status.values.get("auth", ""), b"status", _canonical(
            {"level": int(status.level), "name": status.name, "message": status.message,
             "hardware_id": status.hardware_id, "values": {k: v for k, v in status.values.items() if k != "auth"}}))


def _bytes_view(array: np.ndarray) -> memoryview:
    """The bytes of a C-contiguous array without a copy (a 4 MB map is hashed in place)."""
    return memoryview(array.reshape(-1)).cast("B")


def _canonical(fields: Mapping[str, Any]) -> bytes:
    return json.dumps(dict(fields), sort_keys=True, separators=(",", ":")).encode()


__all__ = ["TOKEN_ENV", "UNSIGNED", "CellKey", "new_token"]
