"""Benchmark of the Foxglove bridge: what it adds to the cell's layer period.

    python benchmarks/bench_foxglove.py [--runs 3] [--grid 100x100] [--layers 25]

``silc-cell --test 4`` runs, interleaved, in three modes: without the bridge; with
``--foxglove`` but no viewer; with ``--foxglove`` and a WebSocket client (``websockets``,
subprotocol ``foxglove.sdk.v1``) subscribed to every channel, raw and derived, as a Foxglove
viewer with the shipped layout would be. The layer period is the median period between
consecutive scans at the recorder (as ``bench_cell.py`` measures it); the added time is the
difference of the medians to the bridge-off runs of the same invocation (target <= 5 ms per layer
at 100 x 100). On a shared machine that difference is dominated by the other load, so the script
also reports the bridge's own CPU time per layer (user + system of its process from ``/proc``
between the supervisor's progress lines of layer 1 and of the last layer, divided by the layers in
between): what it takes from the cell's two cores whatever the load.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from bench_cell import _env  # noqa: E402

URL = re.compile(r"ws://127\.0\.0\.1:(\d+)")
MODES = ("bridge off", "bridge, no viewer", "bridge + viewer")


async def _view(url: str, counts: dict[str, int]) -> None:
    """Subscribe to every advertised channel and count frames and bytes until the server closes."""
    import websockets

    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        try:
            async for frame in ws:
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message["op"] == "advertise":
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in message["channels"]]}))
                else:
                    counts["frames"] += 1
                    counts["bytes"] += len(frame)
        except websockets.ConnectionClosed:
            pass


def _bridge_cpu_s(root: int) -> float | None:
    """User + system CPU seconds of the bridge process under ``root`` (None if not running)."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            if int(stat[1]) == root and b"foxglove" in Path(f"/proc/{entry}/cmdline").read_bytes():
                return (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            continue
    return None


def cell_run(tmp: Path, index: int, grid: str, layers: int, mode: str) -> dict:
    from msg_tools.bag_reader import deserialize, read_bag
    from silc_ros.ros import interface as ri

    bag = tmp / f"cell{index}"
    cmd = [sys.executable, "-m", "silc_ros.cli.cell", "--test", "4", "--layers", str(layers), "--seed", "0",
           "--grid", grid, "--bag", str(bag), "--force", "--no-report"]
    if mode != MODES[0]:
        cmd += ["--foxglove", "0"]
    counts = {"frames": 0, "bytes": 0}
    begin = time.perf_counter()
    proc = subprocess.Popen(cmd, env=_env(), cwd=REPO, stdout=subprocess.PIPE, text=True)
    viewer = None
    cpu: list[float | None] = []
    marks = (f"layer   1/{layers}", f"layer {layers:3d}/{layers}")
    for line in proc.stdout:
        if mode != MODES[0] and any(mark in line for mark in marks):
            cpu.append(_bridge_cpu_s(proc.pid))
        match = URL.search(line)
        if match and mode == MODES[2] and viewer is None:
            url = f"ws://127.0.0.1:{match.group(1)}"
            viewer = threading.Thread(target=lambda u=url: asyncio.run(_view(u, counts)), daemon=True)
            viewer.start()
    if proc.wait() != 0:
        raise RuntimeError(f"silc-cell failed in mode {mode!r}")
    wall = time.perf_counter() - begin
    if viewer is not None:
        viewer.join(timeout=30)
    times = {}
    for message in read_bag(bag, topics=["/topography_scan"]):
        times.setdefault(ri.msg_to_grid(deserialize(message)).layer, message.log_time_ns)
    periods = np.diff([times[k] for k in sorted(times)]) / 1e6
    bridge_ms = 1e3 * (cpu[-1] - cpu[0]) / (layers - 1) if len(cpu) == 2 and None not in cpu else float("nan")
    return {"mode": mode, "period_ms": float(np.median(periods)), "wall_s": wall, "bridge_cpu_ms": bridge_ms,
            **counts}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs per mode (interleaved)")
    parser.add_argument("--grid", default="100x100")
    parser.add_argument("--layers", type=int, default=25)
    args = parser.parse_args()
    results: dict[str, list[dict]] = {mode: [] for mode in MODES}
    with tempfile.TemporaryDirectory(prefix="bench-foxglove-") as tmp:
        for run in range(args.runs):
            for k, mode in enumerate(MODES):
                results[mode].append(cell_run(Path(tmp), run * len(MODES) + k, args.grid, args.layers, mode))
    off = statistics.median(r["period_ms"] for r in results[MODES[0]])
    print(f"\nFoxglove bridge benchmark ({args.grid}, {args.layers} layers, {args.runs} runs per mode interleaved, "
          f"{os.cpu_count()} cores)")
    print(f"  {'mode':<20} {'layer period':>13} {'added':>9} {'job wall':>9} {'bridge CPU/layer':>17}  viewer received")
    for mode in MODES:
        runs = results[mode]
        period = statistics.median(r["period_ms"] for r in runs)
        wall = statistics.median(r["wall_s"] for r in runs)
        frames = statistics.median(r["frames"] for r in runs)
        megabytes = statistics.median(r["bytes"] for r in runs) / 1e6
        added = "" if mode == MODES[0] else f"{period - off:+.2f} ms"
        seen = f"{frames:.0f} frames, {megabytes:.1f} MB" if mode == MODES[2] else ""
        cpu = "" if mode == MODES[0] else f"{statistics.median(r['bridge_cpu_ms'] for r in runs):.2f} ms"
        print(f"  {mode:<20} {period:>10.2f} ms {added:>9} {wall:>7.2f} s {cpu:>17}  {seen}")
    viewer = statistics.median(r["period_ms"] for r in results[MODES[2]])
    bridge = statistics.median(r["bridge_cpu_ms"] for r in results[MODES[2]])
    print(f"  added per layer with a viewer: {viewer - off:.2f} ms (target <= 5 ms; ratio {(viewer - off) / 5.0:.2f}); "
          f"bridge CPU per layer with a viewer {bridge:.2f} ms (ratio {bridge / 5.0:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
