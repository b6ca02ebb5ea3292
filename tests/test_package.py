"""The package as a whole: no import cycle (modules form a DAG along the data flow), and a
test layout that mirrors src/rmvm.

Every ``import`` and ``from ... import`` in ``src/rmvm`` counts, at module level or inside a
function (a lazy import that closes a cycle is still a cycle), except those under
``if TYPE_CHECKING:``. ``from a.b import c`` depends on ``a.b.c`` when that is a module and on
``a.b`` otherwise; a parent package is not an implicit dependency of its submodules.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "rmvm"


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imported(tree: ast.AST, module: str, is_package: bool, known: set[str]) -> set[str]:
    """Modules of the package that ``tree`` (the source of ``module``) imports."""
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # ``from pkg import submodule`` needs the submodule (its package is imported
            # first anyway, as for any submodule); ``from module import name``, the module.
            subs = {f"{target}.{alias.name}" for alias in node.names} & known
            found.update(subs)
            if len(subs) < len(node.names):
                found.add(target)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return {name for name in found if name in known and name != module}


def import_graph() -> dict[str, set[str]]:
    """Module name -> the package's modules it imports."""
    modules = _modules()
    known = set(modules)
    return {name: _imported(ast.parse(path.read_text(encoding="utf-8")), name,
                            path.name == "__init__.py", known)
            for name, path in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(out)


def test_no_import_cycle() -> None:
    found = cycles(import_graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_no_submodule_imports_the_package_root() -> None:
    graph = import_graph()
    offenders = sorted(m for m, deps in graph.items() if m != PACKAGE and PACKAGE in deps)
    assert not offenders, f"modules importing the package root {PACKAGE!r}: {offenders}"


@pytest.mark.parametrize("graph, expected", [
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"b"}, "b": {"a"}, "c": {"a"}}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"d"} - {"d"}}, [["a", "b", "c"]]),
])
def test_cycle_finder_known_answers(graph: dict[str, set[str]], expected: list) -> None:
    assert cycles(graph) == expected


def test_graph_sees_lazy_and_relative_imports(tmp_path: Path) -> None:
    source = ("from __future__ import annotations\nfrom typing import TYPE_CHECKING\n"
              "from . import b\nif TYPE_CHECKING:\n    from rmvm import c\n"
              "def f():\n    from rmvm.d import e\n    from rmvm import x\n")
    tree = ast.parse(source)
    known = {"rmvm", "rmvm.a", "rmvm.b", "rmvm.c", "rmvm.d", "rmvm.d.e"}
    assert _imported(tree, "rmvm.a", False, known) == {"rmvm", "rmvm.b", "rmvm.d.e"}


def test_tests_mirror_the_package() -> None:
    """``tests/[SUB/]test_NAME[_ASPECT].py`` tests ``src/rmvm/[SUB/]NAME.py`` (or the
    subpackage ``SUB`` itself when ``NAME == SUB``); ``tests/test_package.py`` the whole,
    ``tests/test_examples.py`` the scripts of ``examples/``."""
    tests = Path(__file__).resolve().parent
    orphans = []
    for path in sorted(tests.rglob("test_*.py")):
        rel = path.relative_to(tests)
        sub = rel.parts[:-1]
        name = rel.stem[len("test_"):]
        here = SRC / PACKAGE / Path(*sub)
        candidates = {p.stem for p in here.glob("*.py") if p.stem != "__init__"}
        candidates |= {p.name for p in here.iterdir() if (p / "__init__.py").is_file()}
        if sub:
            candidates.add(sub[-1])
        elif name in ("package", "examples"):
            continue
        if not here.is_dir() or not any(name == c or name.startswith(c + "_")
                                        for c in candidates):
            orphans.append(str(rel))
    assert not orphans, f"test files that mirror no module of src/{PACKAGE}: {orphans}"


#: The data flow, first to last: a module may import only modules of earlier layers (or of
#: its own subpackage); ``docs/architecture.md`` draws the same order.
LAYERS: tuple[frozenset[str], ...] = tuple(frozenset(layer.split()) for layer in (
    "_version _errors _json _npzio _imports _text _progress",
    "geometry",
    "mesh",
    "mesh_io transforms",
    "laplacian",
    "spectrum",
    "cache parallel",
    "batch damage",
    "stats matching signatures",
    "fmaps",
    "pooling correspondence",
    "model",
    "weighting",
    "classifier",
    "presets persistence explanation",
    "diagnosis datasets synthetic",
    "evaluation",
    "cli",
    "__main__",
))


def _layer(module: str) -> int:
    top = module.split(".")[1]
    return next(i for i, names in enumerate(LAYERS) if top in names)


def test_imports_follow_the_data_flow() -> None:
    graph = import_graph()
    modules = [m for m in graph if m != PACKAGE]
    unplaced = sorted({m.split(".")[1] for m in modules} - set().union(*LAYERS))
    assert not unplaced, f"modules missing from LAYERS: {unplaced}"
    backward = sorted(f"{m} -> {d}" for m in modules for d in graph[m]
                      if d != PACKAGE and m.split(".")[1] != d.split(".")[1]
                      and _layer(d) >= _layer(m))
    assert not backward, "imports against the data flow: " + "; ".join(backward)
