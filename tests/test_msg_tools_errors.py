"""What every bag-taking verb of ``msg-tools`` does with a path that is no bag: one line on stderr,
exit code 2, no traceback, and nothing read or written (the files are byte for byte as before, no
``metadata.yaml`` appears beside them). ``play --rate`` refuses negative factors. ``info`` of a job
continued after an interruption (a bag directory holding ``resume_<k>/`` bags, as ``silc-cell --resume``
writes it) lists every part and whether each is complete.

The bags are written by the independent ``rosbags`` writer; the text files are real files of the
repository.
"""
from __future__ import annotations

import contextlib
import io
import os
import shutil
from pathlib import Path

import pytest
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore

from msg_tools.cli import main
from msg_tools_helpers import REPO, run_cli

STORE = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_000_000_000
# verb and the arguments after the bag; each reads the bag before doing anything else
VERBS = {
    "info": [],
    "play": ["--rate", "0"],
    "export": ["--topic", "/chatter", "--to", "csv"],
    "reindex": [],
}


class Result:
    """Exit code and output of one ``msg-tools`` command line run in this process."""

    def __init__(self, *args: str) -> None:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                self.returncode = main(list(args))
            except SystemExit as exc:       # argparse errors
                self.returncode = exc.code
        self.stdout, self.stderr = out.getvalue(), err.getvalue()


def write_bag(path: Path, count: int) -> None:
    """A complete one-file bag by rosbags: ``count`` std_msgs/String messages on /chatter."""
    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        chatter = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
        for i in range(count):
            msg = STORE.types["std_msgs/msg/String"](data=f"message {i}")
            writer.write(chatter, T0 + i * 1_000_000, bytes(STORE.serialize_cdr(msg, "std_msgs/msg/String")))


def snapshot(directory: Path) -> dict[str, bytes]:
    """Every file under ``directory`` with its bytes."""
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def assert_one_line_refusal(res, *expected: str) -> None:
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr and len(lines) == 1, res.stderr
    for text in expected:
        assert text in lines[0], lines[0]


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_a_missing_path_is_one_line_and_exit_2(tmp_path, verb):
    missing = tmp_path / "nonexist"
    res = Result(verb, str(missing), *VERBS[verb])
    assert_one_line_refusal(res, f"{verb}: ", str(missing), "no such bag")
    assert not missing.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_a_text_file_is_refused_and_left_alone(tmp_path, verb):
    notes = tmp_path / "notes.md"
    shutil.copyfile(REPO / "README.md", notes)
    before = snapshot(tmp_path)
    res = Result(verb, str(notes), *VERBS[verb])
    assert_one_line_refusal(res, f"{verb}: ", str(notes), "not an MCAP file")
    assert snapshot(tmp_path) == before          # no rewrite, no .orig, no metadata.yaml


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_a_directory_without_bag_or_with_fake_mcap_is_refused(tmp_path, verb):
    plain = tmp_path / "plain"
    plain.mkdir()
    shutil.copyfile(REPO / "README.md", plain / "README.md")
    fake = tmp_path / "fake"
    fake.mkdir()
    shutil.copyfile(REPO / "README.md", fake / "fake_0.mcap")
    before = snapshot(tmp_path)
    res = Result(verb, str(plain), *VERBS[verb])
    assert_one_line_refusal(res, str(plain), "no .mcap file")
    res = Result(verb, str(fake), *VERBS[verb])
    assert_one_line_refusal(res, "fake_0.mcap", "not an MCAP file")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("rate", ["-1", "-0.5", "nan", "inf", "fast"])
def test_play_refuses_a_rate_that_is_no_speed_factor(tmp_path, rate):
    bag = tmp_path / "bag"
    write_bag(bag, 3)
    res = Result("play", str(bag), "--rate", rate)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert "--rate" in res.stderr.strip().splitlines()[-1] and "play: published" not in res.stdout


def test_info_of_a_resumed_job_lists_every_part(tmp_path):
    job = tmp_path / "job"
    write_bag(job, 5)
    write_bag(job / "resume_1", 7)
    write_bag(job / "resume_2", 40)
    for name in ("resume_10", "resume_3"):      # natural order of the part numbers
        write_bag(job / name, 2)
    last = job / "resume_10" / "resume_10.mcap"
    last.write_bytes(last.read_bytes()[:-200])   # its recorder killed: no footer
    res = Result("info", str(job))
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("Parts:"))
    parts = [line[19:] for line in lines[start:]]
    assert parts[0].startswith("./ | Messages: 5 |") and parts[0].endswith("| complete"), parts
    assert [p.split(" | ")[0] for p in parts[1:5]] == ["resume_1/", "resume_2/", "resume_3/", "resume_10/"]
    assert parts[1].startswith("resume_1/ | Messages: 7 |") and parts[1].endswith("complete")
    assert parts[2].startswith("resume_2/ | Messages: 40 |") and parts[2].endswith("complete")
    assert "INCOMPLETE" in parts[4] and f"msg-tools reindex {job / 'resume_10'}" in parts[4], parts[4]
    assert parts[5].startswith("4 of 5 parts complete"), parts[5]
    # the top-level report itself is that of the first part
    assert any(line.startswith("Messages:") and line.split()[-1] == "5" for line in lines[:start])


def test_info_of_a_plain_bag_has_no_parts_section(tmp_path):
    write_bag(tmp_path / "bag", 3)
    res = Result("info", str(tmp_path / "bag"))
    assert res.returncode == 0 and "Parts:" not in res.stdout and "Status:            complete" in res.stdout


@pytest.mark.process
def test_the_console_script_gives_one_line_not_a_traceback(tmp_path):
    """The same refusal through a real process (what a user sees in a terminal)."""
    res = run_cli({**os.environ}, "play", str(tmp_path / "nonexist"))
    assert_one_line_refusal(res, "play: ", "no such bag")


@pytest.mark.process
def test_a_reader_that_stops_early_ends_the_tool_quietly(tmp_path):
    """``msg-tools afm-info FILE | head -0``: the reader is gone before the tool writes; no traceback, the status
    of a shell tool ended by SIGPIPE (128 + 13)."""
    import subprocess

    import numpy as np

    from msg_tools_helpers import cli_cmd
    np.save(tmp_path / "grid.npy", np.zeros((8, 8)))
    tool = subprocess.Popen(cli_cmd("afm-info", str(tmp_path / "grid.npy"), "--pixel-nm", "10"), cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    tool.stdout.close()                       # before the tool has imported anything: its first write fails
    err = tool.stderr.read().decode()
    assert tool.wait(timeout=60) == 141 and err == "", err
