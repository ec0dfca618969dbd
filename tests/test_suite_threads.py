"""The suite's thread count is set in one place (tests/conftest.py, METACOMP_TEST_THREADS): no test module may set
it at import time, which would override the one-thread default for every test that runs after it."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def _module_level_thread_calls(path: Path) -> list[int]:
    tree = ast.parse(path.read_text(), filename=str(path))
    lines = []
    for node in tree.body:  # statements run at import (not inside functions, fixtures or context managers)
        for sub in ast.walk(node) if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) else ():
            if isinstance(sub, ast.Call) and isinstance(sub.func, ast.Attribute) and sub.func.attr in (
                    "set_num_threads", "set_num_interop_threads"):
                lines.append(sub.lineno)
    return lines


def test_only_conftest_sets_the_thread_count_at_import():
    offenders = {p.name: _module_level_thread_calls(p) for p in sorted(TESTS.glob("*.py")) if p.name != "conftest.py"}
    assert {k: v for k, v in offenders.items() if v} == {}
    assert _module_level_thread_calls(TESTS / "conftest.py")  # the one place
