"""The virtual lab: the printer PC and the AFM on the other side of the exchange directory (no ROS, no clock).

:class:`VirtualLab` does what a lab does with the cell's outbox: for every layer with ``READY``
(in order, per job) it checks the manifest and the map's sha256, prints the map with the
simulated printer (:class:`~silc_ros.model.plant.EjetPrinter`, the configuration and seed a
simulated job would use), and writes what an AFM writes: a height image at AFM resolution
(:func:`render_scan`: a field of view larger than the print, ``pixels x pixels``) with a known
tilt, bow, row-to-row offsets, scars, noise, a rotation (up to ±``rotation_deg``) and an offset,
as a real instrument file (the writer is given: :data:`Writer`), then ``scan.json`` and ``DONE``.

The substrate scan (layer 0) is taken at the nominal placement: nothing is printed yet that a
registration could find, and it defines the frame the print is registered to. Every later scan
is placed at random around the nominal placement ``scan.json`` states.

Durable: the lab's state (layer, topography, print log) is saved after each print and before the
scan is written (``<exchange_dir>/virtual_lab/<job>.npz``), so a killed lab restarted on the same
directory prints no layer twice and writes a scan missing its ``DONE`` again from the saved
topography. What it printed is kept for the tests and figures: ``virtual_lab/<job>/truth_<layer>.npy``
(the true topography on the grid, nm) and ``truth_<layer>.json`` (the true placement and distortions).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import scipy.ndimage as ndi

from ..model.plant import EjetPrinter, PrinterConfig
from .durable_state import atomic_write_bytes, load_state, save_state
from .exchange import DONE, KIND_SUBSTRATE, ExchangeLayout, ScanMeta, deliver_scan, layer_name, read_sent_map
from .exchange_scan import GridGeometry, rotation, scan_in_grid_pixels
from .messages import check_job_id

#: ``writer(path, height_nm, pixel_nm)`` writes a height image (row 0 = first scan line) as an instrument file.
Writer = Callable[[Path, np.ndarray, float], None]
LAB_DIR = "virtual_lab"
#: Scan pixels this far (grid pixels) outside the print are bare substrate (the datum of the heights).
BARE_MARGIN_PX = 2.0


@dataclass(frozen=True)
class AfmModel:
    """What the virtual AFM does to a surface (units in the names; every layer draws its own values).

    The scan field is ``field_scale`` times the print's extent, ``pixels x pixels``.
    """

    pixels: int = 512
    field_scale: float = 1.2
    rotation_deg: float = 2.0           # true rotation uniform in ±rotation_deg (layers >= 1)
    offset_um: float = 3.0              # true offset error uniform in ±offset_um per axis (layers >= 1)
    tilt_nm_per_um: float = 0.5         # plane background, random direction
    bow_nm: float = 20.0                # quadratic bow at the field's corners
    row_offset_nm: float = 2.0          # standard deviation of the scan-line offsets
    scars: int = 3                      # scan-line scars per image
    scar_nm: float = 40.0               # scar height
    noise_nm: float = 0.3               # white measurement noise

    def __post_init__(self) -> None:
        if self.pixels < 16 or not self.field_scale >= 1.0:
            raise ValueError(f"an AFM image needs >= 16 px and a field at least the print's, got {self.pixels} px, "
                             f"scale {self.field_scale}")
        for name in ("rotation_deg", "offset_um", "tilt_nm_per_um", "bow_nm", "row_offset_nm", "scar_nm",
                     "noise_nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if self.scars < 0:
            raise ValueError("scars must be >= 0")


def scan_field(geometry: GridGeometry, model: AfmModel) -> tuple[float, float]:
    """``(pixel_um, field_um)`` of the virtual AFM's images of this grid."""
    extent = max(geometry.rows, geometry.cols) * geometry.pitch_um
    field_um = model.field_scale * extent
    pixel_um = field_um / model.pixels
    return pixel_um, field_um


def _centre_offset(geometry: GridGeometry, pixel_um: float, pixels: int, theta_deg: float,
                   shift_um: np.ndarray) -> tuple[float, float]:
    centre_print = np.array(geometry.origin_um) + geometry.pitch_um * np.array([(geometry.cols - 1) / 2,
                                                                                (geometry.rows - 1) / 2])
    centre_scan = pixel_um * (pixels - 1) / 2 * np.ones(2)
    offset = centre_print + shift_um - rotation(theta_deg) @ centre_scan
    return float(offset[0]), float(offset[1])


