"""Print campaigns in the job protocol, without DDS: identities, the printer's builds, the controller's memory,
the supervisor's sequencing of builds (``silc_ros.cell.campaign``).

The in-memory cell (:class:`memory_cell.MemoryCell` with ``builds``) runs the three
protocols; its maps and scans are compared with the headless ``run_campaign`` bit for bit.
"""
from __future__ import annotations

import heapq

import numpy as np
import pytest

from memory_cell import MemoryCell
from silc_ros.cell.auth import CellKey, new_token
from silc_ros.cell.campaign import build_job_id, check_campaign
from silc_ros.cell.events import Diag, Finished, ScanOut
from silc_ros.cell.messages import DIAG_CONTROLLER_INPUT, DIAG_PRINTER_JOB, ERROR, JobCommand, parse_command
from silc_ros.cell.printer_job import PrinterJob
from silc_ros.model.plant import EjetPrinter, PrinterConfig

BUILDS, LAYERS = 3, 3


def only(outputs, kind):
    return [o for o in outputs if isinstance(o, kind)]


@pytest.fixture(scope="module")
def headless():
    """The uninterrupted headless campaign of the in-memory cell's builds."""
    return MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp").campaign_run()


def step(cell: MemoryCell) -> None:
    """One message delivered (the next due), or else time advanced to the next tick of the roles."""
    if cell.queue and cell.queue[0].at <= cell.now:
        cell.deliver(heapq.heappop(cell.queue))
    else:
        cell.now = round(cell.now + 0.1, 6)
        cell.tick()


def assert_campaign_equals(cell: MemoryCell, headless) -> None:
    assert cell.finished is not None and cell.finished.exit_code == 0, [s.text for s in cell.said[-5:]]
    for build, job in enumerate(cell.jobs()):
        assert cell.print_log(job) == list(range(1, LAYERS + 1)), job
        run = headless.builds[build]
        for layer in range(1, LAYERS + 1):
            for sent in cell.job_scans[(job, layer)]:
                np.testing.assert_array_equal(sent, run.scans_nm[layer - 1], err_msg=f"build {build} layer {layer}")
        for layer, pulse in enumerate(run.pulse_widths_us, start=1):
            sent = cell.job_maps.get((job, layer))
            assert sent, f"no map of build {build} layer {layer}"
            for array in sent:
                np.testing.assert_array_equal(array, pulse, err_msg=f"map of build {build} layer {layer}")


# -- identities ----------------------------------------------------------------------------------
def test_build_job_ids_and_their_limits():
    assert build_job_id("camp", 0) == "camp-b1"          # job ids count builds from 1, as logs and reports do
    assert build_job_id("camp", 12) == "camp-b13"
    with pytest.raises(ValueError, match="integer >= 0"):
        build_job_id("camp", -1)
    with pytest.raises(ValueError, match="too long for the job id of its build 10"):
        check_campaign("c" * 61, 10)          # 'ccc…-b10' is 65 characters
    assert check_campaign("c" * 61, 9) == "c" * 61
    with pytest.raises(ValueError, match="at least one build"):
        check_campaign("camp", 0)


def test_campaign_fields_of_a_job_command_round_trip_and_are_signed():
    cmd = JobCommand("grant", "camp-b2", 4, 2, 7, campaign="camp", build=1, builds=3)
    assert parse_command(cmd.to_json()) == cmd
    key = CellKey.from_hex(new_token())
    signed = key.sign_command(cmd)
    assert key.command_ok(parse_command(signed.to_json()))
    forged = parse_command(signed.to_json().replace('"build": 1', '"build": 2'))
    assert forged.build == 2 and not key.command_ok(forged)     # the build is covered by the tag
    # a lone job's command is what earlier versions wrote (same JSON, same tag)
    lone = JobCommand("grant", "job-1", 4, 2, 7)
    assert set(lone.fields()) == {"command", "job_id", "layers", "grant", "seq", "increment_nm", "run_to_run"}
    for bad in ({"build": 3, "builds": 3}, {"build": 1, "builds": 0}, {"campaign": "bad;id", "builds": 1}):
        with pytest.raises(ValueError):
            JobCommand("start", "camp-b1", 4, **{"campaign": "camp", **bad})
    with pytest.raises(ValueError, match="need a campaign"):
        JobCommand("start", "job-1", 4, build=1, builds=2)


