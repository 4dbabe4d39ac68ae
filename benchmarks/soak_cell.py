"""Soak: many consecutive ``silc-cell`` jobs in one go; no hang, no leaked process, flat fds and memory.

    python benchmarks/soak_cell.py                 # 50 jobs, 25 layers, 24x24
    python benchmarks/soak_cell.py --jobs 10 --grid 48x48

Every job runs ``silc-cell`` as a subprocess with a per-job timeout. After each
job the script looks for leftover processes of the cell (any process whose
command line runs silc_ros / printer_node / controller_node / supervisor_node /
msg_tools, apart from this script), and measures its own open file descriptors
and RSS (the driver must not grow from job to job). It prints one row per job and
a summary; the exit code is 1 if a job failed, hung or leaked a process, or the
driver's fds grew.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PATTERN = re.compile(r"silc_ros|printer_node|controller_node|supervisor_node|msg_tools")


def cell_processes(exclude: set[int]) -> list[tuple[int, str]]:
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) in exclude:
            continue
        try:
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if PATTERN.search(cmd):
            out.append((int(entry), cmd.strip()))
    return out


def open_fds() -> int:
    return len(os.listdir(f"/proc/{os.getpid()}/fd"))


def rss_mb() -> float:
    for line in Path(f"/proc/{os.getpid()}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--jobs", type=int, default=50, help="consecutive jobs (default 50)")
    p.add_argument("--layers", type=int, default=25, help="layers per job (default 25)")
    p.add_argument("--grid", default="24x24", help="grid (default 24x24)")
    p.add_argument("--timeout", type=float, default=120.0, help="per-job timeout, s (default 120)")
    p.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0) or 93,
                   help="ROS_DOMAIN_ID of the jobs (default $ROS_DOMAIN_ID or 93)")
    args = p.parse_args(argv)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), PYTHONUNBUFFERED="1",
                PYTHONPATH=os.pathsep.join(x for x in (str(REPO), os.environ.get("PYTHONPATH", "")) if x))
    work = Path(tempfile.mkdtemp(prefix="silc-soak-"))
    env["ROS_LOG_DIR"] = str(work / "ros_log")
    me = {os.getpid()}
    before = cell_processes(me)
    if before:
        print(f"warning: cell processes already running before the soak: {before}", file=sys.stderr)
    rows = []
    print(f"soak: {args.jobs} jobs x {args.layers} layers, grid {args.grid}, domain {args.domain}, "
          f"{os.cpu_count()} cores", flush=True)
    print(f"{'job':>4} {'wall s':>7} {'exit':>5} {'leaked':>6} {'fds':>4} {'RSS MB':>7}", flush=True)
    try:
        for job in range(1, args.jobs + 1):
            bag = work / f"job{job}"
            cmd = [sys.executable, "-m", "silc_ros.cli.cell", "--test", "4", "--layers", str(args.layers), "--seed",
                   str(job), "--grid", args.grid, "--bag", str(bag), "--no-report"]
            start = time.monotonic()
            proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    text=True, start_new_session=True)
            try:
                _out, err = proc.communicate(timeout=args.timeout)
                code = proc.returncode
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    _out, err = proc.communicate(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    _out, err = proc.communicate()
                code = "hang"
            wall = time.monotonic() - start
            time.sleep(0.2)
            leaked = cell_processes(me)
            for pid, _cmd in leaked:          # report, then clean up so the next job starts clean
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            shutil.rmtree(bag, ignore_errors=True)
            row = (job, wall, code, len(leaked), open_fds(), rss_mb())
            rows.append(row)
            print(f"{row[0]:>4} {row[1]:>7.2f} {str(row[2]):>5} {row[3]:>6} {row[4]:>4} {row[5]:>7.1f}", flush=True)
            if code != 0:
                print(f"  job {job} stderr tail: {err[-800:]}", flush=True)
            if leaked:
                print(f"  leaked: {leaked}", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    walls = [r[1] for r in rows]
    failed = [r[0] for r in rows if r[2] != 0]
    leaks = sum(r[3] for r in rows)
    fds = [r[4] for r in rows]
    rss = [r[5] for r in rows]
    print(f"\nsummary: {len(rows)} jobs, {len(rows) - len(failed)} ok, failed/hung {failed or 'none'}, "
          f"leaked processes {leaks}; wall s min {min(walls):.2f} median {sorted(walls)[len(walls) // 2]:.2f} "
          f"max {max(walls):.2f}; driver fds first {fds[0]} last {fds[-1]} max {max(fds)}; "
          f"driver RSS MB first {rss[0]:.1f} last {rss[-1]:.1f} max {max(rss):.1f}")
    return 1 if failed or leaks or fds[-1] > fds[0] else 0


if __name__ == "__main__":
    sys.exit(main())
