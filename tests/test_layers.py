"""The package's layers (STYLE.md, "a layout that follows the data": dependencies point down).

Every ``e2eplan/**/*.py`` is parsed with :mod:`ast`; every import of the package, at module level
or inside a function (a lazy import), is an edge module → module. The test fails on

- an import cycle between modules (a strongly connected component of more than one module) or
  between top-level packages, and
- an import from a lower layer into a higher one (a module of layer i importing one of layer j > i),

and prints each offending edge as ``file:line  module -> module``. Imports under
``if TYPE_CHECKING:`` are not edges: they never run, they only name a type for the annotations.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "e2eplan"

LAYERS: list[tuple[str, ...]] = [
    # the version and the leaves everything may use: error types, the config field helper, the array namespace Ops,
    # the numba kernel decorator
    ("e2eplan", "e2eplan.errors", "e2eplan.fields", "e2eplan.ops", "e2eplan.kernel"),
    # generic machinery: HDF5 artifacts (hashes, schemas, output paths, reading and writing), the generic
    # config loader, workers, file locks, signals that stop a stage, the stage registry (it knows no stage;
    # the CLI collects them), what the tools print
    ("e2eplan.hashing", "e2eplan.schemas", "e2eplan.outputs", "e2eplan.artifacts", "e2eplan.configlib", "e2eplan.parallel",
     "e2eplan.lock", "e2eplan.signals", "e2eplan.registry", "e2eplan.show"),
    # the maths core: trajectories (MINCO, time map, flatness) and exact geometry, neither needs the other
    ("e2eplan.traj", "e2eplan.geometry"),
    # built on traj: planning frames and heading rules, the episode endpoint rule, the optimisation layer
    ("e2eplan.frames", "e2eplan.episodes", "e2eplan.opt"),
    # the stages in pipeline order, each may read the artifacts of the ones before it:
    # gen-worlds, record-experts, build-primitives, render-dataset
    ("e2eplan.world",),
    ("e2eplan.expert",),
    ("e2eplan.primitives",),
    ("e2eplan.render",),
    # the ``common`` section (N, λ, limits, ρ, radius, horizon, camera): made of opt's limits and
    # render's camera, read back from a model file by the model
    ("e2eplan.common",),
    # the network, its planner and the model file (uses the camera and the primitive library)
    ("e2eplan.model",),
    # fitting a model and flying one: neither needs the other
    ("e2eplan.train", "e2eplan.sim"),
    # DAgger flies the model (sim) and reads the datasets it trains on
    ("e2eplan.aggregate",),
    # the benchmark runs everything below
    ("e2eplan.bench",),
    # the Params aggregate: one section per stage, so it imports every stage's config
    ("e2eplan.config",),
    # the command line on top; nothing imports it but the console command (entry) and ``python -m e2eplan``
    ("e2eplan.cli", "e2eplan.entry", "e2eplan.__main__"),
]
"""Layers, lowest first. A module belongs to the layer of its longest listed prefix
(``e2eplan.sim.planners.learned`` → ``e2eplan.sim``; ``e2eplan`` is the ``__init__`` only). Modules of one layer may import each other
(no cycles); a module may import any lower layer, never a higher one."""

ALLOWED: dict[tuple[str, str], str] = {
    # (importer, imported): the one-line reason it stays for now (issue "layers in order")
}
"""Known upward edges kept for now, each with why; the test fails on any edge not listed and on
a listed edge that is gone (remove it here)."""


@dataclass(frozen=True)
class Edge:
    src: str
    dst: str
    path: Path
    line: int
    lazy: bool

    def __str__(self) -> str:
        where = f"{self.path.relative_to(PACKAGE.parent)}:{self.line}"
        return f"{where}  {self.src} -> {self.dst}{'  (lazy)' if self.lazy else ''}"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the import nodes under ``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            t = node.test
            name = t.id if isinstance(t, ast.Name) else t.attr if isinstance(t, ast.Attribute) else None
            if name == "TYPE_CHECKING":
                for stmt in node.body:
                    skip.update(id(n) for n in ast.walk(stmt))
    return skip


def edges_of(name: str, path: Path, known: dict[str, Path]) -> list[Edge]:
    """Every import of the package in one file, module level and lazy."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    skip = _type_checking_nodes(tree)
    lazy_ids = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                for n in ast.walk(f)}
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: list[Edge] = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # ``from e2eplan.train import checkpoint`` imports the submodule
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod for a in node.names]
        for t in dict.fromkeys(targets):
            if t == "e2eplan" or t.startswith("e2eplan."):
                while t not in known and "." in t:  # ``import e2eplan.x.y`` of an attribute path
                    t = t.rpartition(".")[0]
                if t != name:
                    out.append(Edge(name, t, path, node.lineno, id(node) in lazy_ids))
    return out


def import_graph() -> list[Edge]:
    known = modules()
    return [e for name, path in known.items() for e in edges_of(name, path, known)]


def layer_of(module: str) -> int:
    best, best_len = -1, -1
    for i, layer in enumerate(LAYERS):
        for prefix in layer:
            # the root package stands for its ``__init__`` alone, not for everything under it
            if (module == prefix or (prefix != "e2eplan" and module.startswith(prefix + "."))) and len(prefix) > best_len:
                best, best_len = i, len(prefix)
    return best


