"""The import graph of omnisynth has no cycle, and no module imports from a layer above its own.

The layers are those of docs/DESIGN.md, section "Layers", lowest first: omnisynth.core, the
camera models (render.cameras), the renderer (render), then validate in rooms (errors and
records; dataset, detection, solver, models; calibrators, metrics; report, motion; validation
and the package's re-exports), then navigation, exports and the loader, benchmark, and the
command line with the package's own ``__init__`` (its lazy public names: ``omnisynth.load``).
A layer may import from its own layer or from a lower one, never from a higher one: so
``omnisynth render`` never pays for the validators' imports, and a calibrator never depends on
the report that shows it.

The graph is read with :mod:`ast` from the three folders that pyproject.toml maps into the
package (omnisynth/, render/ -> omnisynth.render, validate/ -> omnisynth.validate); the package
is never imported. An edge is every ``import`` and ``from ... import`` anywhere in a file
(inside functions, ``try``, ``if TYPE_CHECKING:``), every ``importlib.import_module("...")``
with a constant name, and every string constant that is exactly the dotted name of a module of
omnisynth (lazy re-export tables and plugin lists name modules that way). Importing ``a.b.c``
gives one edge, to ``a.b.c``: the implicit import of its parents' ``__init__`` is not an edge,
but an explicit import of a package (``from omnisynth import validate``) is.

OMNISYNTH_LAYERING_ROOT points the test at another checkout (default: this repository).
"""

from __future__ import annotations

import ast
import functools
import os
import tomllib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

# Lowest layer first. docs/DESIGN.md, section "Layers", states the same table: change both.
# An entry is a module-name prefix: it matches that module and everything under it, and the
# most specific (longest) matching entry decides a module's layer. The entries in PACKAGE_ONLY
# match the package's __init__ only, so that a new module under them must be given a layer.
LAYERS: list[tuple[str, ...]] = [
    ("omnisynth.core",),  # 0: the ground floor, __version__ included (core/version.py)
    ("omnisynth.render.cameras",),  # 1
    ("omnisynth.render",),  # 2: everything else in render/
    ("omnisynth.validate.errors", "omnisynth.validate.records"),  # 3
    ("omnisynth.validate.dataset", "omnisynth.validate.detection",  # 4
     "omnisynth.validate.solver", "omnisynth.validate.models"),
    ("omnisynth.validate.calibrators", "omnisynth.validate.metrics"),  # 5
    ("omnisynth.validate.report", "omnisynth.validate.motion"),  # 6
    ("omnisynth.validate.validation", "omnisynth.validate.rig_validation",  # 7: and the
     "omnisynth.validate.photos", "omnisynth.validate"),  # re-exports
    ("omnisynth.navigation", "omnisynth.exports", "omnisynth.loader",  # 8
     "omnisynth.viewer"),
    ("omnisynth.benchmark",),  # 9
    ("omnisynth.commands", "omnisynth.cli", "omnisynth.__main__",  # 10
     "omnisynth"),  # omnisynth is its __init__ only: the lazy public names (omnisynth.load)
]
PACKAGE_ONLY = frozenset({"omnisynth", "omnisynth.validate"})

TOP = "omnisynth"
NOT_MODULES = {"validate/models/mrcal_tool.py"}
"""Files of the folders that are not modules of the package: mrcal_tool.py is a script run by
Debian's python3 (validate/models/mrcal_bridge.py); it must import no omnisynth module."""

ROOT = Path(os.environ.get("OMNISYNTH_LAYERING_ROOT") or Path(__file__).resolve().parents[1])


@dataclass(frozen=True)
class Module:
    name: str
    path: Path  # relative to ROOT
    is_package: bool


@dataclass
class Graph:
    modules: dict[str, Module]
    edges: dict[str, dict[str, list[str]]] = field(default_factory=dict)
    """source -> target -> the places ("file:line") of its imports."""

    def add(self, source: str, target: str, where: str) -> None:
        self.edges.setdefault(source, {}).setdefault(target, []).append(where)

    def copy(self) -> Graph:
        edges = {s: {t: list(w) for t, w in ts.items()} for s, ts in self.edges.items()}
        return Graph(dict(self.modules), edges)


# --- the parser ------------------------------------------------------------------------------

def _resolve(name: str, known: set[str]) -> str | None:
    """The omnisynth module that importing ``name`` runs last (``name`` itself, or its longest
    known prefix for a name that is no module), or None for a name outside omnisynth."""
    if name != TOP and not name.startswith(TOP + "."):
        return None
    while name not in known and "." in name:
        name = name.rsplit(".", 1)[0]
    return name if name in known else None


