"""The package layout is the architecture: imports point one way, and there are no circles.

Every ``import`` in ``aerolearn/`` and ``sitl/`` is read with :mod:`ast` — also the ones
under ``TYPE_CHECKING`` and inside functions, since a circle through a lazy import is still
a circle in the design — and checked against the layer rules below. A new import that
breaks them fails here, naming the importing module, the imported one and the rule.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Which parts of the project each part may import (besides itself). Parts are the
# subpackages; the keys below name them by dotted prefix, the longest prefix wins. A target
# is a dotted prefix too, except "=name", which allows that module alone (a package face).
CORE = "aerolearn.core"
SITL_INTERFACE = (  # the named interface through which the SITL uses aerolearn
    CORE,
    "aerolearn.gamepads.mapping",  # stick shaping: the simulated pilot moves sticks
    "aerolearn.links.mavlink_target",  # MAVLink transport and frames the endpoints speak
    "aerolearn.links.rosflight",  # the ROSflight dialect the emulated board speaks
)
SITL_BASE = ("sitl.state", "sitl.world")
SITL_PHYSICS = (*SITL_BASE, "sitl.physics")
SITL_SIM = (*SITL_PHYSICS, "sitl.sim", "sitl.batched", "sitl.inner_loop")
SITL_PILOT = ("sitl.state", "sitl.pilot")
SITL_ALL = ("sitl",)
AEROLEARN_LOW = (CORE, "aerolearn.data", "aerolearn.learning", "aerolearn.control",
                 "aerolearn.cues", "aerolearn.gamepads", "aerolearn.links")
RULES: dict[str, tuple[str, ...]] = {
    "aerolearn": (),  # the package face: __version__ only
    CORE: (),
    "aerolearn.data": ("=aerolearn", CORE),
    "aerolearn.learning": ("=aerolearn", CORE, "aerolearn.data"),
    "aerolearn.control": (CORE,),
    "aerolearn.cues": (CORE,),
    "aerolearn.gamepads": (CORE,),
    "aerolearn.gamepads.sim_pilot": (CORE, "aerolearn.gamepads", *SITL_ALL),  # sim backend
    "aerolearn.links": (CORE, "aerolearn.control"),
    "aerolearn.links.sim_link": (CORE, *SITL_ALL),  # sim backend
    # a real link + the simulated world's truth from the pad camera's channel (SITL only)
    "aerolearn.links.truth_link": (CORE, "aerolearn.links", "sitl.endpoints.sih_channel",
                                   "sitl.state"),
    "aerolearn.daemon": AEROLEARN_LOW,
    # the composition root and its settings build the simulated pilot when configured
    "aerolearn.daemon.app": (*AEROLEARN_LOW, "aerolearn.daemon", *SITL_PILOT),
    # ... and check the session's episode counts against the start poses it can fly
    "aerolearn.daemon.settings": (*AEROLEARN_LOW, "aerolearn.daemon", *SITL_PILOT,
                                  "sitl.world.starts"),
    "aerolearn.experiments": ("=aerolearn", *AEROLEARN_LOW, "aerolearn.daemon", *SITL_SIM),
    # the uncertainty report's reference action: the simulated demonstrator's strategy
    "aerolearn.experiments.uncertainty_data": ("=aerolearn", *AEROLEARN_LOW, "aerolearn.daemon",
                                               "aerolearn.experiments",
                                               *SITL_SIM, *SITL_PILOT),
    # operating the daemon (service unit, logging, the dataset tools' CLI): above the data
    "aerolearn.ops": ("=aerolearn", CORE, "aerolearn.data"),
    "aerolearn.cli": ("aerolearn", *SITL_ALL),
    "aerolearn.commands": ("aerolearn",),
    "aerolearn.fly_command": ("aerolearn",),  # `aerolearn fly`, a command body like commands
    "sitl": (),  # the package face registers the Gymnasium env by name only
    "sitl.state": (),
    "sitl.world": (*SITL_INTERFACE, "sitl.state"),
    "sitl.physics": (*SITL_INTERFACE, *SITL_BASE),
    "sitl.pilot": (*SITL_INTERFACE, "sitl.state"),
    "sitl.sim": (*SITL_INTERFACE, *SITL_SIM),
    "sitl.batched": (*SITL_INTERFACE, *SITL_SIM),
    "sitl.inner_loop": (*SITL_INTERFACE, *SITL_PHYSICS),
    "sitl.env": (*SITL_INTERFACE, *SITL_SIM, *SITL_PILOT),
    "sitl.runner": (*SITL_INTERFACE, *SITL_SIM, *SITL_PILOT),
    "sitl.demo": (*SITL_INTERFACE, *SITL_SIM, *SITL_PILOT, "sitl.runner"),
    "sitl.endpoints": (*SITL_INTERFACE, *SITL_ALL),
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in ("aerolearn", "sitl")
            for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports_of(name: str, path: Path, known: Iterable[str]) -> set[str]:
    """Project modules that ``name`` imports (``from pkg import submodule`` resolved)."""
    known = set(known)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                       for a in node.names]
        else:
            continue
        found.update(t for t in targets if t.split(".")[0] in ("aerolearn", "sitl"))
    found.discard(name)
    return found


def import_graph() -> dict[str, set[str]]:
    mods = project_modules()
    return {name: imports_of(name, path, mods) for name, path in mods.items()}


def part_of(module: str, rules: Mapping[str, tuple[str, ...]] = RULES) -> str:
    """The longest rule key that is ``module`` or a dotted prefix of it."""
    best = ""
    for key in rules:
        if (module == key or module.startswith(key + ".")) and len(key) > len(best):
            best = key
    if not best:
        raise KeyError(f"no layer rule covers {module}; add it to RULES")
    return best


def allowed(importer: str, imported: str, rules: Mapping[str, tuple[str, ...]] = RULES) -> bool:
    part = part_of(importer, rules)
    if any(imported == t[1:] for t in rules[part] if t.startswith("=")):
        return True
    targets = (part, *(t for t in rules[part] if not t.startswith("=")))
    return any(imported == t or imported.startswith(t + ".") for t in targets)


def violations(graph: Mapping[str, Iterable[str]],
               rules: Mapping[str, tuple[str, ...]] = RULES) -> list[str]:
    return sorted(f"{a} imports {b} (rule for {part_of(a, rules)!r} allows "
                  f"{', '.join(rules[part_of(a, rules)]) or 'nothing outside itself'})"
                  for a, deps in graph.items() for b in deps if not allowed(a, b, rules))


def cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Every strongly connected set of two or more modules (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


GRAPH = import_graph()


def test_every_module_is_covered_by_a_rule() -> None:
    for module in GRAPH:
        part_of(module)


def test_no_import_circles() -> None:
    assert cycles(GRAPH) == []


def test_imports_follow_the_layers() -> None:
    assert violations(GRAPH) == []


def test_the_sitl_interface_depends_only_on_core() -> None:
    """What the SITL may import from aerolearn must not pull the daemon in transitively."""
    seen: set[str] = set()
    todo = [m for m in GRAPH if m.startswith("sitl")]
    while todo:
        for dep in GRAPH.get(todo.pop(), ()):
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    reached = sorted(m for m in seen if m.startswith("aerolearn"))
    assert all(any(m == i or m.startswith(i + ".") for i in SITL_INTERFACE) or m in (
        "aerolearn.links", "aerolearn.gamepads")  # package faces on the way to the interface
        for m in reached), reached


def test_the_checker_catches_a_forbidden_import_and_a_circle() -> None:
    """The rules bite: data importing the daemon, and a two-module circle, are both found."""
    bad = {**GRAPH, "aerolearn.data.buffer": {*GRAPH["aerolearn.data.buffer"],
                                              "aerolearn.daemon.service"}}
    assert any("aerolearn.data.buffer imports aerolearn.daemon.service" in v
               for v in violations(bad))
    circle = {"a.x": {"a.y"}, "a.y": {"a.x"}, "a.z": set()}
    assert cycles(circle) == [["a.x", "a.y"]]
    with pytest.raises(KeyError, match="no layer rule"):
        part_of("elsewhere.module")
