"""Imports between mavp's packages run one way: along the arrows drawn in docs/architecture.md.

Every module under src/mavp is parsed with ``ast``; an import counts wherever it is written (at
module level, inside a function, under ``if TYPE_CHECKING:``), and so does a string constant that
names a mavp module (the lazy-export tables of ``mavp.policy`` and ``mavp.localisation``). The
allowed imports are read from the mermaid drawing of docs/architecture.md, the one home of the
table: a package may import what it reaches along the arrows. ``RULES`` below are the invariants
the drawing itself must keep, so that an arrow added to the drawing cannot lift them.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "mavp"
DOC = ROOT / "docs" / "architecture.md"

# ``python -m mavp`` (``mavp/__main__.py``) runs the command line. The other top-level modules
# (``mavp/__init__.py``, the version, named ``mavp``; ``mavp/parallel.py``, the worker pools; any
# ``mavp/<name>.py``) stand beside the packages: any package may import them, and they import
# nothing of the packages (``foundation()``).
ENTRY = {"__main__": {"cli"}}

# (package, packages it must never import): the layering that the issue of the move set down
# and docs/architecture.md explains.
NO_SIM = ("deploy", "mapping", "localisation", "odometry", "policy", "control", "data", "robot", "geometry")
RULES = [(p, {"sim"}) for p in NO_SIM] + [
    ("localisation", {"control"}),                    # a pose source is the robot's interface, not the loop's
    ("policy", {"mapping", "localisation", "odometry"}),  # a policy sees a pose, never a map
    ("geometry", {"robot", "data"}),                  # the ground floor
]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_of(module: str) -> str:
    """The node of ``module`` in the drawing: ``mavp.sim.env`` -> ``sim``, ``mavp`` -> ``mavp``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "mavp"


@cache
def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def _resolve(name: str) -> str:
    """The longest prefix of ``name`` that is a mavp module (``mavp.sim.env.SimEnv`` -> ``mavp.sim.env``)."""
    parts = name.split(".")
    while parts and ".".join(parts) not in modules():
        parts.pop()
    return ".".join(parts) or name


def imports_of(path: Path, module: str | None = None) -> list[tuple[int, str]]:
    """(line, mavp module) for every import in the file, wherever it is written; ``module``: the
    file's module name (default: from its path under src/mavp)."""
    module = module or module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # ``from mavp import sim`` imports the package ``mavp.sim``, not ``mavp``
            found += [(node.lineno, f"{target}.{a.name}") for a in node.names]
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and re.fullmatch(r"mavp(\.\w+)+", node.value)):
            found.append((node.lineno, node.value))
    return [(line, _resolve(name)) for line, name in found if name == "mavp" or name.startswith("mavp.")]


@cache
def actual_edges() -> dict[tuple[str, str], list[str]]:
    """(package, imported package) -> where: ``src/mavp/x.py:12 imports mavp.y.z``."""
    edges: dict[tuple[str, str], list[str]] = {}
    for module, path in modules().items():
        src = package_of(module)
        for line, target in imports_of(path):
            dst = package_of(target)
            if dst != src:
                edges.setdefault((src, dst), []).append(f"{path.relative_to(ROOT)}:{line} imports {target}")
    return edges


@cache
def drawn_edges() -> frozenset[tuple[str, str]]:
    """The arrows ``a --> b`` (a may import b) of the mermaid block in docs/architecture.md."""
    text = DOC.read_text()
    blocks = re.findall(r"```mermaid\n(.*?)```", text, re.S)
    assert len(blocks) == 1, f"{DOC}: expected one mermaid block (the allowed imports), found {len(blocks)}"
    edges = set()
    for line in blocks[0].splitlines():
        line = re.sub(r"%%.*", "", line).strip()
        m = re.fullmatch(r"(\w+)\s*-->\s*(\w+)", line)
        if m:
            edges.add((m[1], m[2]))
        else:
            assert not line or re.fullmatch(r"(graph|flowchart) \w+|subgraph .*|end", line), \
                f"{DOC}: cannot read the drawing's line {line!r} (write one arrow 'a --> b' per line)"
    return frozenset(edges)


