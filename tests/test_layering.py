"""drivers <- estimation <- autopilot; drivers <- sitl. Nothing imports sitl, tests or the CLI but the CLI."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = {
    "drivers": {"drivers"},
    "estimation": {"drivers", "estimation"},
    "autopilot": {"drivers", "estimation", "autopilot"},
    "sitl": {"drivers", "sitl"},
}
PROJECT = {"drivers", "estimation", "autopilot", "sitl", "ukwial", "tests", "benchmarks"}


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out & PROJECT


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_layering(package):
    for path in (ROOT / package).rglob("*.py"):
        bad = imports(path) - ALLOWED[package]
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"
