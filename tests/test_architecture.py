"""The architecture rules, checked by reading the imports."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NUMERICS = ["params", "plant", "sensors", "okf", "smc", "loop", "scenarios", "batch", "metrics", "frames"]
FORBIDDEN_IN_NUMERICS = {"pymavlink", "socket", "time", "rich", "asyncio", "select"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def _top(names):
    return {n.split(".")[0] for n in names}


def test_numerics_never_touch_the_wire_the_clock_or_the_screen():
    for name in NUMERICS:
        path = ROOT / "sitl" / f"{name}.py"
        if path.exists():
            bad = _top(_imports(path)) & FORBIDDEN_IN_NUMERICS
            assert not bad, f"sitl/{name}.py imports {bad}"


def test_only_sitl_mav_imports_pymavlink_on_the_vehicle_side():
    for path in (ROOT / "sitl").rglob("*.py"):
        if "pymavlink" in _top(_imports(path)):
            assert path.parent.name == "mav", f"{path.relative_to(ROOT)} imports pymavlink"


def test_gcs_imports_nothing_of_the_vehicle_but_shared_constants():
    for path in (ROOT / "gcs").rglob("*.py"):
        for name in _imports(path):
            if name.split(".")[0] == "sitl":
                assert name.startswith("sitl.mav.protocol"), f"{path.relative_to(ROOT)} imports {name}"


def test_only_the_stream_and_handler_code_converts_frames():
    allowed = {"frames.py"}
    for path in (ROOT / "sitl").rglob("*.py"):
        uses = {n for n in _imports(path) if n in ("sitl.frames",) or n.startswith("sitl.frames.")}
        if uses and path.name not in allowed:
            assert path.parent.name == "mav", f"{path.relative_to(ROOT)} imports sitl.frames"
