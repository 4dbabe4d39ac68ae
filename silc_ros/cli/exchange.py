"""``silc-cell`` options of a real cell: the printer on the file exchange, and the virtual lab behind it.

``--backend exchange --exchange-dir DIR`` gives the printer node ``backend:=exchange`` and
``exchange_dir:=DIR`` (QA pictures in ``<bag>/cell/qa``); ``--virtual-lab`` also starts
``silc-virtual-lab`` on ``DIR`` with the job's printer (grid, seed, printer parameters), so a
whole real-cell job runs on one machine (docs/hardware.md).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..cell.jobdir import JobDir
from ..errors import InputError
from .options import printer_options

#: Options of the job kept by ``--resume`` (the exchange directory is part of the job's durable state).
EXCHANGE_OPTIONS = ("backend", "exchange_dir", "virtual_lab")


def add_exchange_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("a real printer and AFM (docs/hardware.md)")
    g.add_argument("--backend", choices=("sim", "exchange"), default="sim",
                   help="sim: the emulated printer (default); exchange: a real printer and AFM through "
                        "--exchange-dir (maps out, AFM files in); kept by --resume")
    g.add_argument("--exchange-dir", metavar="DIR",
                   help="the directory shared with the printer PC and the AFM (usually a network share); part of "
                        "the job's durable state: --resume continues from what it holds")
    g.add_argument("--virtual-lab", action="store_true",
                   help="with --backend exchange: also run silc-virtual-lab on DIR (a simulated printer PC + AFM "
                        "writing real AFM files), to try the real cell on one machine")


def validate_exchange(args: argparse.Namespace) -> None:
    """One clear line for a bad combination (:class:`~silc_ros.errors.InputError`)."""
    backend = getattr(args, "backend", None) or "sim"
    if backend == "exchange" and not args.exchange_dir:
        raise InputError("--backend exchange needs --exchange-dir DIR (the directory shared with the printer PC "
                         "and the AFM)")
    if backend == "sim" and (args.exchange_dir or args.virtual_lab):
        raise InputError("--exchange-dir and --virtual-lab need --backend exchange")
    if getattr(args, "builds", None) and backend == "exchange":
        raise InputError("a print campaign (--builds) runs on the simulated printer only")


def exchange_printer_params(args: argparse.Namespace, job_dir: JobDir) -> list[str]:
    """The printer node's ``-p`` arguments of the backend (none for the simulated printer)."""
    if (getattr(args, "backend", None) or "sim") == "sim":
        return []
    return ["-p", "backend:=exchange", "-p", f"exchange_dir:={Path(args.exchange_dir).resolve()}",
            "-p", f"qa_dir:={job_dir.qa_dir.resolve()}"]


def virtual_lab_command(args: argparse.Namespace) -> list[str]:
    """``silc-virtual-lab`` on the job's exchange directory with the job's printer."""
    cmd = [sys.executable, "-m", "silc_ros.cli.virtual_lab", "--exchange-dir", str(Path(args.exchange_dir).resolve()),
           "--seed", str(args.seed), "--grid", f"{args.grid[0]}x{args.grid[1]}"]
    params = list(args.printer_param) + [f"{name}:={value}" for name, value in printer_options(args).items()] \
        + (["run_to_run:=true"] if args.run_to_run else [])
    for item in params:
        cmd += ["--printer-param", item]
    return cmd


__all__ = ["EXCHANGE_OPTIONS", "add_exchange_options", "exchange_printer_params", "validate_exchange",
           "virtual_lab_command"]
