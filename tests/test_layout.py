"""The package's layout: no import cycles among ``slung_env``'s modules.

The graph is read from the sources with ``ast`` (nothing is imported), and counts every
import statement: module level, inside functions and methods, under ``if``/``try``. An
edge ``a -> b`` means module ``a`` imports module ``b`` (``from pkg import name`` is an edge
to ``pkg.name`` where that is a module, else to ``pkg``).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def modules(root: str, package: str = "slung_env") -> dict:
    """``module name -> (path, is_package)`` of every source file under ``root/package``."""
    out = {}
    for dirpath, dirnames, files in os.walk(os.path.join(root, package)):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith((".", "__")))
        for f in sorted(files):
            if not f.endswith(".py"):
                continue
            path = os.path.join(dirpath, f)
            parts = os.path.relpath(path, root)[:-3].split(os.sep)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            out[".".join(parts)] = (path, is_package)
    return out


def import_graph(root: str, package: str = "slung_env") -> dict:
    """``module -> set of modules it imports`` within ``package`` (every import statement of
    the module, wherever it stands)."""
    mods = modules(root, package)

    def owner(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, (path, is_package) in mods.items():
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), path)
        here = name if is_package else name.rpartition(".")[0]
        targets = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")[: len(here.split(".")) - node.level + 1]
                    src = ".".join(base + ([node.module] if node.module else []))
                else:
                    src = node.module or ""
                targets += [f"{src}.{a.name}" if f"{src}.{a.name}" in mods else src
                            for a in node.names]
        graph[name] = {t for t in map(owner, targets)
                       if t is not None and t != name}
    return graph


def cycles(graph: dict) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), sorted."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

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
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def test_no_import_cycles_among_the_package_modules():
    graph = import_graph(ROOT)
    found = cycles(graph)
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_graph_sees_imports_inside_functions(tmp_path):
    """A cycle closed only by an import inside a function, a relative ``from . import``
    and a ``from pkg import submodule`` are all found."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub import b\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "b.py").write_text("import os\nfrom . import c\n")
    (pkg / "sub" / "c.py").write_text("def f():\n    if True:\n        from ..a import g\n")
    (pkg / "d.py").write_text("import pkg.a\n")
    graph = import_graph(str(tmp_path), "pkg")
    assert graph["pkg.a"] == {"pkg.sub.b"} and graph["pkg.sub.c"] == {"pkg.a"}
    assert graph["pkg.d"] == {"pkg.a"}
    assert cycles(graph) == [["pkg.a", "pkg.sub.b", "pkg.sub.c"]]
    (pkg / "sub" / "c.py").write_text("def f():\n    return 1\n")
    assert cycles(import_graph(str(tmp_path), "pkg")) == []


def test_the_config_imports_no_task():
    """``EnvConfig`` finds its task's groups through ``slung_env.registry``: importing the
    config loads nothing of the task layer (the tasks import the config, not the reverse)."""
    code = ("import sys, slung_env.config; "
            "print(sorted(m for m in sys.modules if m.startswith('slung_env.tasks')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"
