"""House rules a tool checks (ruff checks the rest, `make lint`): no function over 60 lines."""

import ast
from pathlib import Path

ROOT = Path(__file__).parent.parent
MAX_FUNCTION_LINES = 60


def test_no_function_over_60_lines():
    long = []
    for path in sorted(ROOT.glob("*.py")) + sorted((ROOT / "fes_gym").rglob("*.py")) + sorted(
            (ROOT / "agents").rglob("*.py")) + sorted((ROOT / "tests").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, long
