"""The file exchange between the cell and a real printer PC and AFM: layout, files, markers (no ROS, no clock).

The cell and the lab share one directory (``exchange_dir``, usually a network share; see
``docs/hardware.md``). Everything about its layout is defined here, once::

    DIR/outbox/<job>/layer_0007/map.npy         pulse widths (µs), float64, row 0 = first printed row
    DIR/outbox/<job>/layer_0007/map.csv         the same numbers as plain CSV (one grid row per line)
    DIR/outbox/<job>/layer_0007/manifest.json   job, layer, grid, units, limits, sha256 of map.npy
    DIR/outbox/<job>/layer_0007/READY           written last: the layer may be printed
    DIR/inbox/<job>/layer_0007/<scan file>      the raw AFM file of the layer (.gwy, .ibw, .spm, ...)
    DIR/inbox/<job>/layer_0007/scan.json        optional: channel, nominal rotation / offset, flip, pixel size
    DIR/inbox/<job>/layer_0007/DONE             written last: the scan file is complete (may name it)
    DIR/qa/<job>/layer_0007.png                 what the cell made of the scan (unless qa_dir is elsewhere)

Layer 0 is the bare substrate: its outbox holds a manifest of kind ``substrate`` (no map) and
``READY``; the lab scans the substrate before anything is printed.

Every file the cell writes is atomic (temporary file, ``fsync``, ``rename``, ``fsync`` of the
directory: :func:`~silc_ros.cell.durable_state.atomic_write`), and the marker goes last, so a
reader that sees ``READY`` sees the whole layer. The lab is asked for the same discipline
(``DONE`` last) but the cell does not rely on it: a scan file that is missing, truncated or
unreadable when ``DONE`` is there is an :class:`ScanFileError` naming the file and the reason,
and the file is read again when it changes (:attr:`ArrivedScan.signature`).

The exchange directory is durable state: a map whose ``READY`` exists has been handed over and is
never written again (:func:`sent_manifest`), and a scan in the inbox stays there until the job's
directory is removed by the lab.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .durable_state import atomic_write_bytes
from .messages import check_job_id

#: Version tag of the layout and the manifest (``manifest.json``'s ``protocol``).
PROTOCOL = "silc-exchange/1"
#: Default bound of the wait for a layer's scan before one ERROR says it is late (s).
DEFAULT_SCAN_TIMEOUT_S = 600.0
OUTBOX, INBOX, QA = "outbox", "inbox", "qa"
MAP_NPY, MAP_CSV, MANIFEST, READY = "map.npy", "map.csv", "manifest.json", "READY"
SCAN_META, DONE = "scan.json", "DONE"
#: Manifest kinds: a map to print, or the request to scan the bare substrate (layer 0).
KIND_MAP, KIND_SUBSTRATE = "map", "substrate"
#: Image flips a ``scan.json`` may state (applied to the file's height array before anything else).
FLIPS = ("none", "rows", "cols", "both")
#: Files of an inbox layer directory that are not the scan (hidden and temporary files are ignored too).
NOT_SCANS = (SCAN_META, DONE)
NOT_SCAN_SUFFIXES = (".tmp", ".part", ".partial", ".json")


class ExchangeError(ValueError):
    """A file of the exchange directory is missing, incomplete or not what it must be."""

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        self.path, self.reason = Path(path), reason
        super().__init__(f"{self.path}: {reason}")


class ManifestError(ExchangeError):
    """An outbox layer (manifest, map, ``READY``) is inconsistent."""


class ScanFileError(ExchangeError):
    """An inbox layer has ``DONE`` but its scan file (or ``scan.json``) cannot be used."""


def layer_name(layer: int) -> str:
    """``layer_0007``: the directory of layer 7 (zero padded, so the names sort)."""
    if int(layer) < 0:
        raise ValueError(f"layer must be >= 0, got {layer}")
    return f"layer_{int(layer):04d}"


@dataclass(frozen=True)
class ExchangeLayout:
    """Where every file of the exchange lives (``root`` = ``exchange_dir``; ``qa_root`` default ``root/qa``)."""

    root: Path
    qa_root: Path | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))
        if self.qa_root is not None:
            object.__setattr__(self, "qa_root", Path(self.qa_root))

    def outbox(self, job_id: str, layer: int) -> Path:
        return self.root / OUTBOX / check_job_id(job_id) / layer_name(layer)

    def inbox(self, job_id: str, layer: int) -> Path:
        return self.root / INBOX / check_job_id(job_id) / layer_name(layer)

    def qa_picture(self, job_id: str, layer: int) -> Path:
        return (self.qa_root or self.root / QA) / check_job_id(job_id) / f"{layer_name(layer)}.png"

    def sent_layers(self, job_id: str) -> list[int]:
        """Layers of ``job_id`` whose outbox has ``READY`` (handed over), ascending."""
        base = self.root / OUTBOX / check_job_id(job_id)
        return sorted(int(d.name[6:]) for d in base.glob("layer_[0-9]*") if (d / READY).is_file()) \
            if base.is_dir() else []

    def ready_layers(self) -> list[tuple[str, int]]:
        """``(job, layer)`` of every outbox layer with ``READY`` (what a printer PC watches), sorted."""
        out = []
        for ready in (self.root / OUTBOX).glob(f"*/layer_[0-9]*/{READY}"):
            try:
                out.append((check_job_id(ready.parent.parent.name), int(ready.parent.name[6:])))
            except ValueError:
                continue
        return sorted(out)


# -- outbox ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Manifest:
    """``manifest.json`` of an outbox layer (units in the names; validated on construction)."""

    job_id: str
    layer: int
    kind: str
    rows: int
    cols: int
    pitch_um: float
    origin_um: tuple[float, float]          # (x, y) of the centre of grid pixel (0, 0) in the printer's frame
    min_pulse_us: float
    max_pulse_us: float
    sha256: str = ""                        # of map.npy ("" for the substrate)
    map_files: tuple[str, ...] = ()
    units: str = "us"
    row_order: str = "row 0 = first printed row; column 0 = first droplet of a row"
    protocol: str = PROTOCOL
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_job_id(self.job_id)
        if self.protocol != PROTOCOL:
            raise ValueError(f"protocol {self.protocol!r} is not {PROTOCOL!r}")
        if self.kind not in (KIND_MAP, KIND_SUBSTRATE):
            raise ValueError(f"kind must be {KIND_MAP!r} or {KIND_SUBSTRATE!r}, got {self.kind!r}")
        if (self.kind == KIND_SUBSTRATE) != (int(self.layer) == 0):
            raise ValueError(f"layer {self.layer} cannot be of kind {self.kind!r} (layer 0 is the substrate)")
        if int(self.rows) < 1 or int(self.cols) < 1:
            raise ValueError(f"grid must be at least 1x1, got {self.rows}x{self.cols}")
        if not (math.isfinite(self.pitch_um) and self.pitch_um > 0):
            raise ValueError(f"pitch_um must be positive, got {self.pitch_um}")
        if len(self.origin_um) != 2 or not all(math.isfinite(v) for v in self.origin_um):
            raise ValueError(f"origin_um must be two finite numbers, got {self.origin_um}")
        if not self.min_pulse_us <= self.max_pulse_us:
            raise ValueError(f"pulse limits [{self.min_pulse_us}, {self.max_pulse_us}] µs are empty")
        if self.kind == KIND_MAP and len(self.sha256) != 64:
            raise ValueError("a map's manifest needs the sha256 of map.npy")
        object.__setattr__(self, "origin_um", tuple(float(v) for v in self.origin_um))
        object.__setattr__(self, "map_files", tuple(self.map_files))

    def to_json(self) -> str:
        data = asdict(self)
        data["origin_um"], data["map_files"] = list(self.origin_um), list(self.map_files)
        return json.dumps(data, indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_json(cls, text: str) -> "Manifest":
        """Parse ``manifest.json`` (``json.loads`` only); ``ValueError`` if it is not a valid manifest."""
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("manifest is not a JSON object")
        try:
            return cls(**{**data, "origin_um": tuple(data.get("origin_um", ())),
                          "map_files": tuple(data.get("map_files", ()))})
        except TypeError as exc:
            raise ValueError(f"manifest fields: {exc}") from None


def map_csv(pulse_us: np.ndarray) -> bytes:
    """The map as plain CSV: one grid row per line, row 0 first, µs with 9 significant digits."""
    buf = io.StringIO()
    np.savetxt(buf, np.asarray(pulse_us, dtype=float), delimiter=",", fmt="%.9g")
    return buf.getvalue().encode()


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array, dtype="<f8"), allow_pickle=False)
    return buf.getvalue()


def send_layer(layout: ExchangeLayout, manifest: Manifest, pulse_us: np.ndarray | None) -> Path:
    """Write the outbox of ``manifest``'s layer: map files, ``manifest.json``, then ``READY`` (each atomic).

    ``pulse_us``: the map (``None`` for the substrate). The manifest's ``sha256`` and ``map_files``
    are filled in here. Returns the layer directory. Never call it for a layer already sent
    (:func:`sent_manifest`): a handed-over map is never rewritten.
    """
    where = layout.outbox(manifest.job_id, manifest.layer)
    files: tuple[str, ...] = ()
    digest = ""
    if pulse_us is not None:
        if manifest.kind != KIND_MAP:
            raise ValueError("the substrate layer has no map")
        arr = np.asarray(pulse_us, dtype=float)
        if arr.shape != (manifest.rows, manifest.cols):
            raise ValueError(f"map is {arr.shape}, the manifest's grid {manifest.rows}x{manifest.cols}")
        data = _npy_bytes(arr)
        digest = hashlib.sha256(data).hexdigest()
        atomic_write_bytes(where / MAP_NPY, data)
        atomic_write_bytes(where / MAP_CSV, map_csv(arr))
        files = (MAP_NPY, MAP_CSV)
    manifest = Manifest(**{**asdict(manifest), "sha256": digest, "map_files": files,
                           "origin_um": manifest.origin_um})
    atomic_write_bytes(where / MANIFEST, manifest.to_json().encode())
    atomic_write_bytes(where / READY, (digest or KIND_SUBSTRATE).encode() + b"\n")
    return where


def sent_manifest(layout: ExchangeLayout, job_id: str, layer: int) -> Manifest | None:
    """The manifest of a layer already handed over (``READY`` present), else ``None``.

    ``ManifestError`` if ``READY`` is there but the manifest is not (a directory someone edited).
    """
    where = layout.outbox(job_id, layer)
    if not (where / READY).is_file():
        return None
    try:
        manifest = Manifest.from_json((where / MANIFEST).read_text())
    except (OSError, ValueError) as exc:
        raise ManifestError(where / MANIFEST, f"unreadable manifest of a sent layer: {exc}") from None
    if manifest.job_id != job_id or manifest.layer != layer:
        raise ManifestError(where / MANIFEST, f"belongs to job {manifest.job_id} layer {manifest.layer}")
    return manifest


def read_sent_map(layout: ExchangeLayout, job_id: str, layer: int) -> tuple[Manifest, np.ndarray | None]:
    """What the printer PC reads: the manifest and the map (``None`` for the substrate), sha256 checked."""
    manifest = sent_manifest(layout, job_id, layer)
    if manifest is None:
        raise ManifestError(layout.outbox(job_id, layer) / READY, "not ready")
    if manifest.kind == KIND_SUBSTRATE:
        return manifest, None
    path = layout.outbox(job_id, layer) / MAP_NPY
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ManifestError(path, f"unreadable: {exc.strerror or exc}") from None
    if hashlib.sha256(data).hexdigest() != manifest.sha256:
        raise ManifestError(path, "sha256 differs from the manifest's")
    arr = np.load(io.BytesIO(data), allow_pickle=False)
    if arr.shape != (manifest.rows, manifest.cols):
        raise ManifestError(path, f"map is {arr.shape}, the manifest says {manifest.rows}x{manifest.cols}")
    return manifest, arr


# -- inbox -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScanMeta:
    """``scan.json`` of an inbox layer: what the AFM operator (or software) states about the scan.

    ``rotation_deg`` and ``shift_um`` are the nominal pose of the print in the scan (eq. G1 of
    :mod:`silc_ros.scan.geometry`: the print turned counter-clockwise as the image is displayed, its
    centre ``(dy, dx)`` µm from the image's centre; the registration refines them); ``flip`` mirrors
    the file's height array first; ``pixel_nm`` gives the pixel size of plain grids (.npy / .csv /
    .txt) that carry none; ``channel`` picks the height channel of a multi-channel file.
    """

    channel: str = ""
    rotation_deg: float = 0.0
    shift_um: tuple[float, float] = (0.0, 0.0)
    flip: str = "none"
    pixel_nm: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.channel, str):
            raise ValueError(f"channel must be a string, got {self.channel!r}")
        if self.flip not in FLIPS:
            raise ValueError(f"flip must be one of {', '.join(FLIPS)}, got {self.flip!r}")
        shift = tuple(float(v) for v in self.shift_um)
        if len(shift) != 2 or not all(math.isfinite(v) for v in shift):
            raise ValueError(f"shift_um must be two finite numbers (dy, dx), got {self.shift_um!r}")
        object.__setattr__(self, "shift_um", shift)
        rotation = float(self.rotation_deg)
        if not math.isfinite(rotation) or abs(rotation) > 180:
            raise ValueError(f"rotation_deg must be within ±180, got {self.rotation_deg!r}")
        object.__setattr__(self, "rotation_deg", rotation)
        if self.pixel_nm is not None and not (math.isfinite(self.pixel_nm) and self.pixel_nm > 0):
            raise ValueError(f"pixel_nm must be positive, got {self.pixel_nm!r}")

    def to_json(self) -> str:
        data = asdict(self)
        data["shift_um"] = list(self.shift_um)
        return json.dumps(data, indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_json(cls, text: str) -> "ScanMeta":
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("scan.json is not a JSON object")
        unknown = set(data) - {"channel", "rotation_deg", "shift_um", "flip", "pixel_nm"}
        if unknown:
            raise ValueError(f"unknown fields {sorted(unknown)}")
        return cls(**{**data, **({"shift_um": tuple(data["shift_um"])} if "shift_um" in data else {})})


@dataclass(frozen=True)
class ArrivedScan:
    """A scan whose ``DONE`` marker is there: its file, its ``scan.json`` and a signature of both.

    ``signature`` changes whenever the scan file, ``scan.json`` or ``DONE`` is rewritten (size and
    modification time in ns), so a file found bad is read again only once it changed.
    """

    path: Path
    meta: ScanMeta
    signature: tuple


def _stat_key(path: Path) -> tuple:
    try:
        st = path.stat()
    except OSError:
        return (str(path.name), -1, -1)
    return (str(path.name), st.st_size, st.st_mtime_ns)


def inbox_signature(layout: ExchangeLayout, job_id: str, layer: int) -> tuple:
    """What identifies the current content of an inbox layer (names, sizes, mtimes of its files)."""
    where = layout.inbox(job_id, layer)
    if not where.is_dir():
        return ()
    return tuple(_stat_key(p) for p in sorted(where.iterdir()) if not p.name.startswith("."))


def find_scan(layout: ExchangeLayout, job_id: str, layer: int) -> ArrivedScan | None:
    """The scan of a layer once its ``DONE`` is there; ``None`` before.

    ``DONE`` may name the scan file (its first line); otherwise the inbox layer must hold exactly one
    file besides ``scan.json`` and ``DONE`` (hidden files, ``*.tmp`` / ``*.part`` / ``*.partial`` and ``*.json``
    sidecars are not candidates). ``ScanFileError`` names the file and the reason when the scan cannot be used.
    """
    where = layout.inbox(job_id, layer)
    done = where / DONE
    if not done.is_file():
        return None
    signature = inbox_signature(layout, job_id, layer)
    try:
        named = done.read_text().strip().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScanFileError(done, f"unreadable DONE marker: {exc}") from None
    if named and named[0].strip():
        name = named[0].strip()
        if "/" in name or name in NOT_SCANS or name.startswith("."):
            raise ScanFileError(done, f"names {name!r}, which cannot be a scan file of this directory")
        path = where / name
        if not path.is_file():
            raise ScanFileError(path, "missing (named by DONE)")
    else:
        candidates = [p for p in sorted(where.iterdir()) if p.is_file() and p.name not in NOT_SCANS
                      and not p.name.startswith(".") and p.suffix.lower() not in NOT_SCAN_SUFFIXES]
        if not candidates:
            raise ScanFileError(where, "DONE but no scan file")
        if len(candidates) > 1:
            raise ScanFileError(where, f"DONE but {len(candidates)} candidate scan files "
                                       f"({', '.join(p.name for p in candidates)}); name one in DONE")
        path = candidates[0]
    meta_path = where / SCAN_META
    meta = ScanMeta()
    if meta_path.is_file():
        try:
            meta = ScanMeta.from_json(meta_path.read_text())
        except (OSError, ValueError, TypeError) as exc:
            raise ScanFileError(meta_path, f"unreadable: {exc}") from None
    if path.stat().st_size == 0:
        raise ScanFileError(path, "empty (0 bytes)")
    return ArrivedScan(path, meta, signature)


def deliver_scan(layout: ExchangeLayout, job_id: str, layer: int, name: str, data: bytes | None,
                 meta: ScanMeta | None) -> Path:
    """What the AFM side writes (the virtual lab, a lab's script): the scan file, ``scan.json``, then ``DONE``.

    ``data`` ``None``: the file ``name`` is already in place (written by the instrument).
    """
    where = layout.inbox(job_id, layer)
    if data is not None:
        atomic_write_bytes(where / name, data)
    if meta is not None:
        atomic_write_bytes(where / SCAN_META, meta.to_json().encode())
    atomic_write_bytes(where / DONE, name.encode() + b"\n")
    return where / name


__all__ = ["DEFAULT_SCAN_TIMEOUT_S", "DONE", "FLIPS", "INBOX", "KIND_MAP", "KIND_SUBSTRATE", "MANIFEST", "MAP_CSV",
           "MAP_NPY", "OUTBOX", "PROTOCOL", "QA", "READY", "SCAN_META", "ArrivedScan", "ExchangeError",
           "ExchangeLayout", "Manifest", "ManifestError", "ScanFileError", "ScanMeta", "deliver_scan", "find_scan",
           "inbox_signature", "layer_name", "map_csv", "read_sent_map", "send_layer", "sent_manifest"]
