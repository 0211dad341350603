"""The package's layering (../shared/ARCHITECTURE.md): data flows scene → sim → (grip | planner) →
control → jobs → bench → cli, over a base of utility modules. Read from the source with ``ast``
(every import, function-local ones included), so no module is imported here."""
from __future__ import annotations

import ast
import pathlib

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "mjx_chop"
BASE = ("errors", "io", "rotations", "barrier", "distributed")  # utilities every stage may use (among
# themselves too; the cycle test keeps them acyclic)
LAYERS = {name: 0 for name in BASE} | {"scene": 1, "sim": 2, "grip": 3, "planner": 3, "control": 4, "jobs": 5,
                                       "bench": 6, "cli": 7}


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str) -> bool:
    rel = pathlib.Path(*name.split("."))
    return (PACKAGE.parent / rel).with_suffix(".py").is_file() or (PACKAGE.parent / rel / "__init__.py").is_file()


def _imports(path: pathlib.Path) -> set[str]:
    """First-party modules ``path`` imports (``from a.b import c`` names a.b.c when c is a module)."""
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found.add(module)
            found |= {f"{module}.{a.name}" for a in node.names if _is_module(f"{module}.{a.name}")}
    return {m for m in found if m.split(".")[0] == "mjx_chop" and m != "mjx_chop" and m != me}


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def _layer(module: str) -> tuple[str, int]:
    top = module.split(".")[1]
    if top not in LAYERS:
        raise AssertionError(f"{module}: its package {top!r} has no layer in this test's LAYERS; add it")
    return top, LAYERS[top]


def test_no_module_imports_up_or_across_the_pipeline() -> None:
    graph = _graph()
    assert len(graph) > 40 and any(graph.values())  # the parse found the package and its imports
    wrong = []
    for module, targets in graph.items():
        if module == "mjx_chop":
            continue
        top, level = _layer(module)
        for target in targets:
            other, other_level = _layer(target)
            if other != top and other_level >= level and not (top in BASE and other in BASE):
                wrong.append(f"{module} → {target}")
    assert not wrong, "imports that point up (or between grip and planner): " + ", ".join(sorted(wrong))


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as a path, or None."""
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_import_cycle_between_modules() -> None:
    graph = _graph()
    # a package's __init__ re-exporting its own modules is not a cycle in the layering sense
    graph = {m: {t for t in ts if not (m != "mjx_chop" and t.startswith(m + "."))} for m, ts in graph.items()}
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]  # the search finds one
    assert _cycle(graph) is None, "import cycle: " + " → ".join(_cycle(graph))