def _relative_base(module: str, is_package: bool, level: int, name: str | None) -> str:
    """The absolute name of ``from <level dots><name> import ...`` in ``module``."""
    parts = module.split(".") if is_package else module.split(".")[:-1]
    if level > 1:
        parts = parts[:len(parts) - (level - 1)]
    return ".".join([*parts, name] if name else parts)


def _import_module_name(call: ast.Call) -> str | None:
    """The constant module name of ``importlib.import_module(...)`` / ``__import__(...)``."""
    func = call.func
    called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
    if called not in ("import_module", "__import__") or not call.args:
        return None
    first = call.args[0]
    if not (isinstance(first, ast.Constant) and isinstance(first.value, str)):
        return None
    name = first.value
    if name.startswith(".") and called == "import_module":  # import_module(".x", package)
        package = call.args[1] if len(call.args) > 1 else next(
            (k.value for k in call.keywords if k.arg == "package"), None)
        if not (isinstance(package, ast.Constant) and isinstance(package.value, str)):
            return None
        level = len(name) - len(name.lstrip("."))
        return _relative_base(package.value, True, level, name.lstrip(".") or None)
    return name


def imports_of(module: str, source: str, known: set[str],
               is_package: bool | None = None) -> list[tuple[str, int]]:
    """The omnisynth modules that ``module`` (its text ``source``) imports, as (target, line),
    in the order of the file. ``known`` is every module of omnisynth; ``is_package`` says
    whether ``module`` is a package's ``__init__`` (default: some known module is under it)."""
    if is_package is None:
        is_package = any(k.startswith(module + ".") for k in known)
    found: list[tuple[str, int]] = []

    def add(name: str | None, line: int) -> None:
        target = _resolve(name, known) if name else None
        if target and target != module and (target, line) not in found:
            found.append((target, line))

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            base = (_relative_base(module, is_package, node.level, node.module)
                    if node.level else node.module or "")
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                add(sub if alias.name != "*" and sub in known else base, node.lineno)
        elif isinstance(node, ast.Call):
            add(_import_module_name(node), node.lineno)
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and "." in node.value and node.value in known):
            # A dotted module name as data (a lazy re-export table, a plugin list). The bare
            # "omnisynth" is the program's name far more often than a module's, so not it.
            add(node.value, node.lineno)
    found.sort(key=lambda t: t[1])
    return found


# --- the graph of the tree -------------------------------------------------------------------

