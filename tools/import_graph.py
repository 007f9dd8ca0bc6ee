"""Import arrows between the modules of dct_sim, and the circles among them.

    .venv/bin/python tools/import_graph.py [--lazy] [--edges]

Reads every ``dct_sim/**/*.py`` with ``ast`` (nothing is imported). An arrow A -> B is an
``import dct_sim.B`` / ``from dct_sim.B import ...`` in A (``from dct_sim import B`` counts as
B when B is a module); by default only module-level imports, with ``--lazy`` also those inside
functions (never those under ``if TYPE_CHECKING:``). Prints the number of modules and arrows, then each circle (a strongly connected
set of two or more modules) with the arrows that close it. Exit 1 when there is a circle.
"""
from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "dct_sim"


def module_names() -> dict[str, Path]:
    out = {}
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def arrows(modules: dict[str, Path], lazy: bool) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):           # typing-only imports are no arrows at run time
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                node.body = []
        nodes = ast.walk(tree) if lazy else iter(tree.body)
        for node in nodes:
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name and t != PACKAGE:
                    graph[name].add(t)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of two or more modules (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="import arrows and circles among dct_sim's modules")
    ap.add_argument("--lazy", action="store_true", help="count imports inside functions too")
    ap.add_argument("--edges", action="store_true", help="print every arrow")
    args = ap.parse_args(argv)
    modules = module_names()
    graph = arrows(modules, args.lazy)
    n = sum(len(v) for v in graph.values())
    kind = "module-level and lazy" if args.lazy else "module-level"
    print(f"{len(modules)} modules, {n} {kind} import arrows")
    if args.edges:
        for a in sorted(graph):
            for b in sorted(graph[a]):
                print(f"  {a} -> {b}")
    found = circles(graph)
    for comp in found:
        inside = [f"{a} -> {b}" for a in comp for b in sorted(graph[a]) if b in comp]
        print(f"circle of {len(comp)}: " + "; ".join(inside))
    print(f"{len(found)} import circles")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