# -- printer -------------------------------------------------------------------------------------
def test_the_printer_prints_build_b_on_a_fresh_substrate_and_build_0_as_a_lone_job():
    config = PrinterConfig(rows=12, cols=12, seed=5)
    scans = {}
    for build in range(3):
        job = PrinterJob(config)
        out = job.on_command(JobCommand("start", build_job_id("c", build), 2, 0, campaign="c", build=build,
                                        builds=3), 0.0)
        scans[build] = only(out, ScanOut)[0].array
        np.testing.assert_array_equal(scans[build], EjetPrinter(config.with_(build=build)).scan())
        diag = [d for d in only(out, Diag) if d.name == DIAG_PRINTER_JOB][0]
        assert ('"build": %d' % build in diag.values["printer_config"]) == (build > 0)
    np.testing.assert_array_equal(scans[0], EjetPrinter(config).scan())      # build 0 draws a lone job's substrate
    assert not np.array_equal(scans[1], scans[0]) and not np.array_equal(scans[2], scans[1])


# -- the whole protocol --------------------------------------------------------------------------
def test_a_campaign_in_memory_is_run_campaign_bit_for_bit(headless):
    cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp")
    cell.run(300)
    assert_campaign_equals(cell, headless)
    summary = cell.summaries[-1]
    assert summary.outcome == "done"
    assert (summary.summary["completed_builds"], summary.summary["completed_layers"]) == (BUILDS, BUILDS * LAYERS)
    assert summary.summary["jobs"] == ["camp-b1", "camp-b2", "camp-b3"]
    assert [s["job_id"] for s in summary.summary["build_summaries"]] == summary.summary["jobs"]
    # only the last build's done ends the campaign; the supervisor's summaries in between say "running"
    assert [s.outcome for s in cell.summaries] == ["running", "running", "done"]
    lines = [s.text for s in cell.said]
    assert "campaign camp: build 1/3 done (job camp-b1); starting build 2/3 (job camp-b2)" in lines
    assert any(line.startswith("build 3/3 layer   3/3") for line in lines)
    commands = [c for c in cell.commands if c.command == "start" and c.seq == 1]
    assert [(c.job_id, c.campaign, c.build, c.builds) for c in commands] == \
        [(f"camp-b{b + 1}", "camp", b, BUILDS) for b in range(BUILDS)]


@pytest.mark.parametrize("role", ["controller", "supervisor", "printer"])
def test_a_role_killed_after_any_layer_of_any_build_continues_the_same_campaign(role, headless):
    """At every point (build b, n layers of it done; (b + 1, 0) is right after build b's last layer) kill the role
    once: the campaign is the uninterrupted one."""
    for point in [(build, layer) for build in range(BUILDS) for layer in range(LAYERS)]:
        cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp")
        while cell.finished is None and cell.now < 300:
            if (cell.supervisor.build, len(cell.supervisor.metrics)) >= point and not cell.kills[role]:
                cell.kill(role)
            step(cell)
        assert cell.kills[role] == 1, point
        assert_campaign_equals(cell, headless)


def test_status_names_the_build_and_the_campaign():
    cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp")
    while not (cell.supervisor.current.job_id == "camp-b2" and cell.supervisor.metrics):
        step(cell)
    status = cell.supervisor.status(cell.now)
    assert (status["job_id"], status["campaign"], status["build"], status["builds"], status["completed_builds"]) \
        == ("camp-b2", "camp", 1, BUILDS, 1)


def test_a_restarted_campaign_supervisor_continues_with_the_first_build_not_done(headless):
    cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp")
    while cell.supervisor.current.job_id != "camp-b3":
        step(cell)
    cell.kill("supervisor")
    assert cell.supervisor.current.job_id == "camp-b3"        # builds 1 and 2 found done in their durable state
    assert "(resumed: builds 1..2 done)" in cell.said[-2].text or any(
        "resumed: builds 1..2 done" in s.text for s in cell.said)
    cell.run(300)
    assert_campaign_equals(cell, headless)
    assert [s["job_id"] for s in cell.summaries[-1].summary["build_summaries"]] == cell.jobs()


def test_a_campaign_already_done_ends_at_once():
    cell = MemoryCell(layers=LAYERS, builds=2, job_id="camp")
    cell.run(300)
    cell.finished = None
    cell.kill("supervisor")
    assert isinstance(cell.finished, Finished) and cell.finished.exit_code == 0
    assert cell.summaries[-1].outcome == "done" and cell.summaries[-1].summary["completed_builds"] == 2


