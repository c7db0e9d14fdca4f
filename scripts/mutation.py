"""Mutation testing of the evaluation core (``make mutation``, docs/testing.md).

    .venv/bin/python scripts/mutation.py            # fresh run, then the scores
    .venv/bin/python scripts/mutation.py --resume   # keep mutants/ (re-tests changed code only)
    .venv/bin/python scripts/mutation.py --score    # only the scores of the last run
    .venv/bin/python scripts/mutation.py --resume 'workbench.evaluation.metrics.*'  # re-test some

The modules and the tests are ``[tool.mutmut]`` in pyproject.toml. mutmut is run with its
string-literal mutator switched off: the string literals of the evaluation core are error
messages, column names (a mutated name fails at once with a missing column) and keys, so their
mutants only measure whether a test reads messages. Everything else mutmut mutates (operators,
comparisons, numbers, booleans, dropped arguments, ``None`` assignments) is counted.

The last line printed is ``mutation score: K killed of N (P %)``; N leaves out the mutants that
no test reaches as well as nothing else: they count as survivors.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "mutants"
# mutmut's exit codes of a mutant's test run (mutmut.stats.status_by_exit_code)
KILLED_CODES = {1, 3, 36, -24, 24, 152, 255}  # a failing test, or a timeout (an endless loop)
SURVIVED_CODES = {0}
NO_TEST_CODES = {5, 33}


def _fastest_tests_first() -> None:
    """Run each mutant's tests in order of their measured duration: with pytest's ``-x`` (which
    mutmut passes) a killed mutant then costs its quickest failing test, not a random one."""
    from mutmut.runners.harness import PytestRunner
    from mutmut.state import state

    regular_run = PytestRunner._pytest_args_regular_run

    def ordered(self: PytestRunner, tests: Iterable[str]) -> list[str]:
        durations = state().duration_by_test
        return regular_run(self, sorted(tests, key=lambda t: (durations.get(t, 0.0), t)))

    PytestRunner._pytest_args_regular_run = ordered


def run_mutmut(max_children: int | None, names: list[str]) -> None:
    """``mutmut run`` in this process, without string-literal mutations."""
    from mutmut.mutation import mutators

    mutators.mutation_operators[:] = [
        (node, op) for node, op in mutators.mutation_operators if op is not mutators.operator_string
    ]
    _fastest_tests_first()
    # tests/conftest.py imports torch in a session fixture, i.e. once per mutant run (~3 s);
    # imported here, before mutmut forks its server, every run inherits it. Importing starts
    # no thread, so the forks stay safe (polars, which does start threads, is not used here).
    import torch  # noqa: F401
    from mutmut.__main__ import cli

    args = ["run", *([f"--max-children={max_children}"] if max_children else []), *names]
    try:
        cli(args, standalone_mode=False)
    except SystemExit as stop:
        if stop.code not in (0, None):
            raise


def _status(code: int | None) -> str:
    if code in KILLED_CODES:
        return "killed"
    if code in SURVIVED_CODES:
        return "survived"
    if code in NO_TEST_CODES:
        return "no tests"
    if code is None:
        return "not checked"
    return "suspicious"


def collect(mutants: Path = MUTANTS) -> dict[str, Counter[str]]:
    """Per mutated module (path relative to the repo): how many mutants of each status."""
    per_module: dict[str, Counter[str]] = {}
    for meta in sorted(mutants.rglob("*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        module = str(meta.relative_to(mutants))[: -len(".meta")]
        per_module[module] = Counter(_status(code) for code in codes.values())
    return per_module


def survivors(mutants: Path = MUTANTS) -> list[str]:
    """``name: status`` of each mutant that no test killed (see it with ``mutmut show NAME``)."""
    lines = []
    for meta in sorted(mutants.rglob("*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        statuses = ((name, _status(code)) for name, code in codes.items())
        lines += [f"{name}: {status}" for name, status in statuses if status != "killed"]
    return lines


def report(per_module: dict[str, Counter[str]]) -> str:
    """The table per module and the closing score line."""
    lines = [f"{'module':45s} {'killed':>6s} {'of':>4s} {'score':>7s}  other"]
    killed = total = 0
    for module, counts in per_module.items():
        n = sum(counts.values())
        k = counts["killed"]
        other = ", ".join(f"{v} {s}" for s, v in sorted(counts.items()) if s != "killed")
        lines.append(f"{module:45s} {k:6d} {n:4d} {100 * k / max(n, 1):6.1f} %  {other}")
        killed, total = killed + k, total + n
    score = 100 * killed / max(total, 1)
    lines.append(f"mutation score: {killed} killed of {total} ({score:.1f} %)")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resume", action="store_true", help="keep mutants/ from the last run")
    parser.add_argument("--score", action="store_true", help="only print the last run's scores")
    parser.add_argument("--survivors", action="store_true", help="list the mutants not killed")
    parser.add_argument("--max-children", type=int, default=None, help="parallel mutant runs")
    parser.add_argument(
        "names", nargs="*", help="only these mutants (globs, e.g. 'workbench.evaluation.metrics.*')"
    )
    args = parser.parse_args()
    os.chdir(ROOT)  # mutmut reads pyproject.toml and writes mutants/ in the working directory
    if not (args.score or args.survivors):
        if not args.resume:
            shutil.rmtree(MUTANTS, ignore_errors=True)
        run_mutmut(args.max_children, args.names)
    if not any(MUTANTS.rglob("*.py.meta")):
        sys.exit("no mutation results in mutants/: run `make mutation` first")
    if args.survivors:
        print("\n".join(survivors()))
    print(report(collect()))


if __name__ == "__main__":
    main()