def render_scan(topography_nm: np.ndarray, substrate_nm: np.ndarray, geometry: GridGeometry, model: AfmModel,
                rng: np.random.Generator, placed: bool = True) -> tuple[np.ndarray, float, ScanMeta, dict[str, Any]]:
    """An AFM image of the printed surface: ``(height_nm, pixel_nm, scan.json, truth)``.

    The surface is the grid's topography inside the print and the bare substrate (its periodic
    continuation) around it, sampled at the AFM pixels by a cubic spline; then the background
    (tilt, bow), scan-line offsets, scars and noise are added. ``placed``: a random rotation and
    offset around the nominal placement (``False``: at the nominal placement, the substrate scan).
    """
    pixel_um, _field = scan_field(geometry, model)
    nominal = _centre_offset(geometry, pixel_um, model.pixels, 0.0, np.zeros(2))
    theta = float(rng.uniform(-model.rotation_deg, model.rotation_deg)) if placed else 0.0
    shift = rng.uniform(-model.offset_um, model.offset_um, 2) if placed else np.zeros(2)
    offset = _centre_offset(geometry, pixel_um, model.pixels, theta, shift)
    where = scan_in_grid_pixels((model.pixels, model.pixels), pixel_um, theta, offset, geometry)
    pad = int(math.ceil(max(0.0, -where.min(), where[0].max() - geometry.rows, where[1].max() - geometry.cols))) + 4
    world = np.pad(np.asarray(substrate_nm, float), pad, mode="wrap")
    world[pad:pad + geometry.rows, pad:pad + geometry.cols] = topography_nm
    surface = ndi.map_coordinates(world, where + pad, order=3, mode="nearest")
    # the datum: the bare substrate around the print is at height 0 on average, as the model's substrate is
    # on the grid (the AFM sees relative heights; levelling zeroes them on the bare substrate)
    outside = np.ones_like(world)
    outside[pad:pad + geometry.rows, pad:pad + geometry.cols] = 0.0
    bare = (where[0] < -BARE_MARGIN_PX) | (where[0] > geometry.rows - 1 + BARE_MARGIN_PX) \
        | (where[1] < -BARE_MARGIN_PX) | (where[1] > geometry.cols - 1 + BARE_MARGIN_PX)
    if bare.any():
        surface -= float(surface[bare].mean()) * ndi.map_coordinates(outside, where + pad, order=3, mode="nearest")
    i, j = np.mgrid[0:model.pixels, 0:model.pixels].astype(float)
    u, v = (j - (model.pixels - 1) / 2) * pixel_um, (i - (model.pixels - 1) / 2) * pixel_um
    phi = float(rng.uniform(0, 2 * math.pi))
    half = pixel_um * (model.pixels - 1) / 2
    background = model.tilt_nm_per_um * (math.cos(phi) * u + math.sin(phi) * v) \
        + model.bow_nm * (u ** 2 + v ** 2) / (2 * half ** 2) + float(rng.normal(0, 50.0))
    rows = rng.normal(0.0, model.row_offset_nm, model.pixels)
    height = surface + background + rows[:, None] + rng.normal(0.0, model.noise_nm, surface.shape)
    scars = []
    for _ in range(model.scars):
        r = int(rng.integers(0, model.pixels))
        length = int(rng.integers(model.pixels // 20, model.pixels // 4))
        c = int(rng.integers(0, model.pixels - length))
        height[r, c:c + length] += model.scar_nm
        scars.append([r, c, length])
    meta = ScanMeta(channel="", rotation_deg=0.0, offset_um=nominal, flip="none", pixel_nm=pixel_um * 1000.0)
    truth = {"rotation_deg": theta, "offset_um": list(offset), "nominal_offset_um": list(nominal),
             "shift_um": shift.tolist(), "tilt_nm_per_um": model.tilt_nm_per_um, "tilt_direction_rad": phi,
             "bow_nm": model.bow_nm, "row_offsets_nm_std": model.row_offset_nm, "scars": scars,
             "noise_nm": model.noise_nm, "pixel_nm": pixel_um * 1000.0, "pixels": model.pixels}
    return height.astype(np.float32), pixel_um * 1000.0, meta, truth


class VirtualLab:
    """Printer PC + AFM over an exchange directory (see the module docstring).

    Parameters
    ----------
    config : PrinterConfig
        The simulated printer (the seed of the simulated job it is compared with).
    layout : ExchangeLayout
        The exchange directory.
    writer, extension : Writer, str
        The instrument file writer and its file extension (``"gwy"``, ``"npy"``, ...).
    model : AfmModel
        The virtual AFM.
    pid : int
        Written to the print log.
    half_written : set of int
        Fault injection: these layers' scans are written half, with ``DONE``; :meth:`complete` writes them whole.
    """

    def __init__(self, config: PrinterConfig, layout: ExchangeLayout, writer: Writer, extension: str,
                 model: AfmModel = AfmModel(), pid: int = 0, half_written: set[int] | frozenset = frozenset()) -> None:
        self.config, self.layout, self.writer, self.extension = config, layout, writer, extension.lstrip(".")
        self.model, self.pid = model, int(pid)
        self.geometry = GridGeometry(config.rows, config.cols, config.pitch_um)
        self.printers: dict[str, EjetPrinter] = {}
        self.logs: dict[str, list[tuple[int, int, int]]] = {}
        self.scanned: dict[str, int] = {}
        self.half_written = frozenset(half_written)
        self.incomplete: dict[tuple[str, int], tuple[str, bytes]] = {}   # half-written scans: (name, whole file)

    def state_path(self, job_id: str) -> Path:
        return self.layout.root / LAB_DIR / f"{check_job_id(job_id)}.npz"

    def truth_path(self, job_id: str, layer: int, suffix: str = "npy") -> Path:
        return self.layout.root / LAB_DIR / check_job_id(job_id) / f"truth_{layer_name(layer)}.{suffix}"

    def _printer(self, job_id: str) -> EjetPrinter:
        if job_id not in self.printers:
            printer = EjetPrinter(self.config)
            state = load_state(self.state_path(job_id))
            self.logs[job_id] = []
            self.scanned[job_id] = -1
            if state is not None:
                printer.restore(int(state["layer"]), state["topography_nm"])
                self.logs[job_id] = [tuple(int(v) for v in row) for row in state["print_log"].reshape(-1, 3)]
                self.scanned[job_id] = int(state["scanned"])
            self.printers[job_id] = printer
        return self.printers[job_id]

    def _save(self, job_id: str) -> None:
        p = self.printers[job_id]
        save_state(self.state_path(job_id), layer=p.layer, topography_nm=p.topography_nm,
                   print_log=np.asarray(self.logs[job_id], np.int64).reshape(-1, 3), scanned=self.scanned[job_id])

    def step(self, wall_ns: int = 0) -> list[str]:
        """Print and scan every outbox layer that is ready and not yet scanned, in order; returns what it did.

        A layer with ``DONE`` that the lab's state does not record as scanned (killed between the two)
        is scanned again from the saved topography (the same file, bit for bit).
        """
        done = []
        for job_id, layer in self.layout.ready_layers():
            printer = self._printer(job_id)
            if layer != self.scanned[job_id] + 1 or (job_id, layer) in self.incomplete:
                continue                       # scanned already, or an earlier layer comes first
            manifest, pulse = read_sent_map(self.layout, job_id, layer)
            if manifest.kind != KIND_SUBSTRATE and layer == printer.layer + 1:
                printer.print_layer(pulse)     # raises ValueError on a bad map: nothing printed
                self.logs[job_id].append((layer, self.pid, int(wall_ns)))
                self._save(job_id)
                done.append(f"printed job {job_id} layer {layer}")
            elif layer != printer.layer:
                raise ValueError(f"job {job_id} layer {layer} is ready but the lab printed {printer.layer} layers")
            half = layer in self.half_written
            self._scan(job_id, layer, printer, half)
            if half:
                done.append(f"wrote half of the scan of job {job_id} layer {layer}, with DONE")
                continue
            self.scanned[job_id] = layer
            self._save(job_id)
            done.append(f"scanned job {job_id} layer {layer}")
        return done

    def complete(self, job_id: str, layer: int) -> None:
        """Write the whole of a half-written scan (the fault of ``half_written``) and ``DONE`` again."""
        name, data = self.incomplete.pop((job_id, layer))
        path = self.layout.inbox(job_id, layer) / name
        with open(path, "wb") as f:
            f.write(data)
        (self.layout.inbox(job_id, layer) / DONE).write_text(name + "\n")
        self.scanned[job_id] = layer
        self._save(job_id)

    def _scan(self, job_id: str, layer: int, printer: EjetPrinter, half: bool = False) -> None:
        rng = np.random.default_rng([self.config.seed, layer, 9001, int(self.config.build)])
        height, pixel_nm, meta, truth = render_scan(printer.topography_nm, printer.substrate_nm, self.geometry,
                                                    self.model, rng, placed=layer > 0)
        truth_npy = self.truth_path(job_id, layer)
        truth_npy.parent.mkdir(parents=True, exist_ok=True)
        np.save(truth_npy, printer.topography_nm)
        atomic_write_bytes(self.truth_path(job_id, layer, "json"), json.dumps(
            {"job": job_id, "layer": layer, "model": asdict(self.model), **truth}, indent=2).encode())
        name = f"{layer_name(layer)}.{self.extension}"
        where = self.layout.inbox(job_id, layer)
        where.mkdir(parents=True, exist_ok=True)
        for stale in (where / DONE, where / name):
            stale.unlink(missing_ok=True)
        if half:
            whole = where / f".whole.{name}"           # hidden, the format's suffix kept
            self.writer(whole, height, pixel_nm)
            data = whole.read_bytes()
            whole.unlink()
            with open(where / name, "wb") as f:
                f.write(data[:len(data) // 2])
            self.incomplete[(job_id, layer)] = (name, data)
        else:
            self.writer(where / name, height, pixel_nm)      # as an instrument writes it (not atomic)
        deliver_scan(self.layout, job_id, layer, name, None, meta)

    def print_log(self, job_id: str) -> list[tuple[int, int, int]]:
        self._printer(job_id)
        return list(self.logs[job_id])


__all__ = ["LAB_DIR", "AfmModel", "VirtualLab", "Writer", "scan_field", "render_scan"]
