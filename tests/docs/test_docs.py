"""The documentation stays true: its commands run, and what it names exists.

Every code block of README.md, docs/**/*.md and campaigns/README.md is taken from the file
(:mod:`tests.docs.doc_blocks` says how a block is marked). Each file's runnable blocks run in
order in a workspace of their own, a temporary folder holding small copies of the sample logs
(:mod:`tests.docs.small_samples`) as ``sample_logs/`` and links to ``campaigns/``,
``scripts/`` and ``bench/``, so the commands run as written, on fewer frames; a block that
fails is reported with its file, line, command and output, after the file's other blocks ran.

Every command of every block, run or not, is checked too: a ``workbench`` command must name an
existing command with options it has (and its ``--help`` must work); a script it runs must exist
and know the options given; a file of the repository it names must exist. Links and the repository
paths quoted in the text must exist, and the campaign keys table must list the keys the
parser takes.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from tests.docs.doc_blocks import (
    KNOWN_LANGUAGES,
    KNOWN_TAGS,
    REPO,
    SHELL_LANGUAGES,
    Block,
    blocks,
    documentation_files,
    missing_lines,
    shell_commands,
    transcript,
)
from tests.docs.small_samples import write_small_samples
from workbench.cli.main import app

DOCS = documentation_files()
BLOCK_TIMEOUT_S = 300
LINKED_FOLDERS = ("campaigns", "scripts", "bench")  # read by the commands, never written
OUTPUT_OPTIONS = ("--out", "-o", "--save")
HYPOTHETICAL = ("my_",)  # the files a how-to asks the reader to write (my_scorer.py)
# what the commands write (git-ignored): present in a working checkout, never in a clone, so a
# path under them is not a repository file either way
OUTPUT_FOLDERS = ("out", "demo_out", "bench_out")
_ROOT = typer.main.get_command(app)


def _id(path: Path) -> str:
    return str(path.relative_to(REPO))


def _every_block() -> list[Block]:
    return [block for doc in DOCS for block in blocks(doc)]


# -- running the blocks -------------------------------------------------------------------------


@pytest.fixture(scope="session")
def small_samples(tmp_path_factory) -> Path:
    return write_small_samples(tmp_path_factory.mktemp("small-samples"))


def _workspace(root: Path, samples: Path) -> Path:
    """A user's folder: the small sample logs, the read-only repository folders the commands
    read, the environment's ``.venv``, and ``../shared`` where the checkout has it."""
    shutil.copytree(samples, root / "sample_logs")
    for name in LINKED_FOLDERS:
        (root / name).symlink_to(REPO / name)
    (root / ".venv").symlink_to(Path(sys.prefix))
    shared = REPO.parent / "shared"
    if shared.is_dir() and not (root.parent / "shared").exists():
        (root.parent / "shared").symlink_to(shared)
    return root


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.update(OMP_NUM_THREADS="1", COLUMNS="200", NO_COLOR="1", TERM="dumb")
    return env


def _bash(script: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", "-euo", "pipefail", "-x", "-c", script],
        cwd=cwd,
        env=_environment(),
        capture_output=True,
        text=True,
        timeout=BLOCK_TIMEOUT_S,
    )


def _tail(text: str, lines: int = 40) -> str:
    return "\n".join(text.splitlines()[-lines:])


def _run_block(block: Block, ws: Path) -> str | None:
    """Run one block in the workspace; the failure as text, or None."""
    if block.language in SHELL_LANGUAGES:
        done = _bash(block.text, ws)
        if done.returncode != 0:
            return f"exit {done.returncode}\n{_tail(done.stdout)}\n{_tail(done.stderr)}"
    elif block.language == "console":
        for step in transcript(block.text):
            done = _bash(step.command, ws)
            output = done.stdout + done.stderr
            if done.returncode != 0:
                return f"$ {step.command}: exit {done.returncode}\n{_tail(output)}"
            missing = missing_lines(step.expected, done.stdout + "\n" + done.stderr)
            if missing:
                shown = "\n".join(missing)
                return f"$ {step.command}: the output lacks\n{shown}\n-- it printed:\n{output}"
    elif block.language == "python":
        script = ws / f".block-{block.line}.py"
        script.write_text(block.text)
        done = subprocess.run(
            [sys.executable, script.name],
            cwd=ws,
            env=_environment(),
            capture_output=True,
            text=True,
            timeout=BLOCK_TIMEOUT_S,
        )
        if done.returncode != 0:
            return f"exit {done.returncode}\n{_tail(done.stdout)}\n{_tail(done.stderr)}"
    elif block.language == "toml":
        return _campaign_block_problem(block)
    return None


