"""The import rule of docs/architecture.md, checked on the source itself.

Every ``import`` of every module under ``gcs/``, ``sim_vehicles/`` and ``vehicles/`` is read with
``ast`` (nothing is imported, so the check sees imports inside functions and under
``TYPE_CHECKING`` too, which an import-time check would miss), and the graph is held against the
rule: the ground station and the emulator never import each other; the shared pure core imports
neither, nor anything that does I/O; the live mission never imports the offline simulator; and no
module reaches itself through its imports (a cycle, even one broken at run time by a local or a
``TYPE_CHECKING`` import, means two modules are really one idea, or one of them is in the wrong
layer).
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

from gcs.config import Config
from sim_vehicles.config import EmulatorFileConfig
from vehicles.core.config import FILE_SECTIONS, SharedConfig

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("gcs", "sim_vehicles", "vehicles")
CORE = "vehicles.core"
# What the pure core may not touch: the two programs, and time/sockets/the MAVLink codec (asyncio, socket,
# pymavlink); in this project it imports only itself, numpy, numba and pydantic.
CORE_NEVER = (
    "gcs",
    "sim_vehicles",
    "asyncio",
    "socket",
    "pymavlink",
    "mavsdk",
    "serial",
    "aiohttp",
    "aiomqtt",
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[module_name(path)] = path
    return found


def imported(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports, wherever the import stands, relative imports resolved."""
    is_package = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            out.add(source)
            # `from pkg import mod` imports the module pkg.mod
            out.update(f"{source}.{a.name}" for a in node.names if f"{source}.{a.name}" in modules())
    return out


@cache
def graph() -> dict[str, set[str]]:
    """Module -> the modules of this tree it imports (a name inside a package counts as the package)."""
    mods = modules()
    edges: dict[str, set[str]] = {}
    for name, path in mods.items():
        targets = set()
        for target in imported(name, path):
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target != name:
                targets.add(target)
        edges[name] = targets
    return edges


def external(name: str) -> set[str]:
    return imported(name, modules()[name])


def within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def offenders(source: str, forbidden: tuple[str, ...], third_party: bool = False) -> list[str]:
    found = []
    for name in modules():
        if not within(name, source):
            continue
        targets = external(name) if third_party else graph()[name]
        found += [f"{name} imports {t}" for t in sorted(targets) if any(within(t, f) for f in forbidden)]
    return found


def test_the_tree_is_read():
    assert {
        "gcs.mission.flight",
        "sim_vehicles.fleet",
        "vehicles.core.quadtree",
        "vehicles.mavlink.link",
    } <= modules().keys()
    assert "vehicles.core.targets" in graph()["sim_vehicles.world"]


def test_the_ground_station_never_imports_the_emulator():
    assert offenders("gcs", ("sim_vehicles",)) == []


def test_the_emulator_never_imports_the_ground_station():
    assert offenders("sim_vehicles", ("gcs",)) == []


def test_the_shared_layer_imports_neither_program():
    assert offenders("vehicles", ("gcs", "sim_vehicles")) == []


def test_the_core_is_pure():
    assert offenders(CORE, CORE_NEVER, third_party=True) == []
    # and inside the tree it stands on itself alone (not on the link layer beside it)
    assert [
        f"{m} imports {t}"
        for m, ts in graph().items()
        if within(m, CORE)
        for t in sorted(ts)
        if not within(t, CORE)
    ] == []


def test_the_live_mission_never_imports_the_offline_simulator():
    assert offenders("gcs.mission", ("gcs.offline_mission", "gcs.montecarlo", "gcs.experiments")) == []


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_cycles_are_found():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    found = cycles(graph())
    ties = [f"{m} -> {t}" for c in found for m in c for t in sorted(graph()[m]) if t in c]
    assert found == [], "modules importing each other (TYPE_CHECKING and local imports count):\n" + "\n".join(
        ties
    )


def test_every_section_of_the_file_has_one_owner():
    """Each program reads the shared sections and its own; together they are exactly the file's sections."""
    shared = set(SharedConfig.model_fields)
    gcs_own = set(Config.model_fields) - shared
    emulator_own = set(EmulatorFileConfig.model_fields) - shared
    assert gcs_own and emulator_own and not gcs_own & emulator_own
    assert FILE_SECTIONS == shared | gcs_own | emulator_own


def test_each_program_passes_over_the_others_sections_and_refuses_unknown_ones():
    from pydantic import ValidationError

    from vehicles.core.config import validate_sections

    tables = {
        "region": {"length": 360.0, "width": 360.0},
        "gcs": {"ceiling_m": 100.0},
        "emulator": {"world_hz": 10.0},
    }
    assert validate_sections(Config, tables).gcs.ceiling_m == 100.0
    assert validate_sections(EmulatorFileConfig, tables).emulator.world_hz == 10.0
    with pytest.raises(ValidationError, match="bogus"):
        validate_sections(EmulatorFileConfig, {**tables, "bogus": {}})


def reached_from(package: str) -> set[str]:
    """Every module of the tree that ``package``'s modules import, directly or through others."""
    seen: set[str] = set()
    todo = [m for m in modules() if within(m, package)]
    while todo:
        for target in graph()[todo.pop()]:
            if target not in seen:
                seen.add(target)
                todo.append(target)
    return seen


def test_the_shared_layer_holds_only_what_both_programs_use():
    """A module of ``vehicles/`` that only one program reaches belongs to that program (``gcs.fleet``,
    ``gcs.onboard`` hold the GCS's own); the core is the exception the rule allows for the model both
    programs stand on, whether or not each uses every part of it."""
    both = reached_from("gcs") & reached_from("sim_vehicles")
    lonely = [
        m
        for m, path in modules().items()
        if within(m, "vehicles")
        and not within(m, CORE)
        and m not in both
        and path.name != "__init__.py"  # a package is its modules
        and not m.endswith(".__main__")  # a build step run as a script: `python -m vehicles.mavlink.dialect`
    ]
    assert lonely == [], "used by one program only (move it there): " + ", ".join(sorted(lonely))
