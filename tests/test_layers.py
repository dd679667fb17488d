"""The package's wings (`cdpr_jax._WINGS`, from the ground up) and the rule that data flows down through
them: a module imports only from its own wing and those below it, and no two modules of a wing import
each other, directly or around a circle. Read from the source (ast), every import counted: module level,
inside functions and under `TYPE_CHECKING`."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "cdpr_jax"


def _wings() -> tuple[str, ...]:
    tree = ast.parse((PKG / "__init__.py").read_text(encoding="utf-8"))
    return next(
        ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "_WINGS"
    )


def _module(path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    package = parts[-1] == "__init__"
    return ".".join(parts[:-1] if package else parts), package


def _imports(path: Path) -> set[str]:
    """The absolute `cdpr_jax...` modules (or `module.name`) that `path` imports."""
    name, package = _module(path)
    here = name.split(".") if package else name.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("cdpr_jax")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "cdpr_jax":
                continue
            out |= {f"{mod}.{a.name}" for a in node.names}
    return out


def _wing(dotted: str) -> str | None:
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 else None


def _graph() -> dict[str, set[str]]:
    return {_module(p)[0]: _imports(p) for p in sorted(PKG.rglob("*.py"))}


def test_every_module_is_in_a_wing():
    wings = set(_wings())
    stray = sorted(m for m in _graph() if m != "cdpr_jax" and _wing(m) not in wings)
    assert not stray, f"modules outside cdpr_jax._WINGS: {stray}"


def test_imports_run_down_the_wings():
    rank = {w: i for i, w in enumerate(_wings())}
    up = sorted(
        f"{m} -> {t}"
        for m, targets in _graph().items()
        if m != "cdpr_jax"
        for t in targets
        if _wing(t) in rank and rank[_wing(t)] > rank[_wing(m)]
    )
    assert not up, "imports that run up the wings:\n" + "\n".join(up)


def test_no_circle_inside_a_wing():
    graph = _graph()
    modules = set(graph)
    edges = {}
    for m, targets in graph.items():
        deps = set()
        for t in targets:
            while t and t not in modules:  # `pkg.mod.name` -> `pkg.mod`
                t = t.rpartition(".")[0]
            if t and t != m and _wing(t) == _wing(m) and t != f"cdpr_jax.{_wing(m)}":
                deps.add(t)
        edges[m] = deps
    circles = []
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for t in edges.get(m, ()):
            if state.get(t) == 1:
                circles.append(" -> ".join(path[path.index(t):] + [t]))
            elif t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])
    assert not circles, "modules of one wing that import each other:\n" + "\n".join(circles)


def test_the_rule_is_checked():
    """The checks above see imports at every depth (a function's lazy import counts)."""
    found = _imports(PKG / "cli" / "common.py")
    assert any(t.startswith("cdpr_jax.studies.report") for t in found)
    assert any(t.startswith("cdpr_jax.accuracy.maps") for t in _imports(PKG / "cli" / "map_grid.py"))
