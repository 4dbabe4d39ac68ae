"""The report of a recorded cell job: its PNG from the bag (and the supervisor's summary for layers the bag lost)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ...ros.bag_record import merged_record


def part_pictures(record) -> dict:
    """The part's pictures of a recorded job for ``write_report``: its scans, ``g_d(L)``, the pitch."""
    printed = [layer for layer in record.scans if layer >= 1]
    if 0 not in record.scans or not printed:
        return {}
    reference = record.job_reference()       # the recorded reference (a pattern), or the flat film
    last = 1 if record.run_to_run else max(printed)
    pattern = record.custom_data.get("pattern", "flat")
    return {"scans_nm": record.scans, "desired_nm": reference.total_nm(last),
            "pitch_um": float(record.printer_config.get("pitch_um", 1.0)),
            "layers": int(record.custom_data.get("layers", 0)) or None,
            "part_label": f"the part: AFM scans of {len(printed)} layers recorded in the bag"
                          + ("" if pattern == "flat" else f" (pattern {pattern})")}


def write_job_report(bag: Path, report: Path, namespace: str, title: str, summary: Path) -> None:
    """The job's PNG report from its bag; one line on stderr (and no report) when the bag holds no layer."""
    from ...model.metrics import LayerMetrics
    from ...report import write_report
    try:
        record = merged_record(bag, namespace)
        metrics = record.metrics()
        source = "bag"
        if summary.exists():   # layers lost with a killed recorder: the supervisor measured them live
            live = [LayerMetrics(**m) for m in json.loads(summary.read_text()).get("metrics", [])]
            if len(live) > len(metrics):
                metrics, source = live, "supervisor summary (some layers are missing from the bag)"
        if not metrics:
            raise ValueError("no printed layer recorded")
        png = write_report(metrics, report, title, **part_pictures(record))
        print(f"silc-cell: report ({len(metrics)} layers, from the {source}): {png}", flush=True)
    except (ValueError, OSError) as exc:     # an unreadable or empty bag (a bug in the reader is a traceback)
        print(f"silc-cell: no report: {exc}", file=sys.stderr)


__all__ = ["part_pictures", "write_job_report"]
