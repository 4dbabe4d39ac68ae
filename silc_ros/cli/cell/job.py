"""The job of one ``silc-cell`` run: its options checked before anything starts, kept in ``DIR/cell/job.json``,
read back by ``--resume``.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from ...cell.jobdir import JobDir, JobLocked
from ...errors import InputError
from ...ros import interface as ri
from .. import campaign as camp
from ..exchange import EXCHANGE_OPTIONS, validate_exchange
from ..options import design_options, law_option_names, printer_option_names, printer_options, user_input

#: Job options stored in ``DIR/cell/job.json`` and reused by ``--resume`` (they define the job).
JOB_OPTIONS = (*law_option_names(), *printer_option_names(), "layers", "seed", "namespace", "grid", "run_to_run",
               "printer_param", "controller_param", "job_id", "state_dir",
               "pattern", "keep_out", "margin_weight", "error_weights", "roughness_weight", *camp.CAMPAIGN_OPTIONS,
               *EXCHANGE_OPTIONS)
#: Run options (not part of the job's definition) that ``--resume`` carries over unless given again.
RUN_OPTIONS = {"pace": 0.0, "layer_timeout": 10.0, "max_retries": 3, "max_restarts": 3, "log_level": "warn"}


@dataclass
class Job:
    """Where one run of ``silc-cell`` records: the job directory, this run's part, the parts before it."""

    dir: JobDir
    #: The directory this run records to: the job directory itself, or its next ``resume_<k>``.
    part: Path
    #: The parts recorded before this run (``None`` for a new job).
    previous_parts: list[str] | None = None

    @property
    def resumed(self) -> bool:
        return self.previous_parts is not None

    def parts(self) -> list[str]:
        """Every part of the job, this run's last."""
        return (self.previous_parts or []) + [self.dir.part_name(self.part)]


def apply_run_defaults(args: argparse.Namespace, stored: dict | None = None) -> None:
    """Fill the run options not given on the command line: from the job (``--resume``), else the defaults."""
    for name, default in RUN_OPTIONS.items():
        if getattr(args, name) is None:
            setattr(args, name, (stored or {}).get(name, default))


def write_job_file(job: Job, args: argparse.Namespace) -> None:
    """``DIR/cell/job.json``: the job id, the options that define the job, the run options and the parts."""
    options = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(args).items() if k in JOB_OPTIONS}
    run = {k: getattr(args, k) for k in RUN_OPTIONS}
    job.dir.write_job({"job_id": args.job_id, "options": options, "run_options": run, "parts": job.parts()})


def load_resume(args: argparse.Namespace) -> Job:
    """``--resume DIR``: the job's options into ``args`` (those it defines; run options unless given), its next part.

    :class:`InputError` when ``DIR`` holds no job that can be resumed (one line).
    """
    job_dir = JobDir(args.resume)
    try:
        stored = job_dir.read_job()
    except InputError as exc:
        raise InputError(f"cannot resume {exc}; start the job again without --resume") from None
    options = dict(stored["options"])
    for name in camp.CAMPAIGN_OPTIONS:       # a job of an earlier version: not a campaign, whatever is given now
        options.setdefault(name, "lpv" if name == "b2b_model" else None)
    unknown = set(options) - set(JOB_OPTIONS)
    if unknown:
        raise InputError(f"cannot resume {job_dir.path}: unknown options {sorted(unknown)} in {job_dir.job_file}")
    if options.get("grid") is not None:
        options["grid"] = tuple(int(v) for v in options["grid"])
    for key, value in options.items():
        setattr(args, key, value)
    run = stored.get("run_options", {})
    apply_run_defaults(args, run if isinstance(run, dict) else {})
    ri.check_job_id(args.job_id)
    return Job(job_dir, job_dir.next_part(), [str(p) for p in stored["parts"]])


def complete_parts(job_dir: JobDir) -> None:
    """Reindex every part of the job whose recorder was killed (no summary/footer); :class:`JobLocked` when one
    is still being written."""
    from msg_tools.bag_reader import find_mcap_file, has_footer
    from msg_tools.bag_writer import recorder_alive
    from msg_tools.reindex import reindex
    for part in job_dir.parts():
        try:
            mcap = find_mcap_file(part)
        except OSError:
            continue
        if mcap.is_file() and recorder_alive(mcap):
            raise JobLocked(part, 0)
        if mcap.is_file() and not has_footer(mcap):
            result = reindex(part)
            print(f"silc-cell: {part} was incomplete (recorder killed); reindexed: {result.message_count} "
                  f"messages recovered, original kept as {result.backup_path}", flush=True)


def validate_job(args: argparse.Namespace, job_dir: JobDir | None = None, resumed: bool = False):
    """``(design, reference, error weights)`` of the job's options, every option checked before any process starts.

    Uses the one reference builder (:func:`~silc_ros.model.patterns.job_reference`) and the one
    design builder (:func:`~silc_ros.laws.design.build_design`) of ``silc-sim``, and the printer
    configuration the nodes will build, so a bad combination is one line and exit 2 here, not a
    node failing its ``configure``. A resumed job reads the reference and weights saved in ``job_dir``.
    :class:`InputError` names the option.
    """
    from ...laws.design import build_design
    from ...loop.simulator import design_law
    from ...model.patterns import job_reference, read_error_weights
    from ...model.plant import PrinterConfig
    if args.layers < 1:
        raise InputError("--layers must be at least 1")
    if args.max_restarts < 0 or args.pace < 0 or args.max_retries < 0 or args.layer_timeout <= 0:
        raise InputError("--max-restarts, --max-retries and --pace must be nonnegative, --layer-timeout positive")
    with user_input():
        camp.validate_campaign(args)
    validate_exchange(args)
    rows, cols = args.grid
    with user_input(f"--grid {rows}x{cols}: "):
        config = PrinterConfig(rows=rows, cols=cols, seed=args.seed, run_to_run=args.run_to_run,
                               **printer_options(args))
    saved = resumed and job_dir is not None and job_dir.reference_file.exists()
    saved_weights = resumed and job_dir is not None and job_dir.weights_file.exists()
    try:
        with user_input("--pattern/--keep-out/--error-weights: "):
            reference = job_reference(str(job_dir.reference_file) if saved else args.pattern, config.shape,
                                      keep_out=None if saved else args.keep_out)
            weights = None if args.error_weights is None else \
                read_error_weights(job_dir.weights_file if saved_weights else args.error_weights)
    except OSError as exc:
        raise InputError(f"cannot read {exc.filename}: {exc.strerror}") from None
    options = design_options(args, margin_weight=args.margin_weight, error_weight_map=weights,
                             roughness_weight=args.roughness_weight or 0.0)
    with user_input():
        design = build_design(options, calibration=config.calibration, reference=reference)
    with user_input(f"the law cannot be designed on a {rows}x{cols} grid: "):
        design_law(design, config)
    return design, reference, weights


def save_reference(job_dir: JobDir, reference, weights) -> None:
    """Keep the job's reference (and error weights) in ``DIR/cell/`` for ``--resume`` (once)."""
    import numpy as np

    from ...model.patterns import save_reference as save
    if not job_dir.reference_file.exists():
        save(job_dir.reference_file, reference)
    if weights is not None and not job_dir.weights_file.exists():
        np.save(job_dir.weights_file, np.asarray(weights, dtype=float))


__all__ = ["JOB_OPTIONS", "RUN_OPTIONS", "Job", "apply_run_defaults", "complete_parts", "load_resume",
           "save_reference", "validate_job", "write_job_file"]
