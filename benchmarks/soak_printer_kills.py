"""Soak: SIGKILL the printer again and again at random layers of real cell jobs; count what the bags lack.

    python benchmarks/soak_printer_kills.py                   # 10 jobs x 5 kills = 50 printer kills
    python benchmarks/soak_printer_kills.py --jobs 2 --kills 3 --seed 7

Every job runs ``silc-cell`` (24x24, paced) as a subprocess; the script SIGKILLs ``printer_node`` once the
supervisor reports each of ``--kills`` distinct random layers (seeded: ``--seed``, printed), each time
after the restarted printer is up. After each job it reads the bag back with the independent ``rosbags``
reader and counts the messages missing from it (for every layer: scan and image, map, printer
diagnostic), checks the print log (every layer printed exactly once) and that maps and scans equal
``simulate`` bit for bit. It prints one row per job and a summary; the exit code is 1 if any job failed,
any message is missing or any layer was printed twice.
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

from fault_helpers import CellRun, assert_job_equals_simulation, bag_missing, cell_args, print_log  # noqa: E402
from msg_tools.dds import apply_loopback_profile  # noqa: E402


def run_job(env: dict, bag: Path, layers: int, seed: int, kill_layers: list[int]) -> dict:
    kills: list[int] = []
    pending = list(kill_layers)
    state = {"printer_pid": 0}

    def on_line(run: CellRun, line: str) -> None:
        if not pending or not run.layers_seen or run.pids.get("printer") == state["printer_pid"]:
            return                                   # wait for the restarted printer before the next kill
        if run.layers_seen[-1] >= pending[0]:
            pending.pop(0)
            state["printer_pid"] = run.pids["printer"]
            try:
                os.kill(run.pids["printer"], signal.SIGKILL)
                kills.append(run.layers_seen[-1])
            except ProcessLookupError:
                pass

    started = time.monotonic()
    run = CellRun(env, *cell_args(bag, layers, seed, "--pace", "0.2", "--max-restarts", str(len(kill_layers) + 1)),
                  on_line=on_line)
    code = run.wait(timeout=600)
    row = {"code": code, "kills": kills, "wall_s": time.monotonic() - started, "missing": [], "equal": False,
           "printed_twice": 0}
    if code == 0:
        row["missing"] = bag_missing(bag, layers)
        log = print_log(bag)[:, 0].tolist()
        row["printed_twice"] = len(log) - len(set(log))
        try:
            assert_job_equals_simulation(bag, layers, seed)
            row["equal"] = True
        except AssertionError as exc:
            row["error"] = str(exc).splitlines()[0]
    else:
        row["error"] = (run.stderr.strip().splitlines() or ["?"])[-1]
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--jobs", type=int, default=10, help="jobs (default 10)")
    p.add_argument("--kills", type=int, default=5, help="printer kills per job, at distinct random layers (default 5)")
    p.add_argument("--layers", type=int, default=20, help="layers per job (default 20)")
    p.add_argument("--seed", type=int, default=2026, help="seed of the kill layers and printer seeds (default 2026)")
    args = p.parse_args(argv)
    if args.kills >= args.layers - 1:
        p.error("--kills must be smaller than --layers - 1")
    rng = random.Random(args.seed)
    env = dict(os.environ)
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    apply_loopback_profile(env)
    env.setdefault("ROS_DOMAIN_ID", str(150 + rng.randrange(40)))
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    print(f"soak: {args.jobs} jobs x {args.kills} printer kills, {args.layers} layers, seed {args.seed}, "
          f"ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']}")
    total_kills = total_missing = failed = twice = 0
    with tempfile.TemporaryDirectory(prefix="soak-kills-") as tmp:
        for job in range(args.jobs):
            seed = rng.randrange(100)
            kill_layers = sorted(rng.sample(range(1, args.layers - 1), args.kills))
            row = run_job(dict(env, ROS_LOG_DIR=f"{tmp}/log{job}"), Path(tmp) / f"job{job}", args.layers, seed,
                          kill_layers)
            total_kills += len(row["kills"])
            total_missing += len(row["missing"])
            twice += row["printed_twice"]
            failed += row["code"] != 0 or not row["equal"]
            print(f"job {job:2d}: printer seed {seed:2d}, kills after layers {row['kills']} (planned {kill_layers}); "
                  f"exit {row['code']}, {row['wall_s']:.1f} s, missing {len(row['missing'])} {row['missing'][:4]}, "
                  f"printed twice {row['printed_twice']}, equal to simulate {row['equal']}"
                  + (f"; {row['error']}" if row.get("error") else ""), flush=True)
    print(f"summary: {args.jobs} jobs, {total_kills} printer kills, {failed} jobs failed or differed, "
          f"{total_missing} messages missing from the bags, {twice} layers printed twice")
    return 1 if failed or total_missing or twice else 0


if __name__ == "__main__":
    sys.exit(main())
