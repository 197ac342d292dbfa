"""The layer rules of docs/architecture.md that import-linter cannot check."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = (
    "app",
    "protocol",
    "server",
    "client",
    "kinematics",
    "memory",
    "intent",
    "experiments",
    "mobile",
)


def _function_imports(path: Path) -> list[tuple[int, str]]:
    """(line, source) of every import inside a function body, outside ``if TYPE_CHECKING``."""
    tree = ast.parse(path.read_text(), str(path))
    lines = path.read_text().splitlines()
    found: list[tuple[int, str]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            inside = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if inside and isinstance(child, ast.Import | ast.ImportFrom):
                found.append((child.lineno, lines[child.lineno - 1].strip()))
            visit(child, inside)

    visit(tree, False)
    return found


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_inside_functions_are_optional_dependencies_only(package: str) -> None:
    """An import in a function body hides a dependency; only an optional one may (and its line
    says so: ``# optional: ...``)."""
    bad = [
        f"{path.relative_to(ROOT)}:{line}: {src}"
        for path in sorted((ROOT / package).rglob("*.py"))
        for line, src in _function_imports(path)
        if "# optional" not in src
    ]
    assert not bad, "imports inside function bodies:\n" + "\n".join(bad)


def test_the_check_finds_a_hidden_import(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import os\n"
        "def f():\n    import json\n    import zlib  # optional: a plugin\n"
    )
    assert _function_imports(f) == [(5, "import json"), (6, "import zlib  # optional: a plugin")]