def _campaign_block_problem(block: Block) -> str | None:
    """A TOML block is a campaign: valid TOML whose keys, at the top and in every ``[[runs]]``
    table, are keys the parser takes (the expansion of the README's example is
    tests/sim/test_simulate.py's)."""
    from workbench.sim.campaign import CAMPAIGN_KEYS

    try:
        data = tomllib.loads(block.text)
    except tomllib.TOMLDecodeError as error:
        return f"not valid TOML: {error}"
    tables = [{k: v for k, v in data.items() if k != "runs"}, *data.get("runs", [])]
    unknown = sorted({key for table in tables for key in table} - set(CAMPAIGN_KEYS))
    return f"unknown campaign key(s) {', '.join(unknown)}" if unknown else None


@pytest.mark.parametrize("doc", DOCS, ids=_id)
def test_the_documented_blocks_run(doc, small_samples, tmp_path):
    ws = _workspace(tmp_path / "ws", small_samples)
    failures = []
    for block in blocks(doc):
        if block.language == "python" and "fragment" in block.tags:
            try:
                compile(block.text, block.where, "exec")
            except SyntaxError as error:
                failures.append(f"{block.where}: does not compile: {error}")
            continue
        if not block.runs:
            continue
        problem = _run_block(block, ws)
        if problem is not None:
            failures.append(f"{block.where} ({block.language}):\n{problem}")
    assert not failures, "\n\n".join(failures)


# -- the commands of every block ---------------------------------------------------------------


def _workbench_command(tokens: list[str]) -> tuple[list[str], list[str], list[str]]:
    """``(command path, options given, option-names the command takes)`` of a ``workbench``
    command line (its first token is the program)."""
    path: list[str] = []
    command = _ROOT
    known = {opt for p in command.params for opt in (*p.opts, *p.secondary_opts)}
    options: list[str] = []
    for raw in tokens[1:]:
        token = raw.strip("[]")
        if token.startswith("-"):
            options.append(token.split("=", 1)[0])
            continue
        children = getattr(command, "commands", {})
        if not options and token in children:
            path.append(token)
            command = children[token]
            known |= {opt for p in command.params for opt in (*p.opts, *p.secondary_opts)}
    return path, options, sorted(known | {"--help"})


def _outputs(tokens: list[str]) -> set[int]:
    """Indexes of the tokens that name an output (after ``--out``, ``>``, ...)."""
    return {i + 1 for i, t in enumerate(tokens) if t in (*OUTPUT_OPTIONS, ">", ">>", "tee")}


def _repository_path(token: str) -> Path | None:
    """The repository file a token names (its first part is a folder or file of the
    repository), or None."""
    token = token.strip("[]").split("=", 1)[-1]
    if not token or token.startswith(("-", "/", "<")) or any(s in token for s in ("{", "..")):
        return None  # an option, an absolute path, a placeholder or a range (member_00..04)
    if any(part.startswith(HYPOTHETICAL) for part in Path(token).parts):
        return None
    head = Path(token).parts[0] if Path(token).parts else ""
    if head in ("..", ".venv", *OUTPUT_FOLDERS) or not (REPO / head).exists():
        return None
    if "/" not in token and not (REPO / token).is_file():
        return None  # a plain word that happens to be a top-level name
    return Path(token)


def _exists(relative: Path) -> bool:
    text = str(relative)
    if any(c in text for c in "*?"):
        return any(REPO.glob(text))
    return (REPO / text.split("::")[0]).exists()


def _script_problems(tokens: list[str], where: str) -> list[str]:
    """A script run by path or with python: it exists and names the options given."""
    args = tokens[1:] if Path(tokens[0]).name.startswith("python") else tokens
    args = [a for a in args if not a.startswith("-X")] if args else args
    if not args or args[0] == "-c":
        return []
    if args[0] == "-m":
        import importlib.util

        found = importlib.util.find_spec(args[1]) is not None
        return [] if found else [f"{where}: no module {args[1]}"]
    script = REPO / args[0]
    if not script.is_file():
        return [f"{where}: {args[0]} is not a file of the repository"]
    source = script.read_text()
    return [
        f"{where}: {args[0]} does not know {option}"
        for option in (a.split("=", 1)[0] for a in args[1:] if a.startswith("--"))
        if option not in source
    ]


