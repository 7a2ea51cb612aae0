"""The import graph of knitcap/: arrows only point down the layers, and no module imports itself
back (no cycle), function-level imports included (docs: ../shared/DESIGN.md, "Rules of the house").

The graph is read from the code with ``ast`` (every ``import`` and ``from ... import`` anywhere in
a module, relative ones resolved). Run this file as a script to print the graph.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "knitcap"

# lowest first; a module may import its own layer's modules and any lower layer's
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "checks", "lazy", "fileio", "seeds", "store"),
    ("geometry",),
    ("head",),
    ("policy",),
    ("outcome", "contract"),
    ("learn", "worlds"),  # peers that never import each other
    ("studies", "console", "report", "demo"),
    ("cli", "__main__", "__init__", "_gymnasium"),
)
PEERS_APART = {frozenset({"learn", "worlds"})}
# Being removed by the cloth world's redesign (issue 13); each entry must still be found, so that
# the list empties as the code is mended (a stale entry fails the test too).
KNOWN_UPWARD: set[str] = set()
KNOWN_CYCLES: list[list[str]] = []


def group_of(module: str) -> str:
    """``knitcap.learn.session`` -> ``learn``; ``knitcap`` -> ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def layer_of(group: str) -> int:
    for i, groups in enumerate(LAYERS):
        if group in groups:
            return i
    raise AssertionError(f"knitcap.{group} is in no layer of tests/test_layers.py: add it")


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """The knitcap modules ``path`` imports (anywhere in it)."""
    mod = module_name(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "knitcap")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            if target.split(".")[0] != "knitcap":
                continue
            base_dir = ROOT.parent / target.replace(".", "/")
            subs = [
                a.name
                for a in node.names
                if (base_dir / f"{a.name}.py").exists() or (base_dir / a.name).is_dir()
            ]
            # "from knitcap.learn import snapshot" imports the module knitcap.learn.snapshot
            out.update(f"{target}.{name}" for name in subs)
            if len(subs) < len(node.names):
                out.add(target)
    return out


def graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in ROOT.rglob("*.py")}
    edges: dict[str, set[str]] = defaultdict(set)
    for mod, path in modules.items():
        for target in imports_of(path):
            # an import of a package means its __init__; keep only modules that exist
            while target not in modules and "." in target:
                target = target.rpartition(".")[0]
            if target in modules and target != mod:
                edges[mod].add(target)
        edges.setdefault(mod, set())
    return edges


def upward_arrows(edges: dict[str, set[str]]) -> list[str]:
    bad = []
    for a, targets in edges.items():
        ga = group_of(a)
        for b in targets:
            gb = group_of(b)
            if ga == gb:
                continue
            if frozenset({ga, gb}) in PEERS_APART:
                bad.append(f"{a} -> {b} (knitcap.{ga} and knitcap.{gb} never import each other)")
            elif layer_of(gb) > layer_of(ga):
                bad.append(f"{a} -> {b} (points up: {ga} is below {gb})")
    return sorted(bad)


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(10_000)

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_every_package_has_a_layer() -> None:
    for path in ROOT.iterdir():
        if path.name.startswith((".", "_")) and path.name not in ("__init__.py", "__main__.py"):
            continue
        if path.suffix == ".py" or (path.is_dir() and (path / "__init__.py").exists()):
            layer_of(path.stem)


def test_no_arrow_points_up() -> None:
    bad = upward_arrows(graph())
    new = [b for b in bad if b not in KNOWN_UPWARD]
    assert not new, "imports that point up the layers:\n" + "\n".join(new)
    assert KNOWN_UPWARD <= set(bad), f"mended, take them off KNOWN_UPWARD: {KNOWN_UPWARD - set(bad)}"


def test_no_cycle() -> None:
    found = cycles(graph())
    new = [c for c in found if c not in KNOWN_CYCLES]
    assert not new, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in new)
    stale = [c for c in KNOWN_CYCLES if c not in found]
    assert not stale, f"mended, take them off KNOWN_CYCLES: {stale}"


def test_the_walk_sees_function_level_imports(tmp_path: Path) -> None:
    """The reader itself: a function-level import and a relative one are arrows."""
    pkg = ROOT  # read a real module that imports inside a function
    found = imports_of(pkg / "cli" / "learn_cmd.py")
    assert "knitcap.learn.session" in found  # imported inside the command function


if __name__ == "__main__":  # print the graph between groups, with counts
    e = graph()
    between: dict[tuple[str, str], int] = defaultdict(int)
    for a, ts in e.items():
        for b in ts:
            if group_of(a) != group_of(b):
                between[(group_of(a), group_of(b))] += 1
    for (a, b), n in sorted(between.items(), key=lambda kv: (layer_of(kv[0][0]), kv[0])):
        print(f"{a:>10} -> {b:<10} {n}")
    print("upward:", *upward_arrows(e) or ["none"], sep="\n  ")
    print("cycles:", *[" <-> ".join(c) for c in cycles(e)] or ["none"], sep="\n  ")
