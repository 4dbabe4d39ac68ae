"""Benchmark of a real scan's way in: read the AFM file, level, register, resample onto the print grid.

    python benchmarks/bench_afm.py [--repeats 5] [--case small|large|both] [--blas-threads N|default]

Cases (targets of the issue, medians):

* ``small``: a 512 x 512 scan over 120 µm (234 nm per pixel) onto the 100 x 100 grid at 1 µm: <= 1 s;
* ``large``: a 1024 x 1024 scan over 120 µm (117 nm per pixel) onto a 1024 x 1024 grid at 0.1 µm: <= 5 s.

The scan is written as a Gwyddion ``.gwy`` (and a WSxM ``.top``, timed too) with tilt, bow, row
offsets, scars, 0.5 nm noise, a rotation of 1.3 deg and an offset of a few µm. Each step is timed as
``silc_ros.scan.place_scan`` runs it (level on the nominal substrate, register, level on the found
substrate, register again, resample), then ``place_scan`` as a whole; ``read`` is ``read_scan`` of the
file. Both the wall time and the process's CPU time are printed (medians): on a loaded machine the CPU
time of this single-threaded work is what the wall time would be on an idle one. ``--blas-threads``
sets ``OPENBLAS_NUM_THREADS`` (before numpy loads): on a loaded machine the
multi-threaded OpenBLAS spins and the matrix products of the sub-pixel correlation slow down 10x
(docs/afm.md); by default the script runs both settings in child processes and prints both tables.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from timing import median_wall_and_cpu_seconds  # noqa: E402  (numpy is imported by the steps, after OPENBLAS_NUM_THREADS)

CASES = {"small": dict(scan=512, size_um=120.0, grid=100, pitch_um=1.0, target_s=1.0),
         "large": dict(scan=1024, size_um=120.0, grid=1024, pitch_um=0.1, target_s=5.0)}


def _topography(grid: int, pitch_um: float):
    """(truth, expected) nm: a film with a pad and a texture like the printer's substrate (15 nm RMS, 3 cells)."""
    import numpy as np
    from scipy import ndimage
    rng = np.random.default_rng(0)
    texture = ndimage.gaussian_filter(rng.standard_normal((grid, grid)), 3.0, mode="wrap")
    film = 1500.0 + 15.0 * texture / texture.std()
    a, b = int(grid * 0.35), int(grid * 0.65)
    pad = np.zeros((grid, grid))
    pad[a:b, a:b] = 600.0
    film += ndimage.gaussian_filter(pad, grid / 100.0)          # a pad's edge spreads over about a droplet
    expected = np.full((grid, grid), 1500.0)
    expected[a:b, a:b] += 600.0
    return film, expected


