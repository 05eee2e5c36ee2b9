"""The house's dependency rules (docs/architecture.md), checked by walking every import with
``ast``: lazy imports inside functions count as much as module-level ones."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("bbs_replay", "recorders", "analyzers")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(module: str, is_pkg: bool, level: int, target: str | None) -> str:
    if level == 0:
        return target or ""
    base = module.split(".")
    base = base if is_pkg else base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join([*base, target] if target else base)


def _imports(module: str, *, top_level_only: bool = False) -> Iterator[tuple[str, str, int]]:
    """``(imported module, imported name or "", line)`` of every import in ``module``.
    With ``top_level_only``, imports inside functions and ``if TYPE_CHECKING:`` are skipped
    (they cannot make an import cycle)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"

    def walk(nodes: list[ast.stmt]) -> Iterator[ast.stmt]:
        for node in nodes:
            yield node
            if top_level_only:
                if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                    continue
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    continue
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.stmt):
                    yield from walk([child])

    seen: set[int] = set()
    for node in walk(tree.body):
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, "", node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, is_pkg, node.level, node.module)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in MODULES:
                    yield sub, "", node.lineno
                else:
                    yield base, alias.name, node.lineno


def _group(module: str) -> str:
    if module == "bbs_replay._entry":  # the `bbs` script's entry point: the command line
        return "bbs_replay.cli"
    if module.startswith(
        ("bbs_replay.cli", "bbs_replay.sim", "bbs_replay.replay", "bbs_replay.fleet")
    ):
        return ".".join(module.split(".")[:2])
    if module.startswith("bbs_replay"):
        return "core"
    return module.split(".")[0]


#: group -> the import prefixes it must not use
FORBIDDEN = {
    "core": (
        "recorders",
        "analyzers",
        "bbs_replay.sim",
        "bbs_replay.cli",
        "bbs_replay.replay",
        "click",
    ),
    "bbs_replay.replay": ("recorders", "analyzers", "bbs_replay.sim", "bbs_replay.cli", "click"),
    "bbs_replay.sim": ("recorders", "analyzers", "bbs_replay.cli", "click"),
    # fleet runs the whole pipeline (simulation, recorder, analyzers) many times, below the CLI
    "bbs_replay.fleet": ("bbs_replay.cli", "click"),
    "recorders": ("analyzers", "bbs_replay.replay", "bbs_replay.sim", "bbs_replay.cli", "click"),
    "analyzers": ("recorders", "bbs_replay.cli", "click"),
}


def _matches(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def test_the_rules_cover_every_module() -> None:
    assert {_group(m) for m in MODULES} <= {*FORBIDDEN, "bbs_replay.cli"}
    assert len(MODULES) > 40


@pytest.mark.parametrize("module", sorted(MODULES))
def test_dependency_rules(module: str) -> None:
    bad = [
        f"{module}:{line} imports {name}"
        for name, _attr, line in _imports(module)
        for prefix in FORBIDDEN.get(_group(module), ())
        if _matches(name, prefix)
    ]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_imports_another_modules_underscore_names(module: str) -> None:
    bad = [
        f"{module}:{line} imports {name}.{attr}"
        for name, attr, line in _imports(module)
        if attr.startswith("_") and not attr.startswith("__") and name in MODULES
        and name != module
    ]  # fmt: skip
    assert not bad, "\n".join(bad)


def test_no_import_cycles() -> None:
    graph = {
        m: {n for n, _a, _l in _imports(m, top_level_only=True) if n in MODULES and n != m}
        for m in MODULES
    }
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle = [*stack[stack.index(n) :], n]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_only_the_cli_imports_click() -> None:
    users = {m for m in MODULES for n, _a, _l in _imports(m) if _matches(n, "click")}
    assert users and all(m.startswith("bbs_replay.cli") for m in users), sorted(users)
