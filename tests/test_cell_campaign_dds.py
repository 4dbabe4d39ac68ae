"""Print campaigns in the real cell (``silc-cell --builds K``): real processes, real DDS, bags read back.

* A pad with the constrained law, 3 builds of 4 layers at 24 × 24: printer, controller and
  supervisor each SIGKILLed at layers of builds 1 and 2 (the controller once right at the end of
  build 1) and restarted by the cell; then the maps, scans and metrics of every build in the bag
  equal the headless ``run_campaign`` of the same campaign.
* The flat film, 3 builds of 4 layers: ``~/pause`` (an in-process client) and ``silc-cell ctl status``
  in build 2 (or later), SIGINT, and ``silc-cell --resume``; again ``run_campaign``'s builds,
  ``msg-tools info`` shows the campaign and the report is the campaign's.
* Bad campaign options: one line, exit 2, nothing started.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from cell_bags import read_with_rosbags
from cell_probe import plain_node
from cell_processes import REPO, cell_cmd, ctl_while_running
from fault_helpers import GRID, LAYER_TIMEOUT_S, CellRun, error_statuses
from msg_tools_helpers import cli_cmd
from silc_ros.cell.campaign import build_job_id
from silc_ros.cell.messages import parse_command

BUILD_PROGRESS = re.compile(r"^\[supervisor\] build (\d+)/(\d+) layer\s+(\d+)/(\d+)")


def campaign_args(bag: Path, builds: int, layers: int, seed: int, *extra: str) -> list[str]:
    return ["--builds", str(builds), "--layers", str(layers), "--seed", str(seed), "--bag", str(bag), "--grid",
            f"{GRID[0]}x{GRID[1]}", "--layer-timeout", str(LAYER_TIMEOUT_S), *extra]


class Progress:
    """The (build index, layer) lines of a campaign's supervisor, as they come."""

    def __init__(self) -> None:
        self.seen: list[tuple[int, int]] = []
        self.event = threading.Condition()

    def on_line(self, run: CellRun, line: str) -> None:
        if m := BUILD_PROGRESS.match(line):
            with self.event:
                self.seen.append((int(m[1]) - 1, int(m[3])))
                self.event.notify_all()

    def wait_for(self, point: tuple[int, int], timeout: float = 120.0) -> None:
        with self.event:
            assert self.event.wait_for(lambda: self.seen and self.seen[-1] >= point, timeout), \
                f"no progress to build {point[0]} layer {point[1]}: {self.seen}"


def headless(bag: Path):
    """``run_campaign`` of the job directory's campaign: the same options through the same builders."""
    from silc_ros.cli.campaign import learner
    from silc_ros.cli.cell import build_parser, validate_job
    from silc_ros.loop.campaign import run_campaign
    from silc_ros.model.plant import PrinterConfig
    job = json.loads((bag / "cell" / "job.json").read_text())
    args = build_parser().parse_args([])
    for key, value in job["options"].items():
        setattr(args, key, tuple(value) if key == "grid" else value)
    for key, value in job["run_options"].items():
        setattr(args, key, value)
    design, reference, _ = validate_job(args)
    config = PrinterConfig(rows=args.grid[0], cols=args.grid[1], seed=args.seed)
    return job["job_id"], run_campaign(design, config, args.layers, args.builds, reference, learner(args),
                                       keep_maps=True)


