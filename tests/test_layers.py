"""The layer rules, read from the source (``ast``), not from what happens to be imported:

- the engine imports nothing from nav, scenarios, experiments or the CLI;
- nav imports nothing from scenarios, experiments or the CLI;
- ``perception`` never imports ``rabrl_jax`` or ``jax``;
- no ``from X import _private`` across modules (``rabrl_jax`` and ``perception``);
- no import cycle among the modules of ``rabrl_jax`` and ``perception``, counting a package's
  ``__init__`` as a module: ``from . import name`` of a name the ``__init__`` defines, or of a
  subpackage whose ``__init__`` imports back, is an edge into that ``__init__``.

Every import counts, also those inside functions (a lazy import is still a dependency), except
those under ``if TYPE_CHECKING:``.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("rabrl_jax", "perception")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[_module_name(path)] = path
    return out


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _walk(tree: ast.AST):
    """Every node except the bodies of ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def _imports(name: str, path: Path):
    """``(target module, imported names or None, line)`` of every import in the module."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    for node in _walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, None, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield target, [a.name for a in node.names], node.lineno


@functools.cache
def _all_imports() -> dict[str, list]:
    """Every module's imports, parsed once, by the first test that needs them (not at
    collection, which every xdist worker does for every file)."""
    return {name: list(_imports(name, path)) for name, path in MODULES.items()}


def _resolve(target: str, names) -> list[str]:
    """The project modules an import depends on: ``from pkg import mod`` is the module
    ``pkg.mod`` when that is a module, else ``pkg``."""
    out = []
    if names:
        for n in names:
            sub = f"{target}.{n}"
            out.append(sub if sub in MODULES else target)
    else:
        out.append(target)
    return [m for m in out if m in MODULES or m.split(".")[0] in PACKAGES]


def _under(module: str, prefixes) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


LAYERS = [
    (
        "rabrl_jax.engine",
        ("rabrl_jax.nav", "rabrl_jax.scenarios", "rabrl_jax.experiments", "rabrl_jax.cli"),
    ),
    ("rabrl_jax.nav", ("rabrl_jax.scenarios", "rabrl_jax.experiments", "rabrl_jax.cli")),
    ("perception", ("rabrl_jax", "jax", "jaxlib")),
]


def _layer_violations(imports: dict, layer: str, forbidden) -> list[str]:
    return [
        f"{name}:{line} imports {target}"
        for name, found in imports.items()
        if _under(name, (layer,))
        for target, names, line in found
        if _under(target, forbidden) or any(_under(m, forbidden) for m in _resolve(target, names))
    ]


def _private_violations(imports: dict) -> list[str]:
    bad = []
    for name, found in imports.items():
        for target, names, line in found:
            if target.split(".")[0] not in PACKAGES:
                continue
            for n in names or []:
                if n.startswith("_") and not n.startswith("__") and target != name:
                    bad.append(f"{name}:{line} imports {n} from {target}")
            if names is None and any(p.startswith("_") for p in target.split(".")[1:]):
                bad.append(f"{name}:{line} imports the private module {target}")
    return bad


@pytest.mark.parametrize("layer, forbidden", LAYERS, ids=[layer for layer, _ in LAYERS])
def test_layer_imports_nothing_above_it(layer, forbidden):
    bad = _layer_violations(_all_imports(), layer, forbidden)
    assert not bad, f"{layer} must not import {forbidden}:\n" + "\n".join(bad)


def test_no_private_names_across_modules():
    bad = _private_violations(_all_imports())
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


def _graph() -> dict[str, set[str]]:
    graph = {name: set() for name in MODULES}
    for name in graph:
        for target, names, _ in _all_imports()[name]:
            for m in _resolve(target, names):
                if m in graph and m != name:
                    graph[name].add(m)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    """Every edge counts, a package's edges into its own submodules too: importing a package
    runs its ``__init__``, so a submodule that imports the package (or a sibling package whose
    ``__init__`` leads back) closes a real cycle, however the ``__init__`` re-exports."""
    cycles = _cycles(_graph())
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_the_checks_can_fail(tmp_path):
    """Each check finds a planted violation (so that the tests above are not vacuous): a lazy
    relative import of nav inside an engine function, a private name, perception importing
    jax, and a cycle."""
    engine = tmp_path / "rabrl_jax" / "engine"
    engine.mkdir(parents=True)
    src = "def f():\n    from ..nav import costmap\n    from .mdp import _Static\n"
    (engine / "fake.py").write_text(src)
    found = {"rabrl_jax.engine.fake": list(_imports("rabrl_jax.engine.fake", engine / "fake.py"))}
    assert sorted(t for t, _, _ in found["rabrl_jax.engine.fake"]) == [
        "rabrl_jax.engine.mdp",
        "rabrl_jax.nav",
    ]
    assert _layer_violations(found, *LAYERS[0])
    assert _private_violations(found) == [
        "rabrl_jax.engine.fake:3 imports _Static from rabrl_jax.engine.mdp"
    ]
    assert _layer_violations({"perception.x": [("jax.numpy", None, 1)]}, *LAYERS[2])
    assert not _layer_violations({"perception.x": [("numpy", None, 1)]}, *LAYERS[2])
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    # a cycle that runs through a package's __init__: the package re-exports a submodule that
    # imports a sibling package, whose submodule imports the first package back
    through_init = {
        "p": {"p.a"},
        "p.a": {"p.q"},
        "p.q": {"p.q.b"},
        "p.q.b": {"p"},
    }
    assert _cycles(through_init) == [["p", "p.a", "p.q", "p.q.b"]]
    assert any(m.startswith("perception.") for m in _graph())
    assert len(MODULES) > 40 and "rabrl_jax.engine" in MODULES