def find_modules(root: Path) -> dict[str, Module]:
    """Every module of the package under ``root``, by name, from pyproject.toml's package-dir."""
    with open(root / "pyproject.toml", "rb") as f:
        package_dir: dict[str, str] = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    modules: dict[str, Module] = {}
    for package, folder in package_dir.items():
        for path in sorted((root / folder).rglob("*.py")):
            rel = path.relative_to(root)
            if "__pycache__" in rel.parts or rel.as_posix() in NOT_MODULES:
                continue
            parts = list(path.relative_to(root / folder).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts.pop()
            name = ".".join([package, *parts])
            assert name not in modules, f"{rel} and {modules[name].path} are both {name}"
            modules[name] = Module(name, rel, is_package)
    return modules


def build_graph(root: Path) -> Graph:
    graph = Graph(find_modules(root))
    known = set(graph.modules)
    for name, module in graph.modules.items():
        source = (root / module.path).read_text(encoding="utf-8")
        graph.edges.setdefault(name, {})
        for target, line in imports_of(name, source, known, module.is_package):
            graph.add(name, target, f"{module.path.as_posix()}:{line}")
    return graph


@functools.cache
def real_graph() -> Graph:
    return build_graph(ROOT)


# --- the checks ------------------------------------------------------------------------------

def layer_of(module: str) -> int | None:
    """The layer of ``module`` (its most specific matching entry in LAYERS), or None."""
    best: tuple[int, int] | None = None  # (length of the entry, layer)
    for index, entries in enumerate(LAYERS):
        for entry in entries:
            matches = module == entry or (
                entry not in PACKAGE_ONLY and module.startswith(entry + "."))
            if matches and (best is None or len(entry) > best[0]):
                best = (len(entry), index)
    return None if best is None else best[1]


def strongly_connected(graph: Graph) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one module (iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    for start in sorted(graph.modules):
        if start in index:
            continue
        work = [(start, iter(sorted(graph.edges.get(start, {}))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, targets = work[-1]
            for target in targets:
                if target not in index:
                    index[target] = low[target] = len(index)
                    stack.append(target)
                    on_stack.add(target)
                    work.append((target, iter(sorted(graph.edges.get(target, {})))))
                    break
                if target in on_stack:
                    low[node] = min(low[node], index[target])
            else:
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
                        components.append(sorted(component))
    return sorted(components)


def _shortest_path(graph: Graph, start: str, goal: str, within: set[str]) -> list[str]:
    """The shortest import path start -> ... -> goal through the modules ``within``."""
    previous = {start: start}
    queue = deque([start])
    while queue:
        node = queue.popleft()
        if node == goal:
            path = [node]
            while path[-1] != start:
                path.append(previous[path[-1]])
            return path[::-1]
        for target in sorted(graph.edges.get(node, {})):
            if target in within and target not in previous:
                previous[target] = node
                queue.append(target)
    raise AssertionError(f"no path {start} -> {goal} in its component")


def find_cycles(graph: Graph) -> list[list[str]]:
    """For every import edge inside a cycle, the shortest cycle through it (as a -> ... -> a,
    each cycle once): every edge that takes part in a cycle is shown."""
    cycles: list[list[str]] = []
    seen: set[tuple[str, ...]] = set()
    for component in strongly_connected(graph):
        members = set(component)
        for source in component:
            for target in sorted(graph.edges.get(source, {})):
                if target not in members:
                    continue
                cycle = [source, *_shortest_path(graph, target, source, members)]
                body = cycle[:-1]
                turn = body.index(min(body))
                key = tuple(body[turn:] + body[:turn])
                if key not in seen:
                    seen.add(key)
                    cycles.append([*key, key[0]])
    return cycles


def cycle_report(graph: Graph) -> list[str]:
    lines = []
    for cycle in find_cycles(graph):
        lines.append(" -> ".join(cycle))
        for source, target in zip(cycle, cycle[1:], strict=False):
            lines.append(f"    {source} -> {target}: "
                         f"{', '.join(graph.edges[source][target])}")
    return lines


def upward_imports(graph: Graph) -> list[str]:
    """Every import of a module from a higher layer, as ``file:line: a (layer k) imports b
    (layer j)``; modules without a layer are left to test_every_module_has_a_layer."""
    found = []
    for source in sorted(graph.edges):
        mine = layer_of(source)
        for target, places in sorted(graph.edges[source].items()):
            theirs = layer_of(target)
            if mine is None or theirs is None or theirs <= mine:
                continue
            found += [f"{where}: {source} (layer {mine}) imports {target} (layer {theirs})"
                      for where in places]
    return sorted(found, key=_by_place)


def _by_place(line: str) -> tuple[str, int]:
    path, number, _ = line.split(":", 2)
    return path, int(number)


# --- the tests -------------------------------------------------------------------------------

def test_no_import_cycle():
    cycles = cycle_report(real_graph())
    assert not cycles, "import cycles in omnisynth:\n" + "\n".join(cycles)


def test_no_upward_import():
    upward = upward_imports(real_graph())
    assert not upward, ("imports from a higher layer (docs/DESIGN.md, \"Layers\"; "
                        "tests/test_layering.py, LAYERS):\n" + "\n".join(upward))


def test_every_module_has_a_layer():
    graph = real_graph()
    missing = [f"{m.path.as_posix()}: {name}" for name, m in sorted(graph.modules.items())
               if layer_of(name) is None]
    assert not missing, ("modules in no layer (add them to LAYERS in tests/test_layering.py "
                         "and to docs/DESIGN.md, \"Layers\"):\n" + "\n".join(missing))


def test_every_layer_entry_names_a_module():
    entries = [entry for layer in LAYERS for entry in layer]
    assert len(entries) == len(set(entries)), "an entry is in LAYERS twice"
    assert PACKAGE_ONLY <= set(entries)
    stale = [entry for entry in entries if entry not in real_graph().modules]
    assert not stale, f"LAYERS names modules that do not exist: {stale}"


def test_mrcal_tool_imports_no_omnisynth_module():
    for rel in NOT_MODULES:
        tree = ast.parse((ROOT / rel).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 0, f"{rel}:{node.lineno}: a relative import"
                names = [node.module or ""]
            else:
                continue
            assert not any(n == TOP or n.startswith(TOP + ".") for n in names), (
                f"{rel}:{node.lineno}: imports {names}, but it runs outside the package")


KNOWN = {"omnisynth", "omnisynth.core", "omnisynth.core.geometry", "omnisynth.render",
         "omnisynth.render.scene", "omnisynth.render.spec", "omnisynth.render.cameras",
         "omnisynth.render.cameras.base", "omnisynth.validate", "omnisynth.validate.records",
         "omnisynth.validate.validation", "omnisynth.validate.models",
         "omnisynth.validate.models.results", "omnisynth.validate.models.camera_files",
         "omnisynth.validate.models.camera_files.kalibr"}


def test_the_graph_sees_imports_inside_functions():
    source = '''\
"""A docstring naming omnisynth.render.spec in passing is no import."""
from __future__ import annotations

import importlib
import json
from typing import TYPE_CHECKING

from . import results
from .camera_files import kalibr
from ..records import CalibrationResult

if TYPE_CHECKING:
    from omnisynth.render.cameras.base import CameraModel

try:
    import omnisynth.core.geometry as geometry
except ImportError:
    geometry = None

LAZY = {"Scene": "omnisynth.render.scene"}


def load():
    from omnisynth import validate
    from omnisynth.render import cameras, does_not_exist

    return importlib.import_module("omnisynth.render.spec")


class Thing:
    def method(self):
        import omnisynth.validate.validation
        from omnisynth import load
        return omnisynth.validate.validation, load
'''
    found = imports_of("omnisynth.validate.models.conversion", source, KNOWN)
    assert found == [
        ("omnisynth.validate.models.results", 8),  # from . import: the sibling module
        ("omnisynth.validate.models.camera_files.kalibr", 9),  # from .package import module
        ("omnisynth.validate.records", 10),  # .. from a module: the grandparent package
        ("omnisynth.render.cameras.base", 13),  # if TYPE_CHECKING
        ("omnisynth.core.geometry", 16),  # in try; not its parents' __init__
        ("omnisynth.render.scene", 20),  # a string constant naming a module
        ("omnisynth.validate", 24),  # an explicit import of a package: its __init__ runs
        ("omnisynth.render.cameras", 25),  # the name is a module
        ("omnisynth.render", 25),  # the name is not a module: its package
        ("omnisynth.render.spec", 27),  # importlib.import_module
        ("omnisynth.validate.validation", 32),  # in a method
        ("omnisynth", 33),  # from omnisynth import load: a name of the package's __init__
    ]
    # In a package's __init__, "." is the package itself; no module imports itself.
    init = "from . import camera_files\nfrom .results import read_result\nNAME = " \
           "'omnisynth.validate.models'\n"
    assert imports_of("omnisynth.validate.models", init, KNOWN) == [
        ("omnisynth.validate.models.camera_files", 1), ("omnisynth.validate.models.results", 2)]
    assert imports_of("omnisynth.render.scene", "import numpy\nimport render.spec\n"
                      "X = 'omnisynth'\n", KNOWN) == []


def test_a_planted_upward_import_fails():
    source, target = "omnisynth.render.scene", "omnisynth.validate.validation"
    planted = "def planted():\n    from omnisynth.validate.validation import validate_dataset\n"
    graph = real_graph().copy()
    assert source in graph.modules and target in graph.modules
    path = graph.modules[source].path.as_posix()
    reaches_back = source in _reachable(graph, target)
    found = imports_of(source, planted, set(graph.modules))
    assert found == [(target, 2)]
    for name, line in found:
        graph.add(source, name, f"{path}:{line}")

    upward = upward_imports(graph)
    assert f"{path}:2: {source} (layer 2) imports {target} (layer 7)" in upward
    if reaches_back:
        assert any(" -> ".join([source, target]) in line for line in cycle_report(graph))


def test_a_planted_cycle_fails():
    sources = {  # three modules of a made-up tree: a -> b -> c -> a, and c -> b
        "omnisynth.core.a": "from omnisynth.core import b\n",
        "omnisynth.core.b": "def f():\n    from . import c\n",
        "omnisynth.core.c": "import importlib\n\nimportlib.import_module('omnisynth.core.a')\n"
                            "PLUGINS = ['omnisynth.core.b']\n",
    }
    graph = Graph({name: Module(name, Path(f"core/{name[-1]}.py"), False) for name in sources})
    for name, source in sources.items():
        for target, line in imports_of(name, source, set(sources)):
            graph.add(name, target, f"core/{name[-1]}.py:{line}")
    assert strongly_connected(graph) == [sorted(sources)]
    assert cycle_report(graph) == [
        "omnisynth.core.a -> omnisynth.core.b -> omnisynth.core.c -> omnisynth.core.a",
        "    omnisynth.core.a -> omnisynth.core.b: core/a.py:1",
        "    omnisynth.core.b -> omnisynth.core.c: core/b.py:2",
        "    omnisynth.core.c -> omnisynth.core.a: core/c.py:3",
        "omnisynth.core.b -> omnisynth.core.c -> omnisynth.core.b",
        "    omnisynth.core.b -> omnisynth.core.c: core/b.py:2",
        "    omnisynth.core.c -> omnisynth.core.b: core/c.py:4",
    ]


def _reachable(graph: Graph, start: str) -> set[str]:
    seen = {start}
    todo = [start]
    while todo:
        for target in graph.edges.get(todo.pop(), {}):
            if target not in seen:
                seen.add(target)
                todo.append(target)
    return seen
