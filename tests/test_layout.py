"""The harness stays in parts: a short runner, short functions, one episode loop."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT / "ehagym" / "evaluation"


def _code_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of a function without its docstring."""
    n = fn.end_lineno - fn.lineno + 1
    first = fn.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
        if isinstance(first.value.value, str):
            n -= first.end_lineno - first.lineno + 1
    return n


def test_runner_is_short():
    assert len((HARNESS / "runner.py").read_text(encoding="utf-8").splitlines()) < 400


def test_no_harness_function_above_80_lines():
    long = []
    for path in sorted(HARNESS.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and _code_lines(node) > 80:
                long.append(f"{path.name}:{node.lineno} {node.name} ({_code_lines(node)} lines)")
    assert not long, long


def test_one_episode_loop_in_the_harness():
    # env.step is called by the episode loop only (and by nothing else of the harness)
    callers = []
    for path in sorted(HARNESS.glob("*.py")):
        if ".step(" in path.read_text(encoding="utf-8"):
            callers.append(path.name)
    assert callers == ["episode.py"], callers
