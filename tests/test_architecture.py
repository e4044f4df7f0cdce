"""The import rules of docs/architecture.md, checked by parsing every module with ``ast``.

Every ``import`` and ``from ... import`` counts, including those inside functions (a lazy import
is still a dependency). Relative imports are not used in the package.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "sarob_audit"

#: Top-level modules every package may use.
GROUND = {"errors", "lazy", "serialize", "progress", "models", "numbers"}

#: Package -> the packages (besides the ground) it may import, as docs/architecture.md states.
ALLOWED = {
    "core": set(),
    "backends": set(),
    "bounds": {"core"},
    "certify": {"core", "backends", "bounds"},
    "envs": {"core", "certify", "backends"},
    "attacks": {"core", "certify", "envs", "backends"},
    "train": {"core", "certify", "envs", "backends"},
    "integrations": {"core", "envs"},
    "audit": {"core", "bounds", "certify", "envs", "attacks", "backends"},
}

#: The torch-free modules that ``reports`` may import (and that may import only each other).
LIGHT = {
    "sarob_audit.audit.results",
    "sarob_audit.audit.image_results",
    "sarob_audit.audit.labels",
    "sarob_audit.attacks.document",
    "sarob_audit.attacks.kinds",
    "sarob_audit.certify.document",
    "sarob_audit.core.threat",
}

#: Libraries a light module must not import at module level.
HEAVY = {"torch", "gymnasium", "scipy", "matplotlib"}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


@cache
def imports(module: str, top_level_only: bool = False) -> frozenset[str]:
    """Every module ``module`` imports (``from a import b`` counts ``a`` and ``a.b`` when
    ``a.b`` is a module of the package)."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    nodes = tree.body if top_level_only else ast.walk(tree)
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{module} uses a relative import"
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return frozenset(m for m in found if m in MODULES or not m.startswith("sarob_audit"))


def package(module: str) -> str:
    """``sarob_audit.certify.sweep`` -> ``certify``; a top-level module is its own package."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "(root)"


def internal(module: str) -> set[str]:
    return {m for m in imports(module) if m.startswith("sarob_audit.")}


def package_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for module in MODULES:
        src = package(module)
        graph.setdefault(src, set()).update(
            package(m) for m in internal(module) if package(m) != src
        )
    return graph


def test_every_package_is_covered_by_the_rules():
    subpackages = {package(m) for m in MODULES if MODULES[m].name == "__init__.py"}
    assert subpackages - {"(root)"} <= set(ALLOWED) | {"reports", "cli"}


@pytest.mark.parametrize("pkg", sorted(ALLOWED))
def test_each_package_imports_only_what_the_architecture_allows(pkg):
    allowed = ALLOWED[pkg] | GROUND | {pkg}
    bad = sorted(
        f"{module} imports {m}"
        for module in MODULES
        if package(module) == pkg
        for m in internal(module)
        if package(m) not in allowed and m != "sarob_audit"
    )
    assert not bad, bad


def test_core_imports_nothing_else_of_the_package():
    bad = sorted(
        f"{module} imports {m}"
        for module in MODULES
        if package(module) == "core"
        for m in internal(module)
        if package(m) not in {"core", *GROUND}
    )
    assert not bad, bad


def test_the_ground_imports_no_package():
    for name in GROUND:
        module = f"sarob_audit.{name}"
        assert {package(m) for m in internal(module)} <= GROUND, module


def test_reports_import_only_the_light_modules():
    bad = sorted(
        f"{module} imports {m}"
        for module in MODULES
        if package(module) == "reports"
        for m in internal(module)
        if package(m) not in {"reports", *GROUND}
        and m not in LIGHT
        # ``from sarob_audit.audit.results import X`` also names the package ``sarob_audit.audit``
        and m not in {".".join(x.split(".")[:2]) for x in LIGHT}
    )
    assert not bad, bad


@pytest.mark.parametrize("module", sorted(LIGHT))
def test_light_modules_import_no_heavy_library_and_only_light_modules(module):
    top = imports(module, top_level_only=True)
    assert not {m.split(".")[0] for m in top} & HEAVY, module
    for m in top:
        if not m.startswith("sarob_audit.") or package(m) in GROUND:
            continue
        init = ".".join(m.split(".")[:2])
        assert m in LIGHT or m == init, f"{module} imports {m} at module level"


def test_no_package_cycles():
    graph = package_graph()
    graph.pop("(root)", None)  # the top-level package re-exports lazily from everywhere
    for deps in graph.values():
        deps.discard("(root)")
    cycles = []

    def visit(node, path):
        for dep in sorted(graph.get(node, ())):
            if dep in path:
                cycles.append(" -> ".join([*path[path.index(dep) :], dep]))
            elif dep not in done:
                visit(dep, [*path, dep])
        done.add(node)

    done: set[str] = set()
    for start in sorted(graph):
        if start not in done:
            visit(start, [start])
    assert not cycles, cycles