def test_a_failed_build_ends_the_campaign_and_the_next_start_continues_it(headless):
    cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp", layer_timeout_s=1.0, max_retries=1)
    while not (cell.supervisor.current.job_id == "camp-b2" and len(cell.supervisor.metrics) == 2):
        step(cell)
    cell.queue = [e for e in cell.queue if e.dest != "printer"]    # the printer is gone: nothing reaches it
    blocked = cell.post

    def post(dest, payload, delay=0.0, key=None):
        if dest != "printer":
            blocked(dest, payload, delay, key)
    cell.post = post
    cell.run(60)
    assert cell.finished.exit_code == 1 and cell.summaries[-1].outcome == "failed"
    assert cell.summaries[-1].summary["completed_builds"] == 1
    assert "layer 3" in cell.supervisor.failure
    cell.post = blocked                                            # back: a new supervisor continues build 1
    cell.finished = None
    cell.kill("supervisor")
    cell.kill("printer")
    cell.run(300)
    assert_campaign_equals(cell, headless)


def test_the_controller_refuses_what_is_not_its_campaign():
    cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp")
    ctl = cell.controller
    lone = ctl.on_command(JobCommand("start", "job-1", LAYERS), 0.0)
    assert any("takes only the builds of a campaign" in d.message for d in lone if isinstance(d, Diag)
               and d.name == DIAG_CONTROLLER_INPUT and d.level >= ERROR)
    other = ctl.on_command(JobCommand("start", "camp-b1", LAYERS + 1, campaign="camp", build=0, builds=3), 0.0)
    assert any("b2b_layers" in d.message for d in only(other, Diag))
    # build 1 before build 0 is done: no memory to start from
    early = ctl.on_command(JobCommand("start", "camp-b2", LAYERS, campaign="camp", build=1, builds=3), 0.0)
    assert any("no checkpoint of job camp-b1" in d.message for d in only(early, Diag)), only(early, Diag)
    assert ctl.job_id is None
    # and a controller without a learner refuses a campaign's build
    plain = MemoryCell(layers=LAYERS).controller
    out = plain.on_command(JobCommand("start", "camp-b1", LAYERS, campaign="camp", build=0, builds=3), 0.0)
    assert any("no build-to-build learner" in d.message for d in only(out, Diag))


def test_the_controller_memory_is_checkpointed_and_build_independent():
    cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp")
    cell.run(300)
    sizes = []
    for build, job in enumerate(cell.jobs()):
        state = cell.stores["controller"].load(job)
        assert int(state["b2b_builds_done"]) == build + 1 and str(state["campaign"]) == "camp"
        sizes.append(sum(v.nbytes for k, v in state.items() if k.startswith("b2b_")))
    assert len(set(sizes)) == 1, sizes                   # the memory does not grow with the builds


def test_a_lost_checkpoint_of_a_build_is_rebuilt_from_its_record_and_the_previous_build(headless):
    """The controller's checkpoint of build 1 is lost mid-build: rebuilt from the build's recorded scans,
    starting from the memory in build 0's checkpoint; the campaign is the uninterrupted one."""
    cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp")
    cell.history = cell.recorded_history
    while not (cell.supervisor.build == 1 and len(cell.supervisor.metrics) == 2):
        step(cell)
    del cell.stores["controller"].states["camp-b2"]
    cell.kill("controller")
    cell.run(300)
    assert any("rebuilt the learning state from the bag" in log.text for role, log in cell.logs
               if role == "controller"), [log.text for _, log in cell.logs][-10:]
    assert_campaign_equals(cell, headless)


def test_the_h0_learner_campaign_with_a_controller_killed_mid_build_is_run_campaign():
    from silc_ros.laws.build_to_build import BuildToBuildOptions
    cell = MemoryCell(layers=LAYERS, builds=BUILDS, job_id="camp", learner=BuildToBuildOptions(input_weight=0.1))
    expected = cell.campaign_run()
    while cell.finished is None and cell.now < 300:
        if (cell.supervisor.build, len(cell.supervisor.metrics)) >= (1, 2) and not cell.kills["controller"]:
            cell.kill("controller")
        step(cell)
    assert cell.kills["controller"] == 1
    assert_campaign_equals(cell, expected)
    state = cell.stores["controller"].load("camp-b3")
    assert "b2b_estimate" in state and int(state["b2b_builds_done"]) == BUILDS     # the h0 learner's memory
