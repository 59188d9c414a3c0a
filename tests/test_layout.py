"""The package and the laboratory apart: nothing in fes_gym or agents imports lab (the laboratory is not installed)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_the_package_imports_nothing_from_the_laboratory():
    offenders = {str(p.relative_to(ROOT)): sorted(m for m in _imported(p) if m == "lab" or m.startswith("lab."))
                 for package in ("fes_gym", "agents") for p in (ROOT / package).rglob("*.py")}
    assert not {k: v for k, v in offenders.items() if v}
