"""The layers import one way, and nothing outside ``tdoa_env`` touches its private names.

``tdoa_env`` (core, envs) <- ``baselines`` (policies, planner, harness) <- ``agents`` (learning,
the CLI's train and evaluate). Walks the AST of every module, lazy imports inside functions
included.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = {"tdoa_env": 0, "baselines": 1, "agents": 2}


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(module, imported names, line) of every import in the file, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, [], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((module, [a.name for a in node.names], node.lineno))
    return out


def _private_attributes() -> set[str]:
    """Names of the private attributes tdoa_env's classes set on themselves (``self._x = ...``)."""
    names = set()
    for path in _modules("tdoa_env"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "self":
                if node.attr.startswith("_") and not node.attr.startswith("__"):
                    names.add(node.attr)
    return names


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_layers_import_one_way(package):
    bad = []
    for path in _modules(package):
        for module, _, line in _imports(path):
            top = module.split(".")[0]
            if top in LAYERS and LAYERS[top] > LAYERS[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", ["baselines", "agents", "benchmarks"])
def test_no_private_names_of_tdoa_env_outside_it(package):
    private_attrs = _private_attributes()
    bad = []
    for path in _modules(package):
        for module, names, line in _imports(path):
            if module.split(".")[0] != "tdoa_env":
                continue
            if any(p.startswith("_") for p in module.split(".")):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports the private module {module}")
                continue
            public = set(getattr(importlib.import_module(module), "__all__", ()))
            submodules = {p.stem for p in (ROOT / module.replace(".", "/")).glob("*.py")} if (
                ROOT / module.replace(".", "/")).is_dir() else set()
            for name in names:
                if name.startswith("_"):
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports the private name {module}.{name}")
                elif name not in public and name not in submodules:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}.{name}, not in its __all__")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in private_attrs and not (
                    isinstance(node.value, ast.Name) and node.value.id == "self"):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno} reads .{node.attr} of a tdoa_env object")
    assert not bad, "\n".join(bad)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_no_import_circles_between_modules():
    """Every import, lazy and type-only ones included, between the modules of the three packages
    (a package's ``__init__`` re-exporting its modules left out: importing it runs them, not the
    other way round) forms no cycle."""
    modules = {_module_name(p): p for pkg in LAYERS for p in _modules(pkg)}
    edges: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        if path.name == "__init__.py":
            continue
        for module, names, _ in _imports(path):
            targets = [f"{module}.{n}" for n in names if f"{module}.{n}" in modules] or [module]
            for target in targets:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name and modules[target].name != "__init__.py":
                    edges[name].add(target)
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(edges[node]):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_harness_needs_no_entry_point_into_the_layers_above():
    """Trained models reach compare as baselines.Method objects: no package entry point of this
    project points into agents (a back-edge of the layers)."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    for group, points in project.get("entry-points", {}).items():
        for name, target in points.items():
            assert not target.startswith("agents"), f"entry point {group}:{name} -> {target}"
