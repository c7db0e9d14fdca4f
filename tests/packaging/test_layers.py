"""Imports point downwards (shared/design/ARCHITECTURE.md, Layers), checked on the source."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "workbench"


def _imported(path: Path) -> set[str]:
    """Every module a file imports, at the top or inside a function."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


def _offenders(folder: str, forbidden: str) -> list[str]:
    return sorted(
        f"{path.relative_to(PACKAGE.parent)} imports {name}"
        for path in (PACKAGE / folder).rglob("*.py")
        for name in _imported(path)
        if name == forbidden or name.startswith(forbidden + ".")
    )


@pytest.mark.parametrize(
    ("folder", "forbidden"),
    [
        ("sim", "workbench.evaluation"),  # onsets, roles: workbench.contract
        ("evaluation", "workbench.io"),
        ("scoring", "workbench.io"),  # score's unit of work reads the log: pipeline/score/
        ("io", "workbench.evaluation"),
    ],
)
def test_a_layer_does_not_import_one_beside_or_above_it(folder: str, forbidden: str) -> None:
    assert _offenders(folder, forbidden) == []


def test_the_contract_imports_only_numpy_and_the_standard_library() -> None:
    imported = {name.split(".")[0] for name in _imported(PACKAGE / "contract.py")}
    assert imported <= {"__future__", "re", "numpy"}
