"""The package's import graph: layers import downwards only, and no module imports itself back.

Lower layers (``envs``, ``modules``, ``methods``, ``algos``, ``loops``, ``evaluation``) are what an
experiment is made of; ``run`` is the run lifecycle that builds and checkpoints them; ``report``
reads finished runs. A lower layer may name an upper one's types under ``if TYPE_CHECKING:`` (a
loop is handed its monitor); cycles are counted with those type-only imports too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "absmask_rl"
# Each package's layer: a module imports from its own layer or those below, never above.
RANK = {
    "compat": 0,  # the one module that touches the libraries' private names, below everything
    "envs": 1,
    "modules": 1,
    "methods": 2,
    "algos": 3,
    "loops": 4,
    "evaluation": 4,
    "run": 5,
    "report": 6,
    "studies": 6,
    "interop": 6,
    "commands": 7,  # the installed commands: each imports its tool, above everything
}
LOWER = ("envs", "modules", "methods", "algos", "loops", "evaluation")
UPPER = ("run", "report", "studies", "interop", "commands")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path, type_only_too: bool = False) -> set[str]:
    """The ``absmask_rl`` modules ``path`` imports when it runs (and, with ``type_only_too``, under
    ``if TYPE_CHECKING:``)."""
    tree = ast.parse(path.read_text())
    type_only = {
        id(node)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and "TYPE_CHECKING" in ast.unparse(block.test)
        for stmt in block.body
        for node in ast.walk(stmt)
    }
    found = set()
    for node in ast.walk(tree):
        if id(node) in type_only and not type_only_too:
            continue
        project = isinstance(node, ast.ImportFrom) and (node.module or "").startswith("absmask_rl")
        if project and node.level == 0:
            for alias in node.names:  # ``from absmask_rl.run import checkpoint`` imports a module
                candidate = f"{node.module}.{alias.name}"
                found.add(candidate if modules().get(candidate) else node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("absmask_rl")}
    return found


_modules: dict[str, Path] = {}


def modules() -> dict[str, Path]:
    if not _modules:
        _modules.update({module_name(p): p for p in PACKAGE.rglob("*.py")})
    return _modules


def graph(type_only_too: bool = False) -> dict[str, set[str]]:
    return {name: imports(path, type_only_too) & set(modules()) for name, path in modules().items()}


def layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


@pytest.mark.parametrize("lower", LOWER)
def test_lower_layers_never_import_the_run_lifecycle(lower: str) -> None:
    bad = {
        m: sorted(d for d in deps if layer(d) in UPPER)
        for m, deps in graph().items()
        if layer(m) == lower and any(layer(d) in UPPER for d in deps)
    }
    assert not bad, f"{lower} imports upper layers at run time: {bad}"


def test_every_import_goes_down_or_sideways_in_the_layers() -> None:
    assert set(RANK) == {layer(m) for m in modules()} - {None}, "give every package its layer in RANK"
    upward = sorted(
        f"{m} -> {d}" for m, deps in graph().items() for d in deps if RANK[layer(d)] > RANK[layer(m)]
    )
    assert not upward, f"imports up the layers: {upward}"


def test_the_package_root_holds_no_loose_modules() -> None:
    allowed = ("__init__.py", "compat.py", "commands.py")  # compat below every layer, commands above
    loose = sorted(p.name for p in PACKAGE.glob("*.py") if p.name not in allowed)
    assert not loose, f"modules directly under absmask_rl/: {loose} (put each in the package of its job)"


def test_no_import_cycles() -> None:
    g = graph(type_only_too=True)
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for d in sorted(g[m]):
            if d == m or layer(d) is None and d == "absmask_rl":
                continue
            if state.get(d) == 1:
                cycle = path[path.index(d) :] + [d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        path.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)


# What names a method: its registry key, its config group's name, or one of its classes.
METHOD_NAMES = (
    "separate",
    "shared",
    "madi",
    "stg",
    "group_lasso",
    "lasso",
    "deepmdp",
    "dbc",
    "aux.name",
    "mask.mode",
    ".mode",
    "StochasticGates",
    "InputMask",
    "LatentEncoder",
    "Masker",
)
METHOD_FREE = ("algos", "loops")


def method_names_in(path: Path) -> list[str]:
    """The method names that ``path``'s code (not its docstrings or comments) compares with or
    reads: string constants, attribute and class names."""
    tree = ast.parse(path.read_text())
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            found += [n for n in METHOD_NAMES if node.value == n or node.value.endswith(n) and "." in n]
        elif isinstance(node, ast.Attribute):
            found += [n for n in METHOD_NAMES if f".{node.attr}" == n or node.attr == n]
        elif isinstance(node, ast.Name):
            found += [n for n in METHOD_NAMES if node.id == n and n[0].isupper()]
    return found


@pytest.mark.parametrize("package", METHOD_FREE)
def test_the_algorithms_and_loops_name_no_method(package: str) -> None:
    """A method enters an algorithm only through :class:`absmask_rl.methods.base.Method`'s hooks:
    adding one changes nothing under ``algos/`` or ``loops/``."""
    named = {
        str(p.relative_to(PACKAGE)): sorted(set(method_names_in(p)))
        for p in sorted((PACKAGE / package).glob("*.py"))
        if method_names_in(p)
    }
    assert not named, f"{package}/ names methods: {named}"
