"""Benchmark of the pictures: the job report at 100 x 100 and ``msg-tools export --to png``.

    python benchmarks/bench_report.py [--grid 100x100] [--layers 25] [--repeats 5]

1. ``write_report`` with the part's pictures (Fig. 4 panels, three heightmaps, error map,
   cross-section, 3-D view) from a simulated job's scans: median in process (matplotlib already
   imported) and once in a fresh process, imports included (what ``silc-cell`` pays at the end of a
   job). Target: <= 2 s at 100 x 100.
2. The Fig. 4 panels alone (the report before the pictures), for comparison.
3. ``msg-tools export --to png`` of every scan of a recorded 25-layer job (one PNG per layer).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from timing import median_seconds  # noqa: E402

FRESH = """
import sys, time
begin = time.perf_counter()
import numpy as np
from silc_ros.report import write_report
from silc_ros.model.metrics import LayerMetrics
data = np.load(sys.argv[1])
scans = {int(k[1:]): data[k] for k in data.files if k.startswith("s")}
metrics = [LayerMetrics(*row) for row in data["metrics"]]
write_report(metrics, sys.argv[2], "bench", scans_nm=scans, desired_nm=data["desired"])
print(time.perf_counter() - begin)
"""


def simulated_job(rows: int, cols: int, layers: int):
    from silc_ros.laws.presets import preset
    from silc_ros.loop.simulator import simulate
    from silc_ros.model.plant import PrinterConfig
    result = simulate(preset(4), PrinterConfig(rows=rows, cols=cols), layers, keep_maps=True)
    scans = {0: result.initial_scan_nm, **{m.layer: s for m, s in zip(result.metrics, result.scans_nm)}}
    return result.metrics, scans


def recorded_bag(tmp: Path, scans: dict) -> Path:
    from rclpy.serialization import serialize_message

    from msg_tools.arrays import numpy_to_float32_multiarray
    from msg_tools.bag_writer import BagWriter
    bag = tmp / "bag"
    with BagWriter(bag) as writer:
        writer.add_topic("/topography_scan", "std_msgs/msg/Float32MultiArray")
        for layer, scan in scans.items():
            msg = numpy_to_float32_multiarray(scan[None], [f"job=bench;layer={layer}", "rows", "cols"])
            writer.write("/topography_scan", serialize_message(msg), 1_000 + layer)
    return bag


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", default="100x100")
    parser.add_argument("--layers", type=int, default=25)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rows, cols = (int(v) for v in args.grid.split("x"))
    import numpy as np

    from silc_ros.report import write_report
    from silc_ros.report.plots import plot_fig4
    metrics, scans = simulated_job(rows, cols, args.layers)
    desired = np.full((rows, cols), 150.0 * args.layers)
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        out = Path(tmp)
        write_report(metrics, out / "warm.png", scans_nm=scans, desired_nm=desired)     # matplotlib imported
        report = median_seconds(lambda: write_report(metrics, out / "r.png", "bench", scans_nm=scans,
                                                     desired_nm=desired), args.repeats)
        fig4 = median_seconds(lambda: plot_fig4({"bench": metrics}, out / "f.png"), args.repeats)
        np.savez(out / "job.npz", desired=desired, metrics=np.array([[getattr(m, f) for f in (
            "layer", "layer_error", "total_error", "roughness_nm", "model_uncertainty", "update_ms")]
            for m in metrics]), **{f"s{k}": v for k, v in scans.items()})
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", ""))
                                                            if p))
        begin = time.perf_counter()
        inside = float(subprocess.run([sys.executable, "-c", FRESH, str(out / "job.npz"), str(out / "fresh.png")],
                                      env=env, check=True, capture_output=True, text=True).stdout)
        fresh = time.perf_counter() - begin
        bag = recorded_bag(out, scans)
        begin = time.perf_counter()
        subprocess.run([sys.executable, "-m", "msg_tools.cli", "export", str(bag), "--topic", "/topography_scan",
                        "--to", "png", "--unit", "nm", "-o", str(out / "png")], env=env, check=True,
                       capture_output=True)
        export = time.perf_counter() - begin
        pngs = len(list((out / "png").glob("*.png")))
    rows_out = [
        ("report with pictures, in process (median)", f"{report:.2f} s", "target <= 2 s"),
        ("report with pictures, fresh process", f"{inside:.2f} s",
         f"imports included; {fresh:.2f} s with interpreter start"),
        ("Fig. 4 panels only, in process (median)", f"{fig4:.2f} s", "the report before the pictures"),
        ("export --to png, one PNG per scan", f"{export:.2f} s",
         f"{pngs} PNGs, {export / pngs * 1e3:.0f} ms each, process start included"),
    ]
    print(f"\nsilc_ros report benchmark ({args.grid}, {args.layers} layers, {os.cpu_count()} cores)")
    width = max(len(r[0]) for r in rows_out)
    for name, value, note in rows_out:
        print(f"  {name:<{width}}  {value:>8}  {note}")
    print(f"  ratio report / target: {report / 2.0:.2f} (in process), {inside / 2.0:.2f} (fresh process)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
