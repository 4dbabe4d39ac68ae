"""Every command block of README.md runs and exits 0 (a console block's command whose shown output
ends in ``FAIL: ...`` must exit 1: ``silc-cell replay``'s regression verdict).

The blocks are read from the README itself (:mod:`doc_commands`): ```` ```bash ```` blocks, and the
``$`` lines of console blocks. Each command runs as written, through ``bash``, from the repository root,
with ``.venv/bin`` (this interpreter's) first on ``PATH``, after these rewrites (:func:`rewrite`):

* jobs are short: ``--layers N`` becomes ``--layers 3`` (added to every ``silc-cell``/``silc-sim``
  job that names none), ``--builds K`` at most 2, ``--seeds A-B`` the first two seeds;
* what a job writes goes to a temporary directory: ``out/`` becomes ``<tmp>/out/``;
* ``--foxglove`` serves on a free port, ``msg-tools foxglove`` gets ``--port 0``;
* a console block may be a scenario in several terminals: a command the block shows no output for
  (it runs in another terminal) or that waits for subscribers (``-w N``, ``--wait-for-subscribers N``)
  starts in the background, except the block's last command; the others run in the foreground, in
  order. A background command must then end by itself with 0 (``echo --count``, ``pub --once``),
  except a node or bridge that serves until stopped: it gets SIGINT after the foreground commands and
  must exit 0;
* in a bash block, a command that serves until stopped (``msg-tools foxglove``) gets SIGINT once it is up
  (its first line of output) and must exit 0; the others run one after the other.

Not run here, each for its reason (:data:`NOT_RUN`): ``make test`` (this suite), ``make run`` (its
recipe is checked to be the README's own first cell command, which runs), and the multi-host block
(addresses of other hosts; tests/test_cell_multihost.py runs it in network namespaces).
"""
from __future__ import annotations

import os
import re
import select
import shlex
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from doc_commands import REPO, Block, blocks

pytestmark = pytest.mark.dds
README = REPO / "README.md"
VENV_BIN = Path(sys.executable).parent
SERVERS = ("msg-tools foxglove", "controller_node", "printer_node", "supervisor_node", "msg-tools discovery-server")
NOT_RUN = {
    "make test": "the test suite itself",
    "make run": "its recipe (Makefile) is the README's `silc-cell --test 4 --layers 25 ...` line, run below",
    "10.0.0.": "names other hosts' addresses; tests/test_cell_multihost.py runs the split cell",
    "/mnt/lab/": "waits for a real printer and AFM on the lab's share; the --virtual-lab line runs the same job here",
}
# a command's deadline: generous for a 3-layer job on a loaded 2-core machine, never waited out when it ends
DEADLINE_S = 300


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rewrite(command: str, tmp: Path) -> str:
    """The README's ``command`` as this test runs it (see the module docstring)."""
    text = re.sub(r"(?<![\w./-])out/", f"{tmp}/out/", command)
    text = re.sub(r"--layers \d+", "--layers 3", text)
    text = re.sub(r"--builds (\d+)", lambda m: f"--builds {min(2, int(m[1]))}", text)
    text = re.sub(r"--seeds (\d+)-(\d+)", lambda m: f"--seeds {m[1]}-{min(int(m[2]), int(m[1]) + 1)}", text)
    text = re.sub(r"--foxglove(?! \d)", f"--foxglove {free_port()}", text)
    if re.search(r"\bmsg-tools foxglove\b", text) and "--port" not in text:
        text = re.sub(r"\bmsg-tools foxglove\b", "msg-tools foxglove --port 0", text)
    words = shlex.split(text)
    tool = next((Path(w).name for w in words if not re.fullmatch(r"\w+=.*", w)), "")
    if tool in ("silc-cell", "silc-sim") and "--layers" not in words and "--help" not in words \
            and len(words) > 1 and words[1] not in ("replay", "ctl"):
        text += " --layers 3"
    return text


