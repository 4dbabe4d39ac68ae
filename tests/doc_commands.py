"""The command lines that README.md and docs/*.md show, read from the Markdown (for the two doc tests).

* :func:`blocks`: the fenced blocks of a file: ```` ```bash ```` blocks (every line a command, ``\\``
  continuations joined, ``#`` comments dropped) and console blocks (```` ``` ```` or ```` ```console ````)
  whose commands are the ``$ `` lines, each with the output the block shows after it.
* :func:`tool_invocations`: every place a file names one of our tools with options, in those blocks
  and in inline code spans (`` `silc-cell --builds K` ``): tool, sub-command, the ``--options``.
"""
from __future__ import annotations

import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
# the installed entry points (setup.py console_scripts: name -> module) and the sub-commands whose --help is their own
ENTRY_POINTS = dict(re.findall(r'"([\w-]+) = ([\w.]+):main"', (REPO / "setup.py").read_text()))
TOOLS = tuple(ENTRY_POINTS)
SUBCOMMANDS = {"silc-cell": ("replay", "ctl"), "msg-tools": "*"}
SEPARATORS = {"|", "||", "&&", ";", "&", ">", ">>", "2>", "<"}

FENCE = re.compile(r"^```(?P<lang>[\w-]*)[^\n]*\n(?P<body>.*?)^```", re.S | re.M)
SPAN = re.compile(r"(?<!`)`(?P<code>[^`\n]+(?:\n[^`\n]+)*)`(?!`)")
_OPTION = re.compile(r"^\[?\(?(?P<opt>--[a-z][a-z0-9-]*)(?:[=\]\)|,].*)?$")


@dataclass
class Command:
    """One command line of a block: the text as shown, the output the block shows after it, its line."""

    text: str
    output: list[str] = field(default_factory=list)
    line: int = 0


@dataclass
class Block:
    """A fenced block with its commands (``kind``: ``bash`` or ``console``)."""

    path: Path
    line: int
    kind: str
    commands: list[Command]
    section: str = ""
    index: int = 1

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(REPO)}:{self.line}"

    @property
    def test_id(self) -> str:
        """``README.md#running-a-real-cell-1``: the block's section and its place there (a test id that stays
        put when lines are added above it)."""
        return f"{self.path.relative_to(REPO)}#{self.section or 'top'}-{self.index}"


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _join_continuations(lines: list[tuple[int, str]]) -> list[tuple[int, str]]:
    joined: list[tuple[int, str]] = []
    pending: tuple[int, str] | None = None
    for number, line in lines:
        if pending is not None:
            number, line = pending[0], pending[1] + " " + line.strip()
            pending = None
        if line.rstrip().endswith("\\"):
            pending = (number, line.rstrip()[:-1].rstrip())
            continue
        joined.append((number, line))
    if pending is not None:
        joined.append(pending)
    return joined


def strip_comment(text: str) -> str:
    """``text`` without a trailing shell comment (a ``#`` outside quotes that starts a word)."""
    quote = ""
    for i, char in enumerate(text):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char == "#" and (i == 0 or text[i - 1].isspace()):
            return text[:i].rstrip()
    return text.rstrip()


def blocks(path: Path) -> list[Block]:
    """The bash and console blocks of ``path`` (see the module docstring); other fences are skipped."""
    text = path.read_text(encoding="utf-8")
    found = []
    in_section: dict[str, int] = {}
    prose = FENCE.sub(lambda m: "\n" * m[0].count("\n"), text)       # a shell comment is no heading
    headings = [(n, _slug(line.lstrip("#"))) for n, line in enumerate(prose.splitlines(), start=1)
                if re.match(r"#{1,6} ", line)]
    for match in FENCE.finditer(text):
        lang, body = match["lang"], match["body"]
        first = text[:match.start("body")].count("\n") + 1
        section = next((slug for n, slug in reversed(headings) if n < first), "")
        lines = list(enumerate(body.splitlines(), start=first))
        if lang == "bash":
            commands = [Command(strip_comment(line), [], n) for n, line in _join_continuations(lines)
                        if strip_comment(line)]
            in_section[section] = in_section.get(section, 0) + 1
            found.append(Block(path, first - 1, "bash", commands, section, in_section[section]))
        elif lang in ("", "console", "shell") and any(line.startswith("$ ") for _, line in lines):
            commands: list[Command] = []
            pending: list[tuple[int, str]] = []
            for n, line in lines:
                if line.startswith("$ ") or (pending and pending[-1][1].rstrip().endswith("\\")):
                    pending.append((n, line[2:] if line.startswith("$ ") else line))
                    if not line.rstrip().endswith("\\"):
                        (number, joined), = _join_continuations(pending)
                        commands.append(Command(strip_comment(joined), [], number))
                        pending = []
                elif commands:
                    commands[-1].output.append(line)
            in_section[section] = in_section.get(section, 0) + 1
            found.append(Block(path, first - 1, "console", commands, section, in_section[section]))
    return found


@dataclass(frozen=True)
class Invocation:
    """A tool named with options somewhere in the docs (``sub``: its sub-command, ``""`` for none)."""

    tool: str
    sub: str
    options: tuple[str, ...]
    where: str
    text: str


def _words(text: str) -> list[str]:
    try:
        return shlex.split(text, comments=False)
    except ValueError:            # an unbalanced quote in a prose span: plain words are good enough
        return text.split()


def invocations_in(text: str, where: str) -> list[Invocation]:
    """Every tool of :data:`TOOLS` named in the command ``text``, with the ``--options`` after it.

    The options of a tool are the words after it up to a shell separator, the next tool, or
    ``--ros-args`` (what follows belongs to the ROS client library). ``[--opt X]``, ``--opt=X`` and
    ``--a|--b`` count as the options they name.
    """
    words = _words(strip_comment(text))
    found = []
    i = 0
    while i < len(words):
        tool = Path(words[i]).name
        if tool not in TOOLS:
            i += 1
            continue
        sub = ""
        j = i + 1
        subs = SUBCOMMANDS.get(tool, ())
        if j < len(words) and re.fullmatch(r"[a-z][a-z-]*", words[j]) and (subs == "*" or words[j] in subs):
            sub, j = words[j], j + 1
        options = []
        while j < len(words) and words[j] not in SEPARATORS and Path(words[j]).name not in TOOLS:
            if words[j] == "--ros-args":
                break
            for part in words[j].split("|"):
                match = _OPTION.match(part)
                if match and match["opt"] != "--help":
                    options.append(match["opt"])
            j += 1
        found.append(Invocation(tool, sub, tuple(dict.fromkeys(options)), where, " ".join(words[i:j])))
        i = j
    return found


def tool_invocations(path: Path) -> list[Invocation]:
    """Every invocation of one of our tools in ``path``: in its blocks and in its inline code spans."""
    found = []
    for block in blocks(path):
        for command in block.commands:
            found += invocations_in(command.text, f"{path.relative_to(REPO)}:{command.line}")
    text = FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), path.read_text(encoding="utf-8"))
    for span in SPAN.finditer(text):
        line = text[:span.start()].count("\n") + 1
        found += invocations_in(span["code"].replace("\n", " "), f"{path.relative_to(REPO)}:{line}")
    return found
