"""``silc-cell --builds K``: what a print campaign adds to a cell job (options, node parameters, metadata, report).

A campaign is one ``silc-cell`` run, one job directory and one bag (with its
``resume_<k>`` parts): the supervisor (``builds:=K``) sequences the builds, build
``k`` (1..K) being the job ``<campaign>-b<k>`` (:func:`silc_ros.cell.campaign.build_job_id`),
the controller (``b2b_model``, ``b2b_layers``, ``b2b_*`` weights) learns from build
to build, the printer prints build ``b`` on a fresh substrate (the build comes with
the job command). The bag's ``custom_data`` names the campaign (``campaign``,
``builds``, ``jobs``, ``build_to_build``), so ``msg-tools info`` shows it, and the
report draws the figures against the build index (:func:`write_campaign_report`).
"""
from __future__ import annotations

import argparse
import json
import secrets
import sys
import time
from pathlib import Path
from typing import Any

from ..cell.campaign import build_job_id, check_campaign
from ..loop.campaign import learner_options
from ..ros.replay_config import param

#: Options of a campaign stored in ``<bag>/cell/job.json`` with the job's (``--resume`` keeps them).
CAMPAIGN_OPTIONS = ("builds", "b2b_model", "b2b_input_weight", "b2b_roughness_weight", "b2b_iterations", "b2b_gain")
#: The learner's weights among them (``None`` = the learner's default).
_WEIGHTS = ("input_weight", "roughness_weight", "iterations", "gain")


def new_campaign_id() -> str:
    """A fresh campaign id such as ``campaign-20261215-075500-3fa2``."""
    return time.strftime("campaign-%Y%m%d-%H%M%S-") + secrets.token_hex(2)


def is_campaign(args: argparse.Namespace) -> bool:
    return getattr(args, "builds", None) is not None


def learner(args: argparse.Namespace):
    """The learner options of ``--b2b-*`` (``ValueError`` with the option's name)."""
    return learner_options(args.b2b_model, **{name: getattr(args, f"b2b_{name}") for name in _WEIGHTS})


def validate_campaign(args: argparse.Namespace) -> None:
    """Check the campaign options (``ValueError``, one line): builds, the campaign id's length, the learner."""
    if not is_campaign(args):
        given = [f"--b2b-{name.replace('_', '-')}" for name in _WEIGHTS if getattr(args, f"b2b_{name}") is not None]
        if given:
            raise ValueError(f"{', '.join(given)} need a campaign (--builds K)")
        return
    if args.builds < 1:
        raise ValueError("--builds must be at least 1")
    if args.run_to_run:
        raise ValueError("--builds prints whole builds; --run-to-run is the one-layer experiment of Altın et al.")
    check_campaign(args.job_id, args.builds)
    learner(args)


def controller_params(args: argparse.Namespace) -> list[str]:
    """The controller's ``-p`` items of the campaign's learner (none for a lone job)."""
    if not is_campaign(args):
        return []
    items = [param("b2b_model", args.b2b_model), param("b2b_layers", args.layers)]
    return items + [param(f"b2b_{name}", getattr(args, f"b2b_{name}")) for name in _WEIGHTS
                    if getattr(args, f"b2b_{name}") is not None]


def supervisor_params(args: argparse.Namespace) -> list[str]:
    """The supervisor's ``-p`` items: ``builds`` (its ``job_id`` is the campaign's id)."""
    return [param("builds", args.builds)] if is_campaign(args) else []


def custom_data(args: argparse.Namespace) -> dict[str, str]:
    """What the bag's ``custom_data`` says of the campaign (nothing for a lone job)."""
    if not is_campaign(args):
        return {}
    return {"campaign": args.job_id, "builds": str(args.builds),
            "jobs": ",".join(build_job_id(args.job_id, b) for b in range(args.builds)),
            "build_to_build": json.dumps(learner(args).as_dict(), sort_keys=True, separators=(",", ":"))}


def campaign_records(bag: Path, namespace: str, campaign: str, builds: int) -> list[Any]:
    """The cell records of the campaign's builds in the job directory ``bag``, in order, up to the first one the
    bag does not hold (every part read, each with its run key)."""
    from ..ros.bag_record import merged_record
    records = []
    for build in range(builds):
        job = build_job_id(campaign, build)
        record = merged_record(bag, namespace, job_id=job)
        if record.job_id != job or 0 not in record.scans:
            break
        records.append(record)
    return records


def write_campaign_report(bag: Path, report: Path, namespace: str, campaign: str, builds: int, layers: int,
                          title: str, summary: Path) -> None:
    """The campaign's PNG report from its bag (every build's metrics; the first and the last build's part)."""
    from ..model.metrics import LayerMetrics
    from ..report import write_campaign_report as draw
    try:
        records = campaign_records(bag, namespace, campaign, builds)
        metrics = [record.metrics() for record in records]
        source = "bag"
        if summary.exists():     # layers lost with a killed recorder: the supervisor measured them live
            live = [[LayerMetrics(**m) for m in build.get("metrics", [])]
                    for build in json.loads(summary.read_text()).get("build_summaries", [])]
            if sum(map(len, live)) > sum(map(len, metrics)):
                metrics, source = live, "supervisor summary (some layers are missing from the bag)"
        metrics = [m for m in metrics if m]
        if not metrics or not records:
            raise ValueError("no printed layer recorded")
        first, last = records[0], records[-1]
        pattern = first.custom_data.get("pattern", "flat")
        png = draw(metrics, report, title, first_scans_nm=first.scans, last_scans_nm=last.scans,
                   desired_nm=first.job_reference().total_nm(max(first.scans)),
                   last_desired_nm=last.job_reference().total_nm(max(last.scans)),
                   pitch_um=float(first.printer_config.get("pitch_um", 1.0)),
                   label=f"campaign {campaign}: {len(metrics)} of {builds} builds"
                         + ("" if pattern == "flat" else f", pattern {pattern}")
                         + f"; parts of build 1 and build {len(records)} as recorded in the bag",
                   planned_builds=builds, planned_layers=layers)
        print(f"silc-cell: campaign report ({len(metrics)} builds, from the {source}): {png}", flush=True)
    except (ValueError, OSError) as exc:     # an unreadable or empty bag (a bug in the reader is a traceback)
        print(f"silc-cell: no report: {exc}", file=sys.stderr)


__all__ = ["CAMPAIGN_OPTIONS", "campaign_records", "controller_params", "custom_data", "is_campaign", "learner",
           "new_campaign_id", "supervisor_params", "validate_campaign", "write_campaign_report"]
