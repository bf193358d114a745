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


def modules(path: Path) -> set[str]:
    """Every module ``path`` imports, in full (``autopilot.avoidance.types``, ``threading``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


# The pure cores: no threads, futures or processes; the shells (autopilot/app.py, plan_worker.py) run them.
CORES = ["autopilot/avoidance", "estimation"]


@pytest.mark.parametrize("core", CORES)
def test_cores_hold_no_threads(core):
    for path in (ROOT / core).rglob("*.py"):
        bad = {m for m in modules(path) if m.split(".")[0] in ("threading", "concurrent", "multiprocessing")}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_avoidance_stands_on_its_own():
    """Avoidance imports nothing of the vehicle around it (so a companion process can run it alone)."""
    for path in (ROOT / "autopilot/avoidance").rglob("*.py"):
        outside = {
            m for m in modules(path) if m.startswith("autopilot.") and not m.startswith("autopilot.avoidance")
        }
        assert not outside, f"{path.relative_to(ROOT)} imports {outside}"


def test_method_names_appear_only_in_the_registry():
    """A method is added by one file and one registry line: no other module names one."""
    from autopilot.avoidance.registry import METHODS

    for package in ("autopilot", "estimation", "ukwial", "sitl", "drivers"):
        for path in (ROOT / package).rglob("*.py"):
            if path.name == "registry.py":
                continue
            # The one exception: the parameter's default, the method the vehicle runs unless configured.
            text = "\n".join(
                ln for ln in path.read_text().splitlines() if not ln.startswith("    method: str = ")
            )
            # "none" is also the side of a plan that keeps the track course: not checked.
            named = {m for m in METHODS if m != "none" and (f'"{m}"' in text or f"'{m}'" in text)}
            assert not named, f"{path.relative_to(ROOT)} names {named}"


def test_the_lab_is_apart_from_the_wiring():
    """ukwial/ wires the vehicle; ukwial/lab/ measures it. Only the CLI and the demo reach into the lab."""
    for path in (ROOT / "ukwial").glob("*.py"):
        if path.name in ("cli.py", "demo.py"):
            continue
        lab = {m for m in modules(path) if m.startswith("ukwial.lab")}
        assert not lab, f"{path.relative_to(ROOT)} imports {lab}"


def test_filter_names_appear_only_in_the_registry():
    """A filter is added by one file and one registry line: the vehicle's code names none.

    The lab's benches may (they compare named filters); the parameter's default is the exception."""
    from estimation.filters import FILTERS

    for package in ("autopilot", "estimation", "sitl", "drivers"):
        for path in (ROOT / package).rglob("*.py"):
            if path.name == "registry.py":
                continue
            text = "\n".join(
                ln for ln in path.read_text().splitlines() if not ln.startswith("    filter: str = ")
            )
            named = {f for f in FILTERS if f'"{f}"' in text or f"'{f}'" in text}
            assert not named, f"{path.relative_to(ROOT)} names {named}"
    for path in (ROOT / "ukwial").glob("*.py"):
        named = {f for f in FILTERS if f'"{f}"' in path.read_text()}
        assert not named, f"{path.relative_to(ROOT)} names {named}"


def test_no_isinstance_on_a_filter_kind():
    """The tracker's roles ask a filter through its protocol, never which kind it is."""
    for path in (ROOT / "estimation").rglob("*.py"):
        assert "isinstance(" not in path.read_text(), f"{path.relative_to(ROOT)} asks a type"


@pytest.mark.parametrize("package", ["autopilot", "estimation"])
def test_no_module_of_the_vehicle_over_400_lines(package):
    """A module one reader can hold: past 400 lines, it is doing two things."""
    for path in (ROOT / package).rglob("*.py"):
        n = len(path.read_text().splitlines())
        assert n <= 400, f"{path.relative_to(ROOT)}: {n} lines"