def cycles(edges: list[Edge]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.src, set()).add(e.dst)
        graph.setdefault(e.dst, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on_stack.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        found.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = counter
                counter += 1
                stack.append(w)
                on_stack.add(w)
                work.append((w, iter(sorted(graph[w]))))
            elif w in on_stack:
                low[v] = min(low[v], index[w])
    return found


@pytest.fixture(scope="module")
def graph() -> list[Edge]:
    return import_graph()


def test_every_module_has_a_layer():
    missing = [m for m in modules() if layer_of(m) < 0]
    assert not missing, "modules in no layer (add them to LAYERS): " + ", ".join(missing)


def test_the_walk_sees_lazy_and_relative_imports(graph):
    """The walker must see what it checks: a known lazy import and a known module-level one."""
    pairs = {(e.src, e.dst, e.lazy) for e in graph}
    assert ("e2eplan.sim.loop", "e2eplan.render", True) in pairs  # inside fly()
    assert ("e2eplan.opt.layer", "e2eplan.traj.minco_torch", False) in pairs
    assert all(e.dst in modules() for e in graph)


def test_the_checks_catch_a_cycle_and_an_upward_edge():
    """On made-up edges: a three-module cycle is one component; an expert → bench import is upward."""
    f = PACKAGE / "config.py"
    made_up = [Edge("e2eplan.a", "e2eplan.b", f, 1, False), Edge("e2eplan.b", "e2eplan.c", f, 2, True),
               Edge("e2eplan.c", "e2eplan.a", f, 3, False), Edge("e2eplan.c", "e2eplan.d", f, 4, False)]
    assert cycles(made_up) == [["e2eplan.a", "e2eplan.b", "e2eplan.c"]]
    assert layer_of("e2eplan.expert.planner") < layer_of("e2eplan.bench.config")
    assert layer_of("e2eplan.sim.planners.learned") == layer_of("e2eplan.sim")
    assert layer_of("e2eplan.configlib") < layer_of("e2eplan.world") < layer_of("e2eplan.config")
    assert layer_of("e2eplan.not_listed") == -1


def test_no_import_cycles(graph):
    comps = cycles(graph)
    lines = []
    for comp in comps:
        members = set(comp)
        lines.append("cycle: " + " <-> ".join(comp))
        lines += [f"  {e}" for e in graph if e.src in members and e.dst in members]
    assert not comps, "import cycles between modules:\n" + "\n".join(lines)


def test_no_cycles_between_packages(graph):
    """Packages of one layer (train and sim, traj and geometry, ...) must not need each other either:
    the nine-package cycle through ``e2eplan.config`` (every stage importing the Params aggregate)
    must not come back."""
    top = lambda m: ".".join(m.split(".")[:2])  # noqa: E731
    lifted = [Edge(top(e.src), top(e.dst), e.path, e.line, e.lazy) for e in graph
              if top(e.src) != top(e.dst) and (e.src, e.dst) not in ALLOWED]
    comps = cycles(lifted)
    lines = []
    for comp in comps:
        lines.append("package cycle: " + " <-> ".join(comp))
        # the edges that close it: the ones not pointing down
        lines += [f"  {e}" for e in graph if top(e.src) in comp and top(e.dst) in comp and top(e.src) != top(e.dst)
                  and layer_of(e.dst) >= layer_of(e.src)]
    assert not comps, "import cycles between packages:\n" + "\n".join(lines)


def test_dependencies_point_down(graph):
    upward = [e for e in graph if layer_of(e.dst) > layer_of(e.src)]
    new = [e for e in upward if (e.src, e.dst) not in ALLOWED]
    assert not new, "imports from a lower layer into a higher one:\n" + "\n".join(f"  {e}" for e in new)
    gone = sorted(set(ALLOWED) - {(e.src, e.dst) for e in upward})
    assert not gone, "allow-listed edges that no longer exist (remove them from ALLOWED): " + ", ".join(
        f"{a} -> {b}" for a, b in gone)


def test_the_maths_core_needs_nothing_of_the_package(graph):
    """STYLE.md: traj needs nothing of the package, and neither traj nor geometry needs the other
    (both may use the leaves: the version, the error types, the array namespace Ops)."""
    leaves = set(LAYERS[0])
    core = ("e2eplan.traj", "e2eplan.geometry")
    pkg = lambda m: next((c for c in core if m == c or m.startswith(c + ".")), None)  # noqa: E731
    bad = [e for e in graph if pkg(e.src) and e.dst not in leaves and pkg(e.dst) != pkg(e.src)]
    assert not bad, "the maths core imports from the package:\n" + "\n".join(f"  {e}" for e in bad)


def layer_picture() -> str:
    """The layers bottom-up, each with its modules and how many imports it makes into each lower layer."""
    graph = import_graph()
    mods = modules()
    lines = []
    for i, layer in enumerate(LAYERS):
        names = sorted(m for m in mods if layer_of(m) == i)
        down: dict[int, int] = {}
        for e in graph:
            if layer_of(e.src) == i and layer_of(e.dst) < i:
                down[layer_of(e.dst)] = down.get(layer_of(e.dst), 0) + 1
        uses = ", ".join(f"L{j} ×{n}" for j, n in sorted(down.items())) or "nothing"
        lines.append(f"L{i:<2} {' '.join(layer)}  ({len(names)} modules; imports {uses})")
    up = [e for e in graph if layer_of(e.dst) > layer_of(e.src)]
    lines.append(f"{len(graph)} imports, {len(cycles(graph))} cycles, {len(up)} upward")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m tests.test_layers: the layer picture
    print(layer_picture())
