"""The code blocks of the documentation, and the commands in them.

A fenced block's info string is its language, then tags (GitHub colours the block by the first
word and ignores the rest):

- ``bash`` / ``sh`` / ``shell``: run, top to bottom, as one ``bash -euo pipefail`` script;
- ``console``: a transcript; every ``$ command`` runs, and each line shown under it must appear
  in what the command prints, in that order (``...`` skips lines; blanks and times are not
  compared, see :func:`normalise`);
- ``python``: run as a script;
- ``toml``: a campaign file; it must parse, with keys the campaign parser takes;

and the tags that stop a block from running:

- ``long``: too long for the test suite, interactive (a viewer), or in need of what CI lacks
  (the network, ``../shared``); its commands are still checked (:mod:`test_docs`);
- ``synopsis``: a usage form (``[--option VALUE]``, placeholders), checked the same way;
- ``fragment`` (Python): a piece of a file shown as an edit; it must compile.

A block without a language (diagrams, file trees, output) is not code.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SHELL_LANGUAGES = ("bash", "sh", "shell")
KNOWN_LANGUAGES = (*SHELL_LANGUAGES, "console", "python", "toml", "")
NOT_RUN_TAGS = ("long", "synopsis", "fragment")
KNOWN_TAGS = NOT_RUN_TAGS
SEPARATORS = ("|", "||", "&&", ";", "&")
_FENCE = re.compile(r"^(?P<indent> {0,3})(?P<fence>`{3,}|~{3,})(?P<info>.*)$")
_HEREDOC = re.compile(r"<<-?\s*['\"]?(?P<word>[A-Za-z_]\w*)['\"]?")


def documentation_files() -> list[Path]:
    """Every documentation file whose blocks the docs test runs, in the order it runs them."""
    docs = sorted((REPO / "docs").rglob("*.md"))
    return [REPO / "README.md", *docs, REPO / "campaigns" / "README.md"]


@dataclass(frozen=True)
class Block:
    """One fenced code block: where it is, its language and tags, and its text."""

    path: Path
    line: int  # 1-based line of the opening fence
    language: str
    tags: tuple[str, ...]
    text: str

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(REPO)}:{self.line}"

    @property
    def runs(self) -> bool:
        return not any(tag in NOT_RUN_TAGS for tag in self.tags)


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of a Markdown file, in order (a fence closes on the same character,
    at least as long, with nothing after it)."""
    found: list[Block] = []
    lines = path.read_text().splitlines()
    i = 0
    while i < len(lines):
        opening = _FENCE.match(lines[i])
        if opening is None:
            i += 1
            continue
        fence = opening["fence"]
        words = opening["info"].strip().split()
        body: list[str] = []
        j = i + 1
        while j < len(lines):
            closing = _FENCE.match(lines[j])
            if (
                closing is not None
                and closing["fence"][0] == fence[0]
                and len(closing["fence"]) >= len(fence)
                and not closing["info"].strip()
            ):
                break
            body.append(lines[j])
            j += 1
        language = words[0].lower() if words else ""
        found.append(Block(path, i + 1, language, tuple(words[1:]), "\n".join(body) + "\n"))
        i = j + 1
    return found


def shell_commands(text: str) -> list[list[str]]:
    """The simple commands of a shell block as token lists: ``\\`` continuations joined,
    comments and here-document bodies dropped, pipelines and lists split."""
    commands: list[list[str]] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        while line.endswith("\\") and i + 1 < len(lines):
            i += 1
            line = line[:-1] + " " + lines[i]
        i += 1
        heredoc = _HEREDOC.search(line)
        if heredoc is not None:
            while i < len(lines) and lines[i].strip() != heredoc["word"]:
                i += 1
            i += 1
            line = line[: heredoc.start()]
        tokens = shlex.split(line, comments=True)
        current: list[str] = []
        for token in tokens:
            if token in SEPARATORS:
                if current:
                    commands.append(current)
                current = []
            else:
                current.append(token)
        if current:
            commands.append(current)
    return commands


@dataclass(frozen=True)
class TranscriptStep:
    """One ``$ command`` of a ``console`` block and the lines shown under it."""

    command: str
    expected: tuple[str, ...]


def transcript(text: str) -> list[TranscriptStep]:
    """The steps of a ``console`` block."""
    steps: list[TranscriptStep] = []
    command: str | None = None
    expected: list[str] = []
    for line in text.splitlines():
        if line.startswith("$ "):
            if command is not None:
                steps.append(TranscriptStep(command, tuple(expected)))
            command, expected = line[2:], []
        elif command is not None:
            expected.append(line)
    if command is not None:
        steps.append(TranscriptStep(command, tuple(expected)))
    return steps


_TIME = re.compile(r"\b\d+(\.\d+)?\s?(s|ms|frames/s)\b")


def normalise(line: str) -> str:
    """A line as compared: whitespace runs collapsed, durations (``0.30 s``, ``27 s``, ``5 ms``)
    and rates (``30 frames/s``) replaced by ``<time>``, since they differ from run to run."""
    return " ".join(_TIME.sub("<time>", line).split())


def missing_lines(expected: tuple[str, ...], output: str) -> list[str]:
    """The shown lines that the output lacks, in order (``...`` matches any lines)."""
    actual = [normalise(line) for line in output.splitlines()]
    missing: list[str] = []
    at = 0
    for line in expected:
        wanted = normalise(line)
        if not wanted or wanted == "...":
            continue
        try:
            at = actual.index(wanted, at) + 1
        except ValueError:
            missing.append(line)
    return missing
