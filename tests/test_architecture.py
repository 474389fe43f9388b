"""The architecture rules, checked by reading the imports.

Every module of sitl/ outside sitl/mav/ is pure (no wire, clock, screen or event loop, and no
import of a module that is not pure) unless it is one of the known drivers below. A new module is
therefore pure until it is added to DRIVERS; a renamed or deleted module in NUMERICS fails.

Layers by folder (FOLDER_LAYERS): the numerics (sitl/*.py) below the flight logic (sitl/flight/)
below the wire (sitl/mav/) below the drivers (cli, fleetcli, realtime); the campaigns
(sitl/campaign/) sit on the numerics beside the flight logic and the wire, and neither side
imports the other. No import circle among the modules of sitl/ and gcs/, counting the imports
under `if TYPE_CHECKING:` and inside functions (read from the AST, not from what Python loads).
"""

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SITL = ROOT / "sitl"
NUMERICS = ["params", "plant", "sensors", "okf", "smc", "loop", "scenarios", "frames",
            "battery", "campaign/batch", "campaign/metrics", "campaign/bounds", "campaign/bound_sums",
            "campaign/sweep", "campaign/jsonvalues", "flight/types", "flight/envelope", "flight/commander", "flight/failsafe", "flight/navigator",
            "flight/position", "flight/rows", "flight/vehicle", "ulog/writer", "ulog/topics"]
DRIVERS = {"cli.py", "fleetcli.py", "realtime.py", "campaign/cli.py", "campaign/figures.py", "campaign/chunks.py"}
"""Paths below sitl/ of the modules that may touch the clock, the screen or a cluster."""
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
                  and str(path.relative_to(SITL)) not in DRIVERS and path.name not in PACKAGE_FILES)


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
    found = {str(path.relative_to(SITL).with_suffix("")) for path in _pure_modules()}
    assert set(NUMERICS) <= found
    assert not {f"{n}.py" for n in found} & DRIVERS and "mav/server" not in found


def test_pure_modules_never_touch_the_wire_the_clock_or_the_screen():
    for path in _pure_modules():
        bad = _top(_imports(path)) & FORBIDDEN_IN_NUMERICS
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_pure_modules_import_only_pure_modules_of_the_package():
    pure = {_module_name(path) for path in _pure_modules()}
    for path in _pure_modules():
        for name in _imports(path):
            if name.split(".")[0] != "sitl" or (ROOT / Path(*name.split("."))).is_dir():
                continue  # not ours, or a package (`from sitl.flight import failsafe` names both)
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


# ----- import circles ------------------------------------------------------------------------------
PACKAGES = ("sitl", "gcs")


def _module_paths() -> dict[str, Path]:
    """Every module of sitl/ and gcs/ by dotted name (a package by its own name, from __init__.py)."""
    out = {}
    for top in PACKAGES:
        for path in (ROOT / top).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules of sitl/ and gcs/ it imports: every import statement at any depth,
    under `if TYPE_CHECKING:` and inside functions too (a circle of meaning is a circle even when
    Python would not trip over it). `from a import b` is an edge to a.b when that is a module, else to a."""
    modules = _module_paths()
    graph = {}
    for name, path in modules.items():
        edges = set()
        for imported in _imports(path):
            while imported and imported not in modules:
                imported = imported.rpartition(".")[0]
            if imported and imported != name:
                edges.add(imported)
        graph[name] = edges
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def test_no_import_circle_among_the_modules_of_sitl_and_gcs():
    """Counting imports under TYPE_CHECKING and inside functions: a circle there is still a circle
    of meaning (two modules that each need the other), whatever Python's import order allows."""
    circles = import_circles(import_graph())
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


def test_the_circle_finder_counts_type_checking_and_function_level_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "sitl"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from sitl.b import B\n")
    (pkg / "b.py").write_text("def f():\n    from sitl import c\n")
    (pkg / "c.py").write_text("import sitl.a\n")
    (pkg / "d.py").write_text("from sitl import a\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGES", ("sitl",))
    graph = import_graph()
    assert graph["sitl.a"] == {"sitl.b"} and graph["sitl.b"] == {"sitl", "sitl.c"} and graph["sitl.c"] == {"sitl.a"}
    assert import_circles(graph) == [["sitl.a", "sitl.b", "sitl.c"]]


FOLDER_LAYERS = {"numerics": {"numerics"}, "flight": {"numerics", "flight"}, "campaign": {"numerics", "campaign"},
                 "ulog": {"numerics", "flight", "ulog"},
                 "wire": {"numerics", "flight", "ulog", "wire"},
                 "driver": {"numerics", "flight", "campaign", "ulog", "wire", "driver"}}
"""Each layer and the layers it may import: sitl/*.py below sitl/flight/ below sitl/mav/ below the
drivers; sitl/campaign/ on the numerics only, and no flight or wire module imports it; sitl/ulog/
(the flight log's format and topics) on the numerics and the flight types, below the wire."""


def _layer(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "sitl" or len(parts) == 1:
        return "other"
    if "/".join(parts[1:]) + ".py" in DRIVERS:
        return "driver"
    if parts[1] in ("mav", "flight", "campaign", "ulog"):
        return {"mav": "wire"}.get(parts[1], parts[1]) if len(parts) > 2 else "other"
    return "numerics"


def test_imports_never_go_up_a_layer():
    for module, edges in import_graph().items():
        if _layer(module) == "other":
            continue
        for target in edges:
            if _layer(target) == "other":
                continue
            assert _layer(target) in FOLDER_LAYERS[_layer(module)], \
                f"{module} ({_layer(module)}) imports {target} ({_layer(target)})"


def test_every_module_of_sitl_has_a_layer():
    """A new folder needs a row in FOLDER_LAYERS."""
    for module in _module_paths():
        if module.startswith("sitl.") and module.count(".") > 1:
            assert module.split(".")[1] in ("mav", "flight", "campaign", "ulog"), module


def test_the_message_dispatch_is_imported_only_by_the_servers():
    """sitl.mav.handlers routes messages to the job modules, which share sitl.mav.context instead."""
    users = {module for module, edges in import_graph().items() if "sitl.mav.handlers" in edges}
    assert users <= {"sitl.mav.server", "sitl.mav.fleetserver"}, users