def reach(edges, start: str) -> set[str]:
    """The nodes reached from ``start`` along one or more arrows."""
    seen, todo = set(), [start]
    while todo:
        here = todo.pop()
        for a, b in edges:
            if a == here and b not in seen:
                seen.add(b)
                todo.append(b)
    return seen


@cache
def foundation() -> frozenset[str]:
    """The top-level modules beside the packages (``mavp``, ``parallel``, ...), ``__main__`` aside."""
    top = {package_of(m) for m, p in modules().items() if p.parent == SRC and p.name != "__init__.py"}
    return frozenset(top - set(ENTRY) | {"mavp"})


def allowed(package: str) -> set[str]:
    if package in foundation():
        return set(foundation()) - {package}
    return reach(drawn_edges(), package) | foundation() | ENTRY.get(package, set())


def cycles(edges) -> list[list[str]]:
    """One loop (``[a, b, a]``) for each set of nodes that lie on one; empty: the graph is acyclic."""
    found, covered = [], set()
    for node in sorted({a for a, _ in edges}):
        if node in covered or node not in reach(edges, node):
            continue
        parent, todo = {}, [node]  # breadth first from node, back to node: a shortest loop
        while todo:
            here = todo.pop(0)
            nexts = [b for a, b in sorted(edges) if a == here]
            if node in nexts:
                back = [here]
                while back[-1] != node:
                    back.append(parent[back[-1]])
                loop = back[::-1] + [node]
                break
            for b in nexts:
                if b not in parent:
                    parent[b] = here
                    todo.append(b)
        covered |= set(loop)
        found.append(loop)
    return found


def packages() -> set[str]:
    return {package_of(m) for m in modules()}


def test_the_drawing_names_every_package_and_only_packages():
    drawn = {n for edge in drawn_edges() for n in edge}
    missing = packages() - drawn - foundation() - set(ENTRY)
    assert not missing, f"packages without a place in {DOC.name}'s drawing: {sorted(missing)}"
    unknown = drawn - packages()
    assert not unknown, f"{DOC.name} draws packages that do not exist under src/mavp: {sorted(unknown)}"


def test_the_drawing_has_no_cycle_and_keeps_the_rules():
    assert not cycles(drawn_edges()), f"{DOC.name}'s drawing has cycles: {cycles(drawn_edges())}"
    broken = [f"{p} may import {sorted(allowed(p) & never)}" for p, never in RULES if allowed(p) & never]
    assert not broken, f"{DOC.name}'s drawing allows imports that must never be: {broken}"


def test_every_import_runs_along_the_drawing():
    wrong = [f"{src} -> {dst}: {where[0]}" + (f" (and {len(where) - 1} more)" if len(where) > 1 else "")
             for (src, dst), where in sorted(actual_edges().items()) if dst not in allowed(src)]
    assert not wrong, "imports against docs/architecture.md:\n  " + "\n  ".join(wrong)


def test_no_import_loop_between_packages():
    loops = cycles(set(actual_edges()))
    assert not loops, "package import loops: " + "; ".join(" -> ".join(c) for c in loops)


def test_the_reader_sees_every_kind_of_import(tmp_path):
    """The parser itself: function-level, relative, ``from mavp import pkg`` and lazy-table imports."""
    probe = tmp_path / "probe.py"
    probe.write_text("import mavp.sim.env\n"
                     "def f():\n    from ..control import runtime\n    from mavp import policy\n"
                     "LAZY = {'x': 'mavp.serve.session'}\n")
    got = {package_of(t) for _, t in imports_of(probe, "mavp.mapping.probe")}
    assert got == {"sim", "control", "policy", "serve"}
