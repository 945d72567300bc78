"""The import graph of ``ehagym`` and ``agents``: no cycles, and ``ehagym`` never names ``agents``.

Every import counts, at module level or inside a function (a function-level import that closes a
cycle is a cycle deferred, not removed), except those under ``if TYPE_CHECKING:`` (never run).
Relative imports are resolved, and so are literal module paths: ``importlib.import_module("x")``
and a string that is a whole dotted module path (``"x.y"`` or ``"x.y:attr"``, the entry-point form).
``ehagym`` reaches ``agents`` only through entry points declared in ``pyproject.toml``: no module
of ``ehagym`` imports it or spells one of its module paths.
"""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Package -> its source folder (``ehagym.configs`` is the top-level ``configs/`` folder).
PACKAGES = {"ehagym": ROOT / "ehagym", "agents": ROOT / "agents", "ehagym.configs": ROOT / "configs"}
#: A string that is a module path, optionally with an entry point's ``:attr``.
MODULE_PATH = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?::[\w.]+)?$")


def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the packages."""
    out = {}
    for pkg, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join([pkg, *parts])] = path
    return out


MODULES = _modules()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _nodes(tree: ast.AST):
    """Every node of ``tree`` except the bodies of ``if TYPE_CHECKING:`` (their ``else`` runs)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend([node.test, *node.orelse])
        else:
            stack.extend(ast.iter_child_nodes(node))


def _known(name: str) -> str | None:
    """The module of the graph that ``name`` imports (its longest known prefix), if any."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        head = ".".join(parts[:n])
        if head in MODULES:
            return head
    return None


def _resolve_from(module: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    base = package.split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


@functools.cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"))


def _strings(tree: ast.AST) -> set[str]:
    """Literal strings of ``tree`` that are whole module paths (``"x.y"`` or ``"x.y:attr"``)."""
    out = set()
    for node in _nodes(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            m = MODULE_PATH.match(node.value)
            if m and "." in m.group(1):
                out.add(m.group(1))
    return out


def imports(module: str) -> dict[str, int]:
    """Modules of the graph that ``module`` imports or names -> the line of the first one."""
    tree = _tree(MODULES[module])
    found: dict[str, int] = {}

    def add(name: str, line: int) -> None:
        target = _known(name)
        if target is not None and target != module:
            found[target] = min(line, found.get(target, line))

    for node in _nodes(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_from(module, node)
            for alias in node.names:
                add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base, node.lineno)
        elif isinstance(node, ast.Call) and _called(node) in ("import_module", "__import__"):
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                add(arg.value, node.lineno)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            m = MODULE_PATH.match(node.value)
            if m and "." in m.group(1):
                add(m.group(1), node.lineno)
    return found


def _called(node: ast.Call) -> str:
    f = node.func
    return f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""


@functools.cache
def graph() -> dict[str, dict[str, int]]:
    """Module -> {imported module: line} (the lines of the first import of each)."""
    return {m: imports(m) for m in MODULES}


def cycles(g: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, {}):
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

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def _explain(g: dict[str, dict[str, int]], comp: list[str]) -> str:
    inside = set(comp)
    edges = [f"{a} -> {b} (line {line})" for a in comp for b, line in sorted(g[a].items()) if b in inside]
    return "; ".join(edges)


# ---- the checker checks itself on sources of its own --------------------------------------------


def _graph_of(sources: dict[str, str]) -> dict[str, dict[str, int]]:
    """The graph of hand-written sources (module -> text), with the same rules."""
    global MODULES
    saved = MODULES
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        MODULES = {}
        for name, text in sources.items():
            path = Path(tmp, *name.split(".")).with_suffix(".py")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
            MODULES[name] = path
        try:
            return {m: imports(m) for m in MODULES}
        finally:
            MODULES = saved


def test_the_checker_sees_every_kind_of_import():
    g = _graph_of({
        "ehagym.a": "from ehagym import b\n",
        "ehagym.b": "def f():\n    from . import c\n",
        "ehagym.c": "import importlib\nimportlib.import_module('ehagym.d')\nMSG = f'ehagym {1}'\n",
        "ehagym.d": "ENTRY = 'ehagym.a:thing'\n",
        "ehagym.e": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ehagym import a\n",
    })
    assert cycles(g) == [["ehagym.a", "ehagym.b", "ehagym.c", "ehagym.d"]]
    assert g["ehagym.e"] == {}
    assert _strings(ast.parse("A = 'agents.residual.train'\nB = f'agents {A}'\nC = 'a sentence.'")) == {
        "agents.residual.train"}


# ---- the rules ----------------------------------------------------------------------------------


def test_no_import_cycles():
    g = graph()
    bad = [_explain(g, comp) for comp in cycles(g)]
    assert not bad, "\n".join(bad)


def test_ehagym_never_names_agents():
    """``ehagym`` reaches the controllers and the ``train`` command through entry points only."""
    bad = []
    for module, path in MODULES.items():
        if not module.startswith("ehagym"):
            continue
        bad += [f"{module} -> {t} (line {line})" for t, line in graph()[module].items()
                if t.split(".")[0] == "agents"]
        bad += [f"{module} names {s!r}" for s in sorted(_strings(_tree(path))) if s.split(".")[0] == "agents"]
    assert not bad, bad


#: The lower layers of ``ehagym``, lowest first: a module imports only its own layer and those below.
LAYERS = ("ehagym.configs", "ehagym.physics", "ehagym.scenario", "ehagym.spec", "ehagym.envs")


def _layer(module: str) -> int | None:
    return next((i for i, name in enumerate(LAYERS) if module == name or module.startswith(name + ".")), None)


def test_the_lower_layers_import_nothing_above_them():
    """Data flows one way: physics -> scenario -> spec -> envs; nothing reaches back up."""
    bad = []
    for module, targets in graph().items():
        mine = _layer(module)
        if mine is None:
            continue
        bad += [f"{module} -> {t} (line {line})" for t, line in targets.items()
                if _layer(t) is None or _layer(t) > mine]
    assert not bad, bad
