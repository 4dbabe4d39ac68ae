"""The virtual lab: the printer PC and the AFM on the other side of the exchange directory (no ROS, no clock).

:class:`VirtualLab` does what a lab does with the cell's outbox: for every layer with ``READY``
(in order, per job) it checks the manifest and the map's sha256, prints the map with the
simulated printer (:class:`~silc_ros.model.plant.EjetPrinter`, the configuration and the seed that a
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
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import scipy.ndimage as ndi

from ..model.plant import EjetPrinter, PrinterConfig
from ..scan import GridGeometry, Pose, ScanArtefacts, footprint_mask, synthesize_scan
from ..scan.geometry import IDENTITY
from .durable_state import atomic_write_bytes, load_state, save_state
from .exchange import DONE, KIND_SUBSTRATE, ExchangeLayout, ScanMeta, deliver_scan, layer_name, read_sent_map
from .messages import check_job_id

#: ``writer(path, height_nm, pixel_nm)`` writes a height image (row 0 = first scan line) as an instrument file.
Writer = Callable[[Path, np.ndarray, float], None]
LAB_DIR = "virtual_lab"
#: The cell levels on the bare substrate this far outside the print (µm; ``place_scan``'s ``margin_um``).
BARE_MARGIN_UM = 2.0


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
    bare_rms_nm: float = 1.0            # roughness of the bare substrate around the print (a polished wafer)

    def __post_init__(self) -> None:
        if self.pixels < 16 or not self.field_scale >= 1.0:
            raise ValueError(f"an AFM image needs >= 16 px and a field at least the print's, got {self.pixels} px, "
                             f"scale {self.field_scale}")
        for name in ("rotation_deg", "offset_um", "tilt_nm_per_um", "bow_nm", "row_offset_nm", "scar_nm",
                     "noise_nm", "bare_rms_nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if self.scars < 0:
            raise ValueError("scars must be >= 0")


def scan_field(geometry: GridGeometry, model: AfmModel) -> float:
    """The virtual AFM's pixel size (nm) for this grid: ``field_scale`` times the print's extent over ``pixels``."""
    return model.field_scale * max(geometry.rows, geometry.cols) * geometry.pitch_nm / model.pixels


def render_scan(topography_nm: np.ndarray, config: PrinterConfig, model: AfmModel, rng: np.random.Generator,
                placed: bool = True, substrate_seed: int = 0) -> tuple[np.ndarray, float, ScanMeta, dict[str, Any]]:
    """An AFM image of the printed surface: ``(height_nm, pixel_nm, scan.json, truth)``.

    :func:`~silc_ros.scan.synthesize_scan` of the topography at a random pose around the nominal one
    (``placed``; ``False``: at the nominal pose, the substrate scan), with this layer's artefacts; the
    bare substrate around the print is a rough field of ``bare_rms_nm`` (the correlation length of the
    printer's substrate), shifted so that its mean where the cell levels is 0 nm: the datum of the
    AFM's heights is the one of the printer model (whose substrate has mean 0 on the grid). The
    model's 15 nm substrate roughness is the print's own ground; around it the bare substrate is
    taken as polished (the levelling is fitted there: a 15 nm rough ring would leave a background of
    several nm on the print).
    """
    geometry = GridGeometry(config.rows, config.cols, config.pitch_um * 1e3)
    pixel_nm = scan_field(geometry, model)
    pixel = (pixel_nm, pixel_nm)
    shape = (model.pixels, model.pixels)
    pose = Pose(float(rng.uniform(-model.rotation_deg, model.rotation_deg)),
                tuple(rng.uniform(-model.offset_um, model.offset_um, 2))) if placed else IDENTITY
    phi = float(rng.uniform(0, 2 * math.pi))
    tilt = (model.tilt_nm_per_um * math.sin(phi), model.tilt_nm_per_um * math.cos(phi))
    artefacts = ScanArtefacts(tilt_nm_per_um=tilt,
                              bow_nm=model.bow_nm, row_offset_rms_nm=model.row_offset_nm, scars=model.scars,
                              scar_length_px=max(2, model.pixels // 10), scar_height_nm=model.scar_nm,
                              noise_rms_nm=model.noise_nm, substrate_rms_nm=model.bare_rms_nm,
                              substrate_correlation_um=config.substrate_correlation_px * config.pitch_um)
    # the bare substrate is the sample's: the same field (in the scan's frame) in every scan of a job
    # (``substrate_seed``); the other artefacts are drawn afresh for every scan
    instrument = replace(artefacts, substrate_rms_nm=0.0)
    height = synthesize_scan(topography_nm, config.pitch_um, shape, pixel, pose, instrument, rng)
    bare_only = ScanArtefacts(substrate_rms_nm=artefacts.substrate_rms_nm,
                              substrate_correlation_um=artefacts.substrate_correlation_um)
    substrate = synthesize_scan(np.zeros(geometry.shape), config.pitch_um, shape, pixel, pose, bare_only,
                                np.random.default_rng(substrate_seed))
    outside = ~footprint_mask(geometry, pose, shape, pixel, 0.0)
    # the datum: the bare substrate's mean where the cell levels is 0 nm
    levelled_on = ~footprint_mask(geometry, pose, shape, pixel, BARE_MARGIN_UM * 1e3)
    datum = float(substrate[levelled_on].mean()) if levelled_on.any() else 0.0
    height = height + (substrate - datum) * outside
    meta = ScanMeta(channel="", rotation_deg=0.0, shift_um=(0.0, 0.0), flip="none")
    truth = {"rotation_deg": pose.rotation_deg, "shift_um": list(pose.shift_um), "pixel_nm": pixel_nm,
             "pixels": model.pixels, "artefacts": asdict(artefacts), "datum_removed_nm": datum}
    return height.astype(np.float32), pixel_nm, meta, truth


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
        height, pixel_nm, meta, truth = render_scan(printer.topography_nm, self.config, self.model, rng,
                                                    placed=layer > 0, substrate_seed=self.config.seed)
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


def truth(layout: ExchangeLayout, job_id: str, layer: int) -> np.ndarray:
    """The true topography (nm) the virtual lab printed up to ``layer`` (0: the substrate)."""
    return np.load(layout.root / LAB_DIR / check_job_id(job_id) / f"truth_{layer_name(layer)}.npy")


def truth_figures(layout: ExchangeLayout, job_id: str, reference: Any, layers: int) -> list[Any]:
    """The job's figures (:func:`~silc_ros.model.metrics.compute_layer_metrics`) on the lab's true topography."""
    from ..model.metrics import compute_layer_metrics
    return [compute_layer_metrics(reference, n, truth(layout, job_id, n - 1), truth(layout, job_id, n))
            for n in range(1, layers + 1)]


def inner_film(reference: Any, layer: int, margin_px: int) -> np.ndarray:
    """The film of ``reference`` at ``layer`` without ``margin_px`` pixels at its edges and the grid's."""
    film = np.asarray(reference.film_mask, dtype=bool)
    if margin_px > 0:
        film = ndi.binary_erosion(film, iterations=margin_px, border_value=0)
    return film


def scan_errors_nm(layout: ExchangeLayout, job_id: str, scans: dict[int, np.ndarray], reference: Any,
                   margin_px: int) -> dict[int, float]:
    """RMS (nm) of registered scan minus true topography inside the film (edges excluded by ``margin_px``)."""
    out = {}
    for n, scan in sorted(scans.items()):
        inside = inner_film(reference, n, margin_px)
        out[n] = float(np.sqrt(np.mean((np.asarray(scan, float) - truth(layout, job_id, n))[inside] ** 2)))
    return out


__all__ = ["LAB_DIR", "AfmModel", "VirtualLab", "Writer", "inner_film", "render_scan", "scan_errors_nm", "scan_field",
           "truth", "truth_figures"]