def run_case(name: str, repeats: int) -> list[tuple[str, tuple[float, float]]]:
    import numpy as np

    from msg_tools.afm import read_scan, write_scan
    from silc_ros.scan import (
        DEFAULT_STEPS,
        GridGeometry,
        Pose,
        ScanArtefacts,
        footprint_mask,
        level,
        place_scan,
        register,
        resample,
        synthesize_scan,
    )

    case = CASES[name]
    truth, expected = _topography(case["grid"], case["pitch_um"])
    pixel = (case["size_um"] * 1e3 / case["scan"],) * 2
    pose = Pose(1.3, (-2.2, 1.7))
    artefacts = ScanArtefacts(tilt_nm_per_um=(2.0, -3.0), bow_nm=40.0, row_offset_rms_nm=5.0, scars=20,
                              scar_height_nm=60.0, noise_rms_nm=0.5)
    raw = synthesize_scan(truth, case["pitch_um"], (case["scan"],) * 2, pixel, pose, artefacts,
                          np.random.default_rng(1))
    rows: list[tuple[str, tuple[float, float]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        gwy = write_scan(Path(tmp) / "scan.gwy", raw, pixel)
        top = write_scan(Path(tmp) / "scan.top", raw, pixel)
        rows.append(("read .gwy (read_scan)", median_wall_and_cpu_seconds(lambda: read_scan(gwy), repeats)))
        rows.append(("read .top (read_scan)", median_wall_and_cpu_seconds(lambda: read_scan(top), repeats)))
        scan = read_scan(gwy)
    height, pixel = scan.height_nm, scan.pixel_nm
    grid = GridGeometry(case["grid"], case["grid"], case["pitch_um"] * 1e3)
    nominal = Pose()
    rough_steps = list(dict.fromkeys(s for s in DEFAULT_STEPS if s != "remove scars"))
    mask1 = ~footprint_mask(grid, nominal, height.shape, pixel, 5000.0)
    first = level(height, mask1, rough_steps)
    timed = median_wall_and_cpu_seconds
    rows.append(("level 1 (nominal substrate)", timed(lambda: level(height, mask1, rough_steps), repeats)))
    reg1 = register(first.height_nm, pixel, expected, grid, nominal=nominal)
    rows.append(("register 1 (+-2 deg)", median_wall_and_cpu_seconds(
        lambda: register(first.height_nm, pixel, expected, grid, nominal=nominal), repeats)))
    mask2 = ~footprint_mask(grid, reg1.pose, height.shape, pixel, 2000.0)
    final = level(height, mask2)
    rows.append(("level 2 (found substrate, scars)", timed(lambda: level(height, mask2), repeats)))
    reg2 = register(final.height_nm, pixel, expected, grid, nominal=reg1.pose, max_rotation_deg=0.0)
    rows.append(("register 2 (translation)", median_wall_and_cpu_seconds(
        lambda: register(final.height_nm, pixel, expected, grid, nominal=reg1.pose, max_rotation_deg=0.0),
        repeats)))
    rows.append(("resample (grid edge R2, cubic)", median_wall_and_cpu_seconds(
        lambda: resample(final.height_nm, pixel, grid, reg2.pose), repeats)))
    placed = place_scan(height, pixel, expected, case["pitch_um"])
    total = median_wall_and_cpu_seconds(lambda: place_scan(height, pixel, expected, case["pitch_um"]), repeats)
    rows.append(("place_scan (all of the above)", total))
    rows.append(("read .gwy + place_scan", (rows[0][1][0] + total[0], rows[0][1][1] + total[1])))
    error = (placed.grid_nm - truth)[2:-2, 2:-2]
    print(f"# {name}: {case['scan']}x{case['scan']} px over {case['size_um']:g} um -> {case['grid']}x{case['grid']} "
          f"grid at {case['pitch_um']:g} um; pose found {placed.rotation_deg:.4f} deg "
          f"({placed.shift_um[0]:.3f}, {placed.shift_um[1]:.3f}) um (true 1.3 deg (-2.2, 1.7) um); "
          f"RMS vs truth {np.sqrt(np.mean(error ** 2)):.2f} nm; correlation {placed.correlation:.4f}")
    return rows


def child(args) -> int:
    names = list(CASES) if args.case == "both" else [args.case]
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    for name in names:
        rows = run_case(name, args.repeats)
        wall, cpu = rows[-1][1]
        print(f"| step ({name}, OPENBLAS_NUM_THREADS={threads}) | median wall s | median CPU s |")
        print("|---|---|---|")
        for label, (w, c) in rows:
            print(f"| {label} | {w:.3f} | {c:.3f} |")
        target = CASES[name]["target_s"]
        print(f"\n{name}: read + place {wall:.3f} s wall, {cpu:.3f} s CPU (load average {os.getloadavg()[0]:.1f} "
              f"on {os.cpu_count()} CPUs); target <= {target:g} s: wall {'meets' if wall <= target else 'MISSES'}, "
              f"CPU {'meets' if cpu <= target else 'MISSES'}\n", flush=True)
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per step (median; default 5)")
    parser.add_argument("--case", choices=["small", "large", "both"], default="both")
    parser.add_argument("--blas-threads", default=None,
                        help="OPENBLAS_NUM_THREADS for the run (default: run 1 and the library default, both)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(args)
    settings = [args.blas_threads] if args.blas_threads else ["1", "default"]
    for setting in settings:
        env = dict(os.environ)
        env.pop("OPENBLAS_NUM_THREADS", None)
        if setting != "default":
            env["OPENBLAS_NUM_THREADS"] = setting
        cmd = [sys.executable, __file__, "--child", "--repeats", str(args.repeats), "--case", args.case]
        code = subprocess.run(cmd, env=env).returncode
        if code:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())
