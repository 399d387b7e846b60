"""Readability that stays: ruff is clean over the project (pyproject.toml's rules: line length,
import order, pyflakes), every public function and method of the packages says in a docstring
what it does, and no function grows past what one reading holds."""

from __future__ import annotations

import ast
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("m2", "m2core", "m2store", "environments", "m2agents", "miner", "recycler", "dataset", "evaluation",
            "trainer", "viewer", "migrations")
LONGEST = 120  # lines of one function, its docstring included


def _functions(tree: ast.AST):
    """(function, public) for every function of a module: module level and in classes, not nested."""
    def walk(node: ast.AST, public_scope: bool):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield child, public_scope and not child.name.startswith("_")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, public_scope and not child.name.startswith("_"))

    yield from walk(tree, True)


def _modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            yield path, ast.parse(path.read_text(encoding="utf-8"))


def test_ruff_is_clean():
    exe = shutil.which("ruff") or pytest.skip("ruff is not installed (pip install -e '.[test]')")
    done = subprocess.run([exe, "check", "--no-cache", "."], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]


def test_every_public_function_has_a_docstring():
    missing = [f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name}" for path, tree in _modules()
               for fn, public in _functions(tree) if public and ast.get_docstring(fn) is None]
    assert not missing, f"{len(missing)} public functions without a docstring:\n" + "\n".join(missing[:40])


def test_no_function_is_longer_than_one_reading():
    long = [f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name} ({fn.end_lineno - fn.lineno + 1} lines)"
            for path, tree in _modules() for fn, _ in _functions(tree) if fn.end_lineno - fn.lineno + 1 > LONGEST]
    assert not long, "\n".join(long)
