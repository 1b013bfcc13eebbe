"""The layering of DESIGN.md, checked on the source: ekf and graph never import each other;
spatial and models import neither; the math modules do no plotting or file I/O."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "dbnslam"


def _imports(path: Path) -> set[str]:
    """Absolute names of the dbnslam modules ``path`` imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    here = path.relative_to(PACKAGE.parent).with_suffix("").parts
    package = here[:-1] if here[-1] != "__init__" else here[:-1]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ((node.module,) if node.module else ()))
            else:
                mod = node.module or ""
            found.add(mod)
            found |= {f"{mod}.{a.name}" for a in node.names}
    return {m for m in found if m.startswith(("dbnslam", "matplotlib"))}


def _modules(sub: str) -> list[Path]:
    root = PACKAGE / sub
    return sorted(root.rglob("*.py")) if root.is_dir() else [root.with_suffix(".py")]


@pytest.mark.parametrize(
    ("sub", "forbidden"),
    [
        ("ekf", "dbnslam.graph"),
        ("graph", "dbnslam.ekf"),
        ("spatial", "dbnslam.ekf"),
        ("spatial", "dbnslam.graph"),
        ("propagation", "dbnslam.ekf"),
        ("propagation", "dbnslam.graph"),
        ("models", "dbnslam.ekf"),
        ("models", "dbnslam.graph"),
        ("datasets", "dbnslam.ekf"),
        ("datasets", "dbnslam.graph"),
    ],
)
def test_layering(sub, forbidden):
    for path in _modules(sub):
        bad = sorted(m for m in _imports(path) if m == forbidden or m.startswith(forbidden + "."))
        assert not bad, f"{path.relative_to(PACKAGE)} imports {bad}"


@pytest.mark.parametrize("sub", ["ekf", "graph", "spatial", "propagation", "models"])
def test_math_does_no_plotting(sub):
    for path in _modules(sub):
        assert not any(m.startswith("matplotlib") for m in _imports(path)), path


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _load_time_imports(path: Path, modules: set[str]) -> set[str]:
    """The dbnslam modules ``path`` imports while it is itself being imported: statements at
    module level (imports inside functions run later and cannot form a cycle).  ``from P import
    name`` needs the module ``P.name`` when there is one, else ``P`` itself."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    here = path.relative_to(PACKAGE.parent).with_suffix("").parts
    package = here[:-1]  # the package relative imports start from (for __init__ too)
    found = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else ()
            mod = ".".join(base + ((node.module,) if node.module else ()))
            for a in node.names:
                found.add(f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod)
    return {m for m in found if m in modules}


def test_no_import_cycles():
    import networkx as nx

    paths = sorted(PACKAGE.rglob("*.py"))
    modules = {_module_name(p): p for p in paths}
    g = nx.DiGraph()
    for name, path in modules.items():
        g.add_node(name)
        for target in _load_time_imports(path, set(modules)):
            if target != name:
                g.add_edge(name, target)
    cycles = list(nx.simple_cycles(g))
    assert not cycles, f"import cycles: {cycles[:3]}"


@pytest.mark.parametrize("module", ["dbnslam.propagation", "dbnslam.estimates.files"])
def test_any_module_can_be_imported_first(module):
    import subprocess
    import sys

    subprocess.run([sys.executable, "-c", f"import {module}"], check=True)


def test_gtsam_is_used_only_in_graph():
    # GTSAM's knowledge (keys, factors, elimination) lives in graph/; compare, the EKF and the
    # drawings reach it only through graph's own functions
    outside = [
        p for p in sorted(PACKAGE.rglob("*.py")) if "graph" not in p.relative_to(PACKAGE).parts
    ]
    for path in outside:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not any(m == "gtsam" or m.startswith("gtsam.") for m in names), path
