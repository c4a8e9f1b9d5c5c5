"""The package's layering: each layer imports only from the layers below it.

The order is the one in the package docstring of :mod:`vs_mujoco`. Every ``import`` and
``from ... import`` of every module is read from its source (also those inside functions
and under ``TYPE_CHECKING``), so a lazy import cannot hide an upward dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "vs_mujoco"

#: bottom to top; a module of layer k may import from layers 0..k
LAYERS = ("exceptions", "geometry", "scene", "perception", "sim", "servo", "planning",
          "pipeline", "outputs", "studies", "envs", "cli")


def _layer(module: str) -> str:
    """The layer of ``vs_mujoco.<layer>[.<module>]``; the package root is layer 0."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else LAYERS[0]


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, module: str | None = None) -> list[tuple[int, str]]:
    """(line, imported vs_mujoco module) for every import in ``path`` (the module
    ``module``, by default the one at ``path``)."""
    module = module or _module_name(path)
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("vs_mujoco")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                if path.name != "__init__.py":
                    base.pop()
                base = base[:len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("vs_mujoco"):
                out.append((node.lineno, name))
    return out


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_package_is_a_layer():
    """A new sub-package or top-level module must be given its place in LAYERS."""
    found = {_layer(_module_name(p)) for p in MODULES if _module_name(p) != "vs_mujoco"}
    assert found <= set(LAYERS), f"not in LAYERS: {sorted(found - set(LAYERS))}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_imports_go_down(path: Path):
    here = LAYERS.index(_layer(_module_name(path)))
    upward = [f"line {line}: {name}" for line, name in _imports(path)
              if name != "vs_mujoco" and LAYERS.index(_layer(name)) > here]
    assert not upward, f"{_module_name(path)} imports from a higher layer: {upward}"


def test_no_import_cycle_between_modules():
    """No module imports itself through others (top-level imports only: a lazy import inside a
    function does not make a cycle at import time, but the test counts every import so that
    the modules' order stays a simple hierarchy)."""
    graph = {_module_name(p): {n for _, n in _imports(p)} for p in MODULES}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            if d not in graph or d == m or m.startswith(d + ".") and d == "vs_mujoco":
                continue
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack, m, d]))
            if d not in state:
                visit(d, [*stack, m])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [])


def test_the_checker_sees_an_upward_import(tmp_path: Path):
    """The import reader finds relative, absolute and lazy imports (so the tests above can
    fail)."""
    p = tmp_path / "probe.py"
    p.write_text("from ..servo import loop\n"
                 "def f():\n"
                 "    import vs_mujoco.studies.sweep\n"
                 "    from vs_mujoco.cli import main\n")
    names = [n for _, n in _imports(p, "vs_mujoco.geometry.probe")]
    assert names == ["vs_mujoco.servo", "vs_mujoco.studies.sweep", "vs_mujoco.cli"]


ROOT = PACKAGE.parent
#: the longest module and function the package keeps [lines]
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 400, 80


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_modules_and_functions_stay_small(path: Path):
    src = path.read_text()
    assert len(src.splitlines()) <= MAX_MODULE_LINES, f"{path.name}: over {MAX_MODULE_LINES}"
    long = [f"{n.name} ({n.end_lineno - n.lineno + 1} lines)"
            for n in ast.walk(ast.parse(src))
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
            and n.end_lineno is not None and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, f"{_module_name(path)}: functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_no_private_name_is_imported_from_another_module():
    """In the package, the scripts, the examples and the tests."""
    files = [p for d in ("vs_mujoco", "scripts", "examples", "tests") for p in
             (ROOT / d).rglob("*.py")]
    found = [f"{p.relative_to(ROOT)}:{n.lineno}: {n.module}.{a.name}"
             for p in files for n in ast.walk(ast.parse(p.read_text()))
             if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("vs_mujoco")
             for a in n.names if a.name.startswith("_") and not a.name.startswith("__")]
    assert not found, found
