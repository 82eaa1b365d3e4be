"""No import circle between files: every module of `chocaff` and `renderers` is parsed (not imported), its
imports resolved to the module file they load, and the graph must have no cycle.

Why a file-level rule and not only the stage rule below: two modules of one stage that import
each other (even lazily, inside a function) cannot be read, tested or replaced one at a time, and whichever
is imported first sees the other half-initialised. Counted: module-level and function-level imports,
`from x import y` resolved to `x/y.py` when y is a module, else to `x`. Not counted: imports under
`if TYPE_CHECKING:` (annotations only, never executed) and the implicit import of a module's parent packages
(Python runs `a/__init__.py` before `a/b.py` whatever `a/b.py` imports).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("chocaff", "renderers")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    """Every module of the two packages: dotted name -> file."""
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement that can run: anywhere in the file except the body of `if TYPE_CHECKING:`."""
    out: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return out


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The known module a dotted name loads (the longest known prefix), None outside the two packages."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in known:
            return candidate
    return None


def import_graph(known: dict[str, Path] | None = None) -> dict[str, set[str]]:
    """module -> the modules of the two packages its code imports."""
    known = modules() if known is None else known
    graph: dict[str, set[str]] = {}
    for mod, path in known.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        edges: set[str] = set()
        for node in _imports(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                # `from x import y`: the module x.y when y is one, else x itself
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
            for target in targets:
                resolved = _resolve(target, known)
                if resolved is not None and resolved != mod:
                    edges.add(resolved)
        graph[mod] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """Each strongly connected group of two or more modules (Tarjan), as a sorted tuple, sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[tuple[str, ...]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(tuple(sorted(group)))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return sorted(found)


def test_no_import_circle_between_files():
    found = cycles(import_graph())
    assert not found, "import circles between files: " + "; ".join(" <-> ".join(c) for c in found)


# ---- the checker itself, on small made-up trees (the oracle: cycles drawn by hand)


def _tree(tmp: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        p = tmp / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    out = {}
    for p in sorted(tmp.rglob("*.py")):
        parts = list(p.relative_to(tmp).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


@pytest.mark.parametrize("files, expected", [
    ({"pkg/__init__.py": "", "pkg/a.py": "from pkg import b\n", "pkg/b.py": "def f():\n    import pkg.a\n"},
     [("pkg.a", "pkg.b")]),  # a lazy import inside a function closes the circle too
    ({"pkg/__init__.py": "", "pkg/a.py": "from pkg.b import thing\n",
      "pkg/b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.a import X\nthing = 1\n"},
     []),  # annotations only: not a circle
    ({"pkg/__init__.py": "", "pkg/a.py": "from .b import thing\n", "pkg/b.py": "from . import c\n",
      "pkg/c.py": "from pkg.a import y\n"},
     [("pkg.a", "pkg.b", "pkg.c")]),  # relative imports resolved; three files round
    ({"pkg/__init__.py": "from pkg.a import x\n", "pkg/a.py": "x = 1\n"}, []),  # a parent package is not an edge
])
def test_the_checker_finds_exactly_the_circles(tmp_path, files, expected):
    assert cycles(import_graph(_tree(tmp_path, files))) == expected


# --------------------------------------------------------------------------- the stage rules
# Stricter than the file rule: every import counts, `if TYPE_CHECKING:` ones included.


def _absolute_imports(path: Path) -> list[str]:
    """Every module an import statement in `path` names absolutely (anywhere in the file; relative ones left out)."""
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.append(node.module)
    return names


def test_renderers_import_nothing_from_chocaff():
    for path in (ROOT / "renderers").rglob("*.py"):
        names = _absolute_imports(path)
        assert not any(n == "chocaff" or n.startswith("chocaff.") for n in names), f"{path} imports {names}"


def _stage_imports() -> dict[str, set[str]]:
    """package stage -> stages it imports (parsed, so lazy imports inside functions count too)."""
    edges: dict[str, set[str]] = {}
    pkg = ROOT / "chocaff"
    for path in pkg.rglob("*.py"):
        parts = path.relative_to(pkg).parts
        if len(parts) < 2:
            continue
        src = parts[0]
        for mod in _absolute_imports(path):
            p = mod.split(".")
            if p[0] == "chocaff" and len(p) > 1 and p[1] != src and not p[1].startswith("_"):
                edges.setdefault(src, set()).add(p[1])
    return edges


def test_stages_import_each_other_without_cycles():
    edges = _stage_imports()
    assert not cycles(edges), edges  # no stage imports itself (p[1] != src), so circles are groups of two or more
    assert not edges.get("core"), "chocaff.core is the bottom layer inside chocaff"
