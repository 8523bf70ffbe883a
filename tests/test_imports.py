"""No import circles between the modules of cellsheet and its built-in rules.

Every module (a ``.py`` file; a package is its ``__init__.py``) of ``cellsheet`` and of
``cellsheet_rules`` is a node, and every import statement in it is an edge, wherever it
stands: at the top, inside a function or a method, under ``try``. A lazy import inside a
function counts like any other, because that is how a circle hides: it breaks only when the
import happens to run while the other module is half initialised.

The edges, precisely:

* ``import a.b.c``, and ``from a.b import c`` where ``a.b.c`` is a module: an edge to
  ``a.b.c``. ``from a.b import name`` where ``name`` is not a module: an edge to ``a.b`` (its
  ``__init__`` defines or re-exports the name). Relative imports are resolved first.
* Importing ``a.b.c`` also runs the ``__init__`` of ``a`` and of ``a.b``: an edge to each of
  these packages unless it contains the importing module. A module inside a package is only
  ever run after that package's ``__init__`` has begun, so a package's ``__init__`` importing
  its submodules, and those submodules importing their siblings, is not a circle. A module
  outside the package that imports one of its submodules depends on the whole ``__init__``
  and everything it imports (the re-exports), so that is an edge.
* Imports under ``if TYPE_CHECKING:`` are not edges: they never run (annotations only).
* Imports of anything else (numpy, the standard library) are ignored.

A circle is reported as one shortest loop through it, each step with its file and line.
"""

from __future__ import annotations

import ast
from collections import deque
from pathlib import Path

import pytest

import cellsheet
import cellsheet_rules

PACKAGES = [Path(cellsheet.__file__).parent, Path(cellsheet_rules.__file__).parent]


def modules(roots) -> dict[str, tuple[Path, str, bool]]:
    """Dotted name -> (file, its path as shown, is a package) for every module under the
    package directories ``roots``."""
    out = {}
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            shown = path.relative_to(root.parent)
            parts = list(shown.with_suffix("").parts)
            package = parts[-1] == "__init__"
            if package:
                parts.pop()
            out[".".join(parts)] = (path, str(shown), package)
    return out


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST):
    """Every Import / ImportFrom node that can run (all but ``if TYPE_CHECKING:`` bodies)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                todo.extend(child.orelse)
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child
            todo.append(child)


def import_graph(mods) -> dict[str, dict[str, str]]:
    """module -> {imported module: "file:line" of the first import that makes the edge}."""
    graph = {}
    for name, (path, shown, package) in mods.items():
        here = name if package else name.rpartition(".")[0]
        edges: dict[str, str] = {}

        def add(target: str, where: str) -> None:
            parts = target.split(".")
            for k in range(1, len(parts) + 1):
                mod = ".".join(parts[:k])
                if mod not in mods or mod == name:
                    continue
                if k < len(parts) and (name == mod or name.startswith(mod + ".")):
                    continue  # a package that contains the importer
                edges.setdefault(mod, where)

        for node in _imports(ast.parse(path.read_text(), filename=str(path))):
            where = f"{shown}:{node.lineno}"
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(alias.name, where)
                continue
            if node.level:
                base = here.split(".")[:len(here.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                add(sub if sub in mods else source, where)
        graph[name] = edges
    return graph


def tangles(graph) -> list[list[str]]:
    """The strongly connected sets of two or more modules (each reaches every other)."""
    index, low, stack, on, comps = {}, {}, [], set(), []
    counter = 0
    for start in sorted(graph):  # Tarjan's algorithm, iteratively
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    comps.append(sorted(comp))
    return sorted(comps)


def shortest_loop(graph, tangle: list[str]) -> list[str]:
    """A shortest loop from the tangle's first module back to it, inside the tangle."""
    first, inside = tangle[0], set(tangle)
    came = {first: None}
    queue = deque([first])
    while queue:  # breadth first
        v = queue.popleft()
        if v != first and first in graph[v]:
            break
        for w in sorted(graph[v]):
            if w in inside and w not in came:
                came[w] = v
                queue.append(w)
    path = [v]
    while came[path[-1]] is not None:
        path.append(came[path[-1]])
    return path[::-1] + [first]


def circles(graph) -> list[list[str]]:
    return [shortest_loop(graph, t) for t in tangles(graph)]


def describe(graph, tangle) -> str:
    loop = shortest_loop(graph, tangle)
    return " -> ".join(loop) + "\n    " + "\n    ".join(
        f"{a} -> {b}  ({graph[a][b]})" for a, b in zip(loop, loop[1:])) + \
        ("\n    (the circle takes in " + ", ".join(tangle) + ")" if len(tangle) > 2 else "")


def test_no_import_circles():
    graph = import_graph(modules(PACKAGES))
    assert len(graph) > 50 and "cellsheet.geometry.geometry" in graph  # the walk found them
    found = tangles(graph)
    assert not found, "import circles:\n" + "\n".join(describe(graph, t) for t in found)


# -- the rules above, on packages made for the purpose ------------------------------------------
def write(root: Path, files: dict[str, str]) -> list[Path]:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return [root / "pkg"]


@pytest.mark.parametrize("files, loop", [
    ({"pkg/__init__.py": "", "pkg/a.py": "from . import b\n",
      "pkg/b.py": "def f():\n    from .a import g\n"},  # lazy, inside a function
     ["pkg.a", "pkg.b", "pkg.a"]),
    ({"pkg/__init__.py": "", "pkg/a.py": "import pkg.b\n",
      "pkg/b.py": "class C:\n    def m(self):\n        try:\n            from . import a\n"
                  "        except ImportError:\n            pass\n"},
     ["pkg.a", "pkg.b", "pkg.a"]),
    ({"pkg/__init__.py": "", "pkg/sub/__init__.py": "from .x import thing\n",
      "pkg/sub/x.py": "from ..y import v\nthing = 1\n", "pkg/y.py": "from .sub.z import w\nv = 1\n",
      "pkg/sub/z.py": "w = 1\n"},
     ["pkg.sub", "pkg.sub.x", "pkg.y", "pkg.sub"]),  # importing sub.z runs sub/__init__
    ({"pkg/__init__.py": "from .a import A\nfrom .b import B\n",
      "pkg/a.py": "from .b import B\nA = 1\n", "pkg/b.py": "B = 2\n"},
     None),  # an __init__ re-exporting submodules that import their siblings
    ({"pkg/__init__.py": "from .a import A\n", "pkg/a.py": "A = 1\n",
      "pkg/b.py": "from . import A\n"},
     None),  # b takes a name from the __init__, which does not import b
    ({"pkg/__init__.py": "from .a import A\n__version__ = '1'\n",
      "pkg/a.py": "def f():\n    from . import __version__\nA = 1\n"},
     ["pkg", "pkg.a", "pkg"]),  # a name from the __init__ that imports the module
    ({"pkg/__init__.py": "", "pkg/a.py": "from typing import TYPE_CHECKING\nfrom . import b\n",
      "pkg/b.py": "import typing\nif typing.TYPE_CHECKING:\n    from .a import A\n"},
     None),  # annotations only
])
def test_the_rules_of_the_walk(tmp_path, files, loop):
    graph = import_graph(modules(write(tmp_path, files)))
    found = circles(graph)
    assert found == ([] if loop is None else [loop]), \
        "\n".join(describe(graph, t) for t in tangles(graph)) or "no circle"