def not_run(command: str) -> str:
    return next((why for key, why in NOT_RUN.items() if key in command), "")


def serves(command: str) -> bool:
    return any(re.search(rf"(^|/|\s){re.escape(s)}(\s|$)", command) for s in SERVERS) and "--help" not in command


def run_env(ros_env: dict[str, str]) -> dict[str, str]:
    return {**ros_env, "PATH": f"{VENV_BIN}{os.pathsep}{ros_env.get('PATH', '')}"}


def start(command: str, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(["bash", "-c", f"exec {command}" if not command.startswith("TZ=") else command],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def finish(proc: subprocess.Popen, command: str, where: str, expected: int = 0, timeout: float = DEADLINE_S,
           interrupt: bool = False) -> None:
    if interrupt and proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
    try:
        output, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        pytest.fail(f"{where}: `{command}` did not end within {timeout:g} s; its output:\n{output[-3000:]}")
    assert proc.returncode == expected, (f"{where}: `{command}` exited {proc.returncode} (README: {expected}); "
                                         f"its output:\n{output[-3000:]}")


def wait_until_up(proc: subprocess.Popen, command: str, where: str, timeout_s: float = 120) -> None:
    """Until a server printed its first line (it is up), following its output, never a fixed sleep."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"{where}: `{command}` printed nothing within {timeout_s:g} s")
    if not proc.stdout.readline() and proc.poll() is not None:
        pytest.fail(f"{where}: `{command}` ended before serving (exit {proc.returncode})")


def readme_blocks() -> list[Block]:
    return [b for b in blocks(README) if b.commands]


def test_the_readme_shows_command_blocks():
    kinds = [b.kind for b in readme_blocks()]
    assert kinds.count("bash") >= 4 and kinds.count("console") >= 3, kinds


def test_make_run_is_the_cell_command_the_readme_shows():
    recipe = re.search(r"^run: setup\n\t(?P<cmd>.+)$", (REPO / "Makefile").read_text(), re.M)["cmd"]
    recipe = recipe.replace("$(VENV)", ".venv").replace("$(OUT)", "out")
    shown = [c.text for b in readme_blocks() for c in b.commands]
    assert recipe in shown, f"`make run` runs `{recipe}`, which no README block shows"


@pytest.mark.parametrize("block", readme_blocks(), ids=lambda b: b.test_id)
def test_readme_block_runs(block, ros_env, tmp_path):
    env = run_env(ros_env)
    runnable = [c for c in block.commands if not not_run(c.text) and not c.text.startswith("export ")]
    if not runnable:
        pytest.skip(f"{block.where}: " + "; ".join(sorted({not_run(c.text) for c in block.commands} - {""})))
    for line in (c.text for c in block.commands if c.text.startswith("export ")):
        name, _, value = line[len("export "):].partition("=")
        env[name] = value
    started: list[subprocess.Popen] = []

    def launch(text: str) -> subprocess.Popen:
        started.append(start(text, env))
        return started[-1]

    try:
        if block.kind == "bash":
            for command in runnable:
                text, where = rewrite(command.text, tmp_path), f"README.md:{command.line}"
                proc = launch(text)
                if serves(text):
                    wait_until_up(proc, text, where)
                finish(proc, text, where, interrupt=serves(text))
            return
        background = []
        for i, command in enumerate(runnable):
            text = rewrite(command.text, tmp_path)
            shown = [line for line in command.output if line.strip()]
            waits = re.search(r"(\s-w|--wait-for-subscribers)\s+[1-9]", text) is not None
            if i < len(runnable) - 1 and (waits or not shown):
                background.append((launch(text), text, command))
                continue
            finish(launch(text), text, f"README.md:{command.line}", 1 if shown and shown[-1].startswith("FAIL:") else 0)
        for proc, text, command in background:
            finish(proc, text, f"README.md:{command.line}", interrupt=serves(text))
    finally:
        for proc in started:             # a failed step leaves nothing running
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.communicate()
