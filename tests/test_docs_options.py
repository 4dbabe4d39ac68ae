"""Every option README.md and docs/*.md name for one of our tools is in that tool's ``--help``.

Two checks, read from the Markdown by :mod:`doc_commands`:

* an option named on a command line of a tool (a block, or an inline span such as
  `` `silc-cell --builds K` ``) is in the ``--help`` of that tool (and sub-command: ``msg-tools VERB``,
  ``silc-cell replay``, ``silc-cell ctl``);
* an option named on its own (`` `--max-restarts` ``) is in the ``--help`` of at least one of the tools,
  unless the span belongs to another program (:data:`FOREIGN`).

The tools' ``main`` run in this process from this checkout (what the console scripts call), so a
renamed or removed option fails here with the file and line that still name it.
"""
from __future__ import annotations

import contextlib
import functools
import importlib
import io
import re
import sys

import pytest

from doc_commands import DOCS, ENTRY_POINTS, FENCE, REPO, SPAN, TOOLS, tool_invocations

# spans whose first word is another program: their options are that program's
FOREIGN = ("pytest", "pip", "python", "python3", "ros2", "make", "git", "colcon", "lint-imports", "ruff",
           "duplicates", "pytest-xdist", "ssh", "ip", "taskset", "nice", "perf")
_OPTION_ALONE = re.compile(r"^(?P<opt>--[a-z][a-z0-9-]*)(?:[ =].*)?$")
# ros2cli options that docs/msg_tools.md names as NOT implemented by msg-tools
ROS2CLI_ONLY = {"--no-daemon", "--spin-time", "--stdin", "--yaml-file"}


def script_options() -> str:
    """The options the scripts of benchmarks/ declare (``add_argument("--x"``): docs name them too."""
    return "\n".join(re.findall(r"add_argument\(\s*(\"--[a-z][a-z0-9-]*\")",
                                "\n".join(p.read_text() for p in (REPO / "benchmarks").glob("*.py"))))


@functools.lru_cache(maxsize=None)
def help_text(tool: str, sub: str = "") -> str:
    """``tool [sub] --help`` (stdout) of the entry point's ``main`` from this checkout, in this process."""
    main = importlib.import_module(ENTRY_POINTS[tool]).main
    args = [sub, "--help"] if sub else ["--help"]
    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = [tool, *args]                 # the nodes read sys.argv (their ROS arguments) themselves
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(args)
            except SystemExit as exc:
                code = exc.code
    finally:
        sys.argv = argv
    assert code in (0, None), f"`{tool} {sub} --help` exited {code}: {err.getvalue()[-2000:]}"
    return out.getvalue()


def in_help(option: str, text: str) -> bool:
    return re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", text) is not None


def _invocations():
    return [inv for path in DOCS for inv in tool_invocations(path) if inv.options]


def test_the_docs_name_tools_with_options():
    """The reader below finds what it should (a parser that finds nothing would pass everything)."""
    found = _invocations()
    tools = {inv.tool for inv in found}
    assert {"silc-sim", "silc-cell", "msg-tools", "silc-rmc"} <= tools, tools
    assert len(found) > 50, len(found)


@pytest.mark.parametrize("tool", TOOLS)
def test_every_option_named_for_a_tool_is_in_its_help(tool):
    missing = []
    for inv in _invocations():
        if inv.tool != tool:
            continue
        text = help_text(inv.tool, inv.sub)
        for option in inv.options:
            if not in_help(option, text):
                missing.append(f"{inv.where}: `{inv.tool}{' ' + inv.sub if inv.sub else ''} {option}` is not in "
                               f"its --help (in: {inv.text[:90]})")
    assert not missing, "options the docs name that the tool does not have:\n" + "\n".join(missing)


def test_every_option_named_alone_is_an_option_of_some_tool():
    every_help = "\n".join(help_text(tool) for tool in TOOLS)
    verbs = re.findall(r"^    (\w[\w-]*)\s", help_text("msg-tools"), re.M)
    every_help += "\n".join(help_text("msg-tools", verb) for verb in verbs)
    every_help += "\n".join(help_text("silc-cell", sub) for sub in ("replay", "ctl"))
    every_help += script_options().replace('"', " ")
    missing = []
    for path in DOCS:
        text = FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), path.read_text(encoding="utf-8"))
        for span in SPAN.finditer(text):
            code = span["code"].strip()
            match = _OPTION_ALONE.match(code)
            if not match:
                continue
            before = text[max(0, span.start() - 40):span.start()].split()
            if (before and before[-1].strip("`(") in FOREIGN) or match["opt"] in ROS2CLI_ONLY:
                continue
            if not in_help(match["opt"], every_help):
                line = text[:span.start()].count("\n") + 1
                missing.append(f"{path.relative_to(REPO)}:{line}: `{match['opt']}` is in no tool's --help")
    assert not missing, "options the docs name that no tool has:\n" + "\n".join(missing)


def test_every_markdown_table_has_one_separator_cell_per_column():
    wrong = []
    for path in DOCS:
        lines = path.read_text(encoding="utf-8").splitlines()
        for i in range(1, len(lines)):
            if re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", lines[i].strip()) and lines[i - 1].strip().startswith("|"):
                head, separator = lines[i - 1].strip().count("|"), lines[i].strip().count("|")
                if head != separator:
                    wrong.append(f"{path.relative_to(REPO)}:{i + 1}: {separator - 1} separator cells "
                                 f"for {head - 1} columns")
    assert not wrong, "\n".join(wrong)
