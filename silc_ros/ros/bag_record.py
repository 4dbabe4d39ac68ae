"""Read a cell job back from its recorded bag (``msg_tools`` reader; ROS message decoding)."""
from __future__ import annotations

import json
import os
from pathlib import Path

from ..cell.auth import CellKey
from ..cell.jobdir import JobDir
from ..cell.record import CellRecord
from . import interface as ri


def _namespaces(topics: list[str]) -> list[str]:
    suffix = "/" + ri.TOPOGRAPHY_SCAN
    return sorted(t[: -len(suffix)] for t in topics if t.endswith(suffix))


def read_cell_bag(bag: str | os.PathLike[str], namespace: str | None = None, job_id: str | None = None,
                  key: CellKey | None = None) -> CellRecord:
    """Decode the cell topics of one namespace (default: the only one) and job (default: the first).

    With the run's ``key`` (:func:`part_key`) only messages the cell signed are read: what other
    participants published on the cell's topics is in the bag too (a bag records the wire), and is
    counted in ``record.foreign``. Diagnostics are read from the statuses of this cell's namespace.
    """
    from msg_tools.bag_reader import deserialize, open_bag_summary, read_bag
    from msg_tools.metadata import read_custom_data

    names = [t.name for t in open_bag_summary(bag).topics]
    if namespace is None:
        found = _namespaces(names)
        if len(found) != 1:
            raise ValueError(f"bag {bag} has cell scans in namespaces {found}; choose one")
        ns = found[0]
    else:
        ns = ri.topic_path(namespace, "")[:-1]
    record = CellRecord(namespace=ns, custom_data=_custom_data(bag, read_custom_data))
    topic = {name: ri.topic_path(ns, name) for name in ri.CELL_TOPICS}
    references = []
    legacy_diagnostics = ri.topic_path(ns, ri.DIAGNOSTICS.lstrip("/"))    # bags before /diagnostics
    for message in read_bag(bag, topics=[topic[ri.JOB_COMMAND], topic[ri.TOPOGRAPHY_SCAN],
                                         topic[ri.PULSE_WIDTH_MAP], topic[ri.DIAGNOSTICS], legacy_diagnostics,
                                         topic[ri.JOB_REFERENCE]]):
        try:
            msg = deserialize(message)
        except Exception:  # noqa: BLE001 - a foreign sample that does not decode is skipped like any foreign one
            record.foreign += 1
            continue
        if message.topic == topic[ri.JOB_REFERENCE]:
            try:
                job, reference, weight, auth = ri.msg_to_reference(msg, record.custom_data.get("pattern", "reference"))
            except ValueError:
                record.foreign += 1
                continue
            if key is not None and not key.reference_ok(job, reference, weight, auth):
                record.foreign += 1
                continue
            references.append((job, reference, weight))
        elif message.topic == topic[ri.JOB_COMMAND]:
            try:
                cmd = ri.parse_command(msg.data)
            except ValueError:
                record.foreign += 1
                continue
            if key is not None and not key.command_ok(cmd):
                record.foreign += 1
                continue
            if not record.job_id and (job_id is None or cmd.job_id == job_id):
                record.job_id = cmd.job_id
            if cmd.job_id == record.job_id:
                record.layers, record.increment_nm, record.run_to_run = cmd.layers, cmd.increment_nm, cmd.run_to_run
        elif message.topic in (topic[ri.DIAGNOSTICS], legacy_diagnostics):
            statuses = [st for st in ri.statuses(msg) if ri.belongs(st.hardware_id, ns or "/")]
            if key is not None:
                genuine = [st for st in statuses if key.status_ok(st)]
                record.foreign += len(statuses) - len(genuine)
                statuses = genuine
            for status in ri.collect_layer_reports(statuses, record.job_id, record.model_uncertainty,
                                                   record.update_ms):
                if status.name == ri.DIAG_PRINTER_JOB and "printer_config" in status.values and \
                        not record.printer_config:
                    record.printer_config = json.loads(status.values["printer_config"])
                    record.printer_backend = status.values.get("backend", "sim")
                    record.exchange_dir = status.values.get("exchange_dir", "")
        else:
            try:
                grid = ri.msg_to_grid(msg)
            except ValueError:
                record.foreign += 1
                continue
            if key is not None and not key.grid_ok(grid):
                record.foreign += 1
                continue
            if not record.job_id and job_id is None:
                record.job_id = grid.job_id
            if grid.job_id != (job_id or record.job_id):
                continue
            store = record.scans if message.topic == topic[ri.TOPOGRAPHY_SCAN] else record.maps
            if grid.layer in store:
                record.duplicates += 1
            else:
                store[grid.layer] = grid.array.copy()
    for job, reference, weight in references:       # the first one of the job (its content never changes)
        if job == record.job_id:
            record.reference, record.error_weight = reference, weight
            break
    return record


def _custom_data(bag: str | os.PathLike[str], read_custom_data) -> dict[str, str]:
    try:
        return read_custom_data(bag)
    except (OSError, ValueError):
        return {}      # a bare .mcap file or a bag without metadata.yaml (killed recorder)


def bag_parts(bag: str | os.PathLike[str]) -> list[Path]:
    """The bag directories of a job in recording order: ``bag`` and its ``resume_<k>`` continuations."""
    return JobDir(bag).parts()


def save_part_key(bag: str | os.PathLike[str], part: str | os.PathLike[str], token: str) -> None:
    """Keep the run key of the part ``part`` of job directory ``bag`` (:meth:`JobDir.save_part_key`)."""
    JobDir(bag).save_part_key(part, token)


def part_key(bag: str | os.PathLike[str], part: str | os.PathLike[str]) -> CellKey | None:
    """The run key of a part of job directory ``bag`` (``None`` when the job directory keeps none)."""
    return JobDir(bag).part_key(part)


def merged_record(bag: str | os.PathLike[str], namespace: str | None, job_id: str | None = None) -> CellRecord:
    """The cell record of a job over all its parts (first occurrence of every layer wins; each part read
    with its run key when the job directory keeps it, so foreign messages never displace the cell's)."""
    merged = None
    for part in bag_parts(bag):
        if not ((part / "metadata.yaml").exists() or any(part.glob("*.mcap"))):
            continue
        record = read_cell_bag(part, namespace=namespace, job_id=job_id, key=part_key(bag, part))
        if merged is None:
            merged = record
            continue
        for name in ("scans", "maps", "model_uncertainty", "update_ms"):
            target = getattr(merged, name)
            for layer, value in getattr(record, name).items():
                if layer in target:
                    merged.duplicates += name in ("scans", "maps")
                else:
                    target[layer] = value
        merged.duplicates += record.duplicates
        merged.foreign += record.foreign
        merged.printer_config = merged.printer_config or record.printer_config
        merged.printer_backend = merged.printer_backend or record.printer_backend
        merged.exchange_dir = merged.exchange_dir or record.exchange_dir
        if merged.reference is None:
            merged.reference, merged.error_weight = record.reference, record.error_weight
        merged.custom_data = merged.custom_data or record.custom_data
        merged.job_id, merged.layers = merged.job_id or record.job_id, merged.layers or record.layers
    if merged is None:
        raise ValueError(f"no recorded part of {bag} has a metadata.yaml or an MCAP file")
    return merged