def assert_campaign_equals_headless(bag: Path, builds: int, layers: int) -> None:
    """Every build printed exactly once; its maps and scans in the bag = ``run_campaign``'s, bit for bit;
    the metrics from the bag = the headless metrics to float32 rounding; job commands name their build."""
    from silc_ros.cli.campaign import campaign_records
    campaign, expected = headless(bag)
    for build in range(builds):
        state = bag / "cell" / "state" / f"{build_job_id(campaign, build)}.printer.npz"
        with np.load(state, allow_pickle=False) as data:
            printed = data["print_log"].reshape(-1, 3)[:, 0].tolist()
        assert sorted(printed) == list(range(1, layers + 1)), f"build {build} print log {printed}"
    records = campaign_records(bag, "", campaign, builds)
    assert len(records) == builds
    for build, (record, run) in enumerate(zip(records, expected.builds)):
        assert sorted(record.scans) == list(range(layers + 1)) and sorted(record.maps) == list(range(1, layers + 1))
        for layer in range(1, layers + 1):
            np.testing.assert_array_equal(record.maps[layer], run.pulse_widths_us[layer - 1],
                                          err_msg=f"map of build {build} layer {layer}")
            np.testing.assert_array_equal(record.scans[layer], run.scans_nm[layer - 1],
                                          err_msg=f"scan of build {build} layer {layer}")
        np.testing.assert_array_equal(record.scans[0], run.initial_scan_nm, err_msg=f"substrate of build {build}")
        for name in ("layer_error", "total_error", "roughness_nm"):
            np.testing.assert_allclose([getattr(m, name) for m in record.metrics()], run.series(name), rtol=1e-6,
                                       err_msg=f"{name} of build {build}")
    # the independent reader: every job command of the campaign names its build, and the job is that build's
    builds_seen = set()
    for part in sorted(p for p in [bag, *bag.glob("resume_*")] if (p / "metadata.yaml").exists()):
        for topic, _type, msg in read_with_rosbags(part):
            if topic == "/job_command":
                cmd = parse_command(msg.data)
                assert (cmd.campaign, cmd.builds) == (campaign, builds), cmd
                assert cmd.job_id == build_job_id(campaign, cmd.build), cmd
                builds_seen.add(cmd.build)
    assert builds_seen == set(range(builds))


def test_campaign_with_kills_of_every_node_in_builds_1_and_2_equals_run_campaign(ros_env, tmp_path):
    bag = tmp_path / "pad"
    schedule = [((1, 1), "printer"), ((1, 2), "supervisor"), ((1, 4), "controller"),
                ((2, 1), "controller"), ((2, 2), "printer"), ((2, 3), "supervisor")]
    progress, killed = Progress(), []

    def on_line(run: CellRun, line: str) -> None:
        progress.on_line(run, line)
        if len(killed) < len(schedule) and progress.seen and progress.seen[-1] >= schedule[len(killed)][0]:
            role = schedule[len(killed)][1]
            os.kill(run.pids[role], signal.SIGKILL)
            killed.append((progress.seen[-1], role))

    run = CellRun(ros_env, *campaign_args(bag, 3, 4, 5, "--pattern", "pad", "--algorithm", "silc_mpc_constrained",
                                          "--pace", "0.2", "--no-report"), on_line=on_line)
    code = run.wait(timeout=240)
    assert code == 0, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    assert [role for _, role in killed] == [role for _, role in schedule], killed
    for role in ("printer", "controller", "supervisor"):
        assert run.stderr.count(f"{role}_node killed by SIGKILL; restarting it") == 2, run.stderr
    assert "campaign " in run.stdout and " done in " in run.stdout
    assert_campaign_equals_headless(bag, 3, 4)
    assert error_statuses(bag) == [], error_statuses(bag)      # normal recovery is no fault
    summary = json.loads((bag / "cell" / "summary.json").read_text())
    assert (summary["outcome"], summary["completed_builds"], summary["completed_layers"]) == ("done", 3, 12)


def pause_when(progress: Progress, point: tuple[int, int], alive) -> str:
    """Call the supervisor's ``~/pause`` (std_srvs/Trigger) as soon as ``progress`` reaches ``point``.

    The client is an rclpy node in this process that discovers the service while the cell works towards
    ``point``, so the call goes out within milliseconds of the progress line. A fresh ``silc-cell ctl``
    process (what ``test_cell_control`` runs) needs seconds to start and discover on a loaded machine,
    by which time a short campaign may have ended.
    """
    from std_srvs.srv import Trigger

    with plain_node("campaign_test_pause") as (node, executor):
        client = node.create_client(Trigger, "/supervisor_node/pause")
        reached = lambda: bool(progress.seen) and progress.seen[-1] >= point
        while alive() and not (reached() and client.service_is_ready()):
            executor.spin_once(timeout_sec=0.02)
        assert alive(), f"the campaign ended before it could be paused at {point}: {progress.seen}"
        future = client.call_async(Trigger.Request())
        while alive() and not future.done():
            executor.spin_once(timeout_sec=0.02)
        assert future.done(), "the supervisor never answered ~/pause"
        answer = future.result()
    assert answer.success, answer.message
    return answer.message


