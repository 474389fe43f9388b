"""The architecture rules, checked by reading the imports.

Every module of sitl/ outside sitl/mav/ is pure (no wire, clock, screen or event loop, and no
import of a module that is not pure) unless it is one of the known drivers below. A new module is
therefore pure until it is added to DRIVERS; a renamed or deleted module in NUMERICS fails.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SITL = ROOT / "sitl"
NUMERICS = ["params", "plant", "sensors", "okf", "smc", "loop", "scenarios", "batch", "metrics", "frames",
            "vehicle", "battery"]
DRIVERS = {"cli.py", "fleetcli.py", "realtime.py", "batch_cli.py", "figures.py", "campaign.py"}
PACKAGE_FILES = {"__init__.py", "__main__.py"}
FORBIDDEN_IN_NUMERICS = {"pymavlink", "socket", "time", "rich", "asyncio", "select"}


def _imports(path: Path) -> set[str]:
    """Every module a file imports (at any depth of the file), relative imports made absolute."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def _top(names):
    return {n.split(".")[0] for n in names}


def _pure_modules() -> list[Path]:
    """sitl/**.py outside sitl/mav/, minus the drivers and the package files."""
    return sorted(path for path in SITL.rglob("*.py")
                  if "mav" not in path.relative_to(SITL).parts[:-1]
                  and path.name not in DRIVERS | PACKAGE_FILES)


def _module_name(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts)


@pytest.mark.parametrize("name", NUMERICS)
def test_every_listed_numerics_module_exists_and_is_discovered(name):
    path = SITL / f"{name}.py"
    assert path.is_file(), f"sitl/{name}.py is listed as numerics but does not exist (renamed?)"
    assert path in _pure_modules()


def test_the_known_drivers_exist():
    """A renamed driver would leave a stale exemption behind."""
    for name in DRIVERS:
        assert (SITL / name).is_file(), f"sitl/{name} is exempt as a driver but does not exist"


def test_discovery_sees_the_whole_package():
    found = {path.name for path in _pure_modules()}
    assert {f"{n}.py" for n in NUMERICS} <= found
    assert not found & DRIVERS and "server.py" not in found


def test_pure_modules_never_touch_the_wire_the_clock_or_the_screen():
    for path in _pure_modules():
        bad = _top(_imports(path)) & FORBIDDEN_IN_NUMERICS
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_pure_modules_import_only_pure_modules_of_the_package():
    pure = {_module_name(path) for path in _pure_modules()}
    for path in _pure_modules():
        for name in _imports(path):
            if name.split(".")[0] != "sitl" or name == "sitl":
                continue
            # "sitl.plant.accelerations" names a module or something inside one
            assert name in pure or name.rsplit(".", 1)[0] in pure, \
                f"{path.relative_to(ROOT)} imports {name}, which is not a pure module"


def test_only_sitl_mav_imports_pymavlink_on_the_vehicle_side():
    for path in SITL.rglob("*.py"):
        if "pymavlink" in _top(_imports(path)):
            assert path.parent.name == "mav", f"{path.relative_to(ROOT)} imports pymavlink"


def test_gcs_imports_nothing_of_the_vehicle_but_shared_constants():
    for path in (ROOT / "gcs").rglob("*.py"):
        for name in _imports(path):
            if name.split(".")[0] == "sitl":
                assert name.startswith("sitl.mav.protocol"), f"{path.relative_to(ROOT)} imports {name}"


def test_only_the_stream_and_handler_code_converts_frames():
    allowed = {"frames.py"}
    for path in SITL.rglob("*.py"):
        uses = {n for n in _imports(path) if n in ("sitl.frames",) or n.startswith("sitl.frames.")}
        if uses and path.name not in allowed:
            assert path.parent.name == "mav", f"{path.relative_to(ROOT)} imports sitl.frames"
