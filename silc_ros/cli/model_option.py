"""``--model FILE``: design (and certify) from an identified model file instead of the defaults.

One function per front end (``silc-sim``, ``silc-rmc``, ``silc-cell``) adds the option; the file is
written by ``silc-ident`` (docs/identification.md).
"""
from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_model_argument", "read_model", "add_calibration_job_arguments", "run_calibration_job",
           "add_cell_arguments", "cell_controller_params"]

MODEL_HELP = ("identified model file (silc-ident --output): design every law on its kernel and calibration "
              "(silc-rmc: the robust-convergence analysis on its interval bounds); default: the nominal defaults")


def add_model_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--model FILE`` to a front end's parser."""
    parser.add_argument("--model", type=Path, metavar="FILE", help=MODEL_HELP)


def read_model(path: Path | None):
    """The :class:`~silc_ros.ident.IdentifiedModel` of ``--model`` (``None`` without it); errors are one sentence
    (:class:`~silc_ros.ident.IdentificationError`, a ``ValueError``)."""
    if path is None:
        return None
    from ..ident import load_model
    return load_model(path)


def add_calibration_job_arguments(parser: argparse.ArgumentParser) -> None:
    """``--calibration-job PLAN.npz --calibration-out RECORD.npz`` (``silc-sim``): print a plan on the emulator."""
    group = parser.add_argument_group("calibration job (silc-ident --plan, docs/identification.md)")
    group.add_argument("--calibration-job", type=Path, metavar="PLAN.npz",
                       help="print this calibration plan's maps instead of running a law (the printer options "
                            "and --seed apply) and write the maps and scans to --calibration-out")
    group.add_argument("--calibration-out", type=Path, metavar="RECORD.npz",
                       help="the calibration record to write (pulse_width_us, scans_nm), input of silc-ident")


def run_calibration_job(args: argparse.Namespace, config) -> int:
    """Print ``args.calibration_job`` on a printer of ``config``; write the record; one line."""
    import numpy as np

    from ..ident import load_plan
    from ..loop.calibration_job import print_plan
    if args.calibration_out is None:
        raise ValueError("--calibration-job needs --calibration-out RECORD.npz")
    plan = load_plan(args.calibration_job)
    if plan.shape != config.shape:
        raise ValueError(f"the plan is for {plan.shape[0]}x{plan.shape[1]}, the printer grid is "
                         f"{config.shape[0]}x{config.shape[1]} (give --grid)")
    scans = print_plan(config, plan.pulse_width_us)
    out = args.calibration_out if args.calibration_out.suffix == ".npz" else args.calibration_out.with_suffix(".npz")
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, pulse_width_us=plan.pulse_width_us, scans_nm=scans, kinds=np.array(plan.kinds))
    print(f"printed {plan.layers} calibration layers (seed {config.seed}); wrote {out}")
    return 0


def add_cell_arguments(parser: argparse.ArgumentParser) -> None:
    """``--model FILE`` and ``--calibration-job PLAN.npz`` of ``silc-cell`` (passed to the controller node)."""
    add_model_argument(parser)
    parser.add_argument("--calibration-job", type=Path, metavar="PLAN.npz",
                        help="print this calibration plan (silc-ident --plan) as the job: the controller replays its "
                             "maps (parameter calibration_plan), --layers becomes the plan's; the bag then feeds "
                             "silc-ident")


def cell_controller_params(args: argparse.Namespace) -> None:
    """Turn ``--model`` / ``--calibration-job`` into controller parameters (``--controller-param``, kept by
    ``--resume``); the plan sets ``--layers``. Raises ``ValueError`` for a file that cannot be used."""
    if getattr(args, "model", None) is not None:
        read_model(args.model)                                  # one line now, not a node error later
        args.controller_param.append(f"model_file:={args.model.resolve()}")
        args.model = None
    if getattr(args, "calibration_job", None) is not None:
        from ..ident import load_plan
        plan = load_plan(args.calibration_job)
        args.controller_param.append(f"calibration_plan:={args.calibration_job.resolve()}")
        args.layers = plan.layers
        args.calibration_job = None