def test_campaign_paused_interrupted_and_resumed_equals_run_campaign(ros_env, ros_domain, tmp_path):
    bag = tmp_path / "flat"
    progress = Progress()
    run = CellRun(ros_env, *campaign_args(bag, 3, 4, 8, "--pace", "1.0"), on_line=progress.on_line)
    try:
        alive = lambda: run.proc.poll() is None
        paused = pause_when(progress, (0, 4), alive)       # after build 0: it lands in build 1 (or later)
        assert "pausing" in paused, paused
        status = ctl_while_running(ros_env, alive, "status")
        assert status.returncode == 0, status
        campaign = json.loads((bag / "cell" / "job.json").read_text())["job_id"]
        lines = dict(line.split(": ", 1) for line in status.stdout.splitlines())
        assert lines["campaign"] == campaign and lines["state"] == "paused", status.stdout
        build = int(lines["job_id"].rsplit("-b", 1)[1]) - 1      # job ids count builds from 1
        assert lines["job_id"] == build_job_id(campaign, build) and build >= 1, status.stdout
        assert lines["build"] == f"{build + 1} of 3 ({build} done)", status.stdout
        run.proc.send_signal(signal.SIGINT)
        code = run.wait(timeout=60)
    finally:
        run.kill()
    assert code == 130, f"stdout:\n{run.stdout}\nstderr:\n{run.stderr}"
    assert f"silc-cell --resume {bag}" in run.stdout
    resumed = CellRun(ros_env, "--resume", str(bag), "--pace", "0")
    assert resumed.wait(timeout=180) == 0, f"stdout:\n{resumed.stdout}\nstderr:\n{resumed.stderr}"
    assert f"(resumed: builds 1..{build} done)" in resumed.stdout, resumed.stdout
    assert (bag / "resume_1" / "metadata.yaml").exists()
    assert_campaign_equals_headless(bag, 3, 4)
    assert "campaign report (3 builds, from the bag)" in resumed.stdout, resumed.stdout
    assert (bag / "report.png").stat().st_size > 10_000
    info = subprocess.run(cli_cmd("info", str(bag)), cwd=REPO, env=ros_env, capture_output=True, text=True,
                          timeout=60)
    assert info.returncode == 0
    assert f"campaign: {campaign}" in info.stdout and "builds: 3" in info.stdout, info.stdout
    assert f"jobs: {campaign}-b1,{campaign}-b2,{campaign}-b3" in info.stdout
    # a replay restarts one node for one lone job: a campaign is refused with the reason (nothing started)
    replay = subprocess.run(cell_cmd("replay", str(bag)), cwd=REPO, env=ros_env, capture_output=True, text=True,
                            timeout=60)
    assert replay.returncode == 2 and "is a print campaign (3 builds" in replay.stderr, replay


@pytest.mark.parametrize("args, message", [
    (["--builds", "0"], "--builds must be at least 1"),
    (["--builds", "2", "--run-to-run"], "--run-to-run is the one-layer experiment of Altın et al."),
    (["--b2b-iterations", "5"], "--b2b-iterations need a campaign (--builds K)"),
    (["--builds", "2", "--b2b-model", "h0", "--b2b-iterations", "3"], "--b2b-iterations needs --b2b-model lpv"),
    (["--builds", "100", "--job-id", "c" * 61], "is too long for the job id of its build 100"),
    (["--builds", "2", "--b2b-gain", "1.5"], "gain of the LPV learner must be in (0, 1]"),
])
def test_bad_campaign_options_are_one_line_and_exit_2(args, message, tmp_path, capsys):
    from silc_ros.cli.cell import main
    assert main([*args, "--bag", str(tmp_path / "bag")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "bag").exists()