def _command_problems(block: Block, tokens: list[str], helped: set[str]) -> list[str]:
    where = f"{block.where} `{' '.join(tokens)}`"
    program = Path(tokens[0]).name
    problems: list[str] = []
    if program == "workbench":
        path, options, known = _workbench_command(tokens)
        unknown = sorted(set(options) - set(known))
        if unknown:
            problems.append(f"{where}: workbench {' '.join(path)} has no {', '.join(unknown)}")
        key = " ".join(path)
        if key not in helped:
            helped.add(key)
            result = CliRunner().invoke(app, [*path, "--help"])
            if result.exit_code != 0:
                problems.append(f"{where}: `workbench {key} --help` failed: {result.output}")
    elif program.startswith("python") or tokens[0].startswith(("scripts/", "bench/", ".ci/")):
        problems += _script_problems(tokens, where)
    outputs = _outputs(tokens)
    for i, token in enumerate(tokens):
        named = _repository_path(token)
        if i not in outputs and named is not None and not _exists(named):
            problems.append(f"{where}: {named} is not in the repository")
    return problems


def test_every_documented_command_exists_with_its_options():
    """Run or not (``long``, ``synopsis``), each command names what exists."""
    problems: list[str] = []
    helped: set[str] = set()
    for block in _every_block():
        unknown_tags = set(block.tags) - set(KNOWN_TAGS)
        if unknown_tags:
            problems.append(f"{block.where}: unknown tag(s) {', '.join(sorted(unknown_tags))}")
        if block.language not in KNOWN_LANGUAGES:
            problems.append(
                f"{block.where}: a '{block.language}' block, which the docs test does not know "
                f"({', '.join(KNOWN_LANGUAGES[:-1])}, or none for text)"
            )
        if block.language in SHELL_LANGUAGES:
            commands = shell_commands(block.text)
        elif block.language == "console":
            commands = [c for s in transcript(block.text) for c in shell_commands(s.command)]
        else:
            continue
        for tokens in commands:
            problems += _command_problems(block, tokens, helped)
    assert not problems, "\n".join(problems)


# -- what the text names ------------------------------------------------------------------------

_LINK = re.compile(r"\]\((?P<target>[^)\s]+)\)")
_QUOTED = re.compile(r"`(?P<path>[\w./-]+(?:::[\w\[\]-]+)?)`")
# the design notes of the project's sessions live outside the repository: docs must stand alone
_OUTSIDE = re.compile(
    r"(?<![\w.])shared/design|\b(ARCHITECTURE|PROTOCOL|STYLE|PERFORMANCE-NOTES|PHYSICS-NOTES)\.md"
)


def _prose(doc: Path) -> list[tuple[int, str]]:
    """The lines of a Markdown file outside its code blocks, numbered from 1."""
    inside: set[int] = set()
    for block in blocks(doc):
        inside.update(range(block.line, block.line + block.text.count("\n") + 2))
    lines = doc.read_text().splitlines()
    return [(n, line) for n, line in enumerate(lines, 1) if n not in inside]


@pytest.mark.parametrize("doc", DOCS, ids=_id)
def test_links_and_quoted_paths_exist(doc):
    problems: list[str] = []
    for n, line in _prose(doc):
        where = f"{_id(doc)}:{n}"
        for link in _LINK.finditer(line):
            target = link["target"].split("#", 1)[0]
            if target and "://" not in target and not (doc.parent / target).exists():
                problems.append(f"{where}: link to {target}, which does not exist")
        for quoted in _QUOTED.finditer(line):
            named = _repository_path(quoted["path"])
            if named is not None and not _exists(named):
                problems.append(f"{where}: `{quoted['path']}` is not in the repository")
        outside = _OUTSIDE.search(line)
        if outside is not None:
            problems.append(f"{where}: names {outside[0]}, which is not in the repository")
    assert not problems, "\n".join(problems)


def test_the_campaign_keys_table_lists_every_key_the_parser_takes():
    from workbench.sim.campaign import CAMPAIGN_KEYS

    text = (REPO / "campaigns" / "README.md").read_text()
    documented = set(re.findall(r"^\| `(\w+)` \|", text, flags=re.MULTILINE))
    assert documented == set(CAMPAIGN_KEYS)


def test_the_shipped_campaigns_parse():
    from workbench.sim.campaign import load_campaign

    for path in sorted((REPO / "campaigns").glob("*.toml")):
        assert load_campaign(path), path
