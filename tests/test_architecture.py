"""The layering of DESIGN.md, checked on the source: ekf and graph never import each other;
spatial and models import neither; the math modules do no plotting or file I/O."""

from __future__ import annotations

import ast
import re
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


def _type_checking_blocks(tree: ast.AST) -> set[int]:
    """Ids of the nodes under ``if TYPE_CHECKING:`` (imports there never run)."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for n in ast.walk(node)}
    return skip


def _all_imports(path: Path, modules: set[str]) -> dict[str, int]:
    """The dbnslam modules ``path`` imports anywhere - at module level or inside a function,
    whenever it runs (``if TYPE_CHECKING:`` blocks excepted) - with the line of each.  ``from P
    import name`` needs the module ``P.name`` when there is one, else ``P`` itself."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _type_checking_blocks(tree)
    here = path.relative_to(root().parent).with_suffix("").parts
    package = here[:-1]  # the package relative imports start from (for __init__ too)
    found: dict[str, int] = {}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for a in node.names:
                found.setdefault(a.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else ()
            mod = ".".join(base + ((node.module,) if node.module else ()))
            for a in node.names:
                target = f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod
                found.setdefault(target, node.lineno)
    return {m: line for m, line in found.items() if m in modules}


def root() -> Path:
    """The package checked (a test plants a copy here to show the check can fail)."""
    return _ROOT[0]


_ROOT = [PACKAGE]


def _module_names() -> dict[str, Path]:
    base = root()
    out = {}
    for p in sorted(base.rglob("*.py")):
        parts = p.relative_to(base.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _cycles() -> list[list[str]]:
    import networkx as nx

    modules = _module_names()
    g = nx.DiGraph()
    for name, path in modules.items():
        g.add_node(name)
        for target in _all_imports(path, set(modules)):
            if target != name:
                g.add_edge(name, target)
    return list(nx.simple_cycles(g))


def test_no_import_cycles_function_level_imports_included():
    # a module that imports another inside a function still depends on it: no circle at all
    cycles = _cycles()
    shown = [" -> ".join([*c, c[0]]) for c in cycles[:3]]
    assert not cycles, f"import cycles: {shown}"


def test_the_cycle_check_sees_function_level_imports(tmp_path):
    # the check can fail: a planted function-level import back into a low module is a cycle
    import shutil

    copy = tmp_path / "dbnslam"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__", "data"))
    numerics = copy / "numerics.py"
    late = "\n\ndef _late():\n    from . import models\n\n    return models\n"
    numerics.write_text(numerics.read_text(encoding="utf-8") + late, encoding="utf-8")
    _ROOT[0] = copy
    try:
        cycles = _cycles()
    finally:
        _ROOT[0] = PACKAGE
    assert any({"dbnslam.numerics", "dbnslam.models"} <= set(c) for c in cycles)


#: The only module that imports dbnslam modules inside functions: the command line imports the
#: heavy parts (numpy, pandas, gtsam, matplotlib) inside its commands, so that ``--help`` is
#: quick and a Ctrl-C during start-up is handled like one at any other moment.
# the command line: its modules import the heavy ones inside the commands (a fast --help)
LATE_IMPORTS_ALLOWED = {"dbnslam.cli", "dbnslam.cli_files", "dbnslam.cliinputs"}


def test_late_imports_only_where_allowed():
    late = []
    for name, path in _module_names().items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        skip = _type_checking_blocks(tree)
        for fn in ast.walk(tree):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if id(node) in skip or not isinstance(node, ast.Import | ast.ImportFrom):
                    continue
                relative = isinstance(node, ast.ImportFrom) and node.level > 0
                mod = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
                if (relative or (mod or "").startswith("dbnslam")) and (
                    name not in LATE_IMPORTS_ALLOWED
                ):
                    late.append(f"{name}:{node.lineno} in {fn.name}()")
    assert not late, f"function-level imports of dbnslam modules outside the CLI: {late}"


@pytest.mark.parametrize(
    "module",
    [
        "dbnslam.propagation",
        "dbnslam.spatial",
        "dbnslam.checks",
        "dbnslam.estimates.files",
        "dbnslam.estimates.estimate",
        "dbnslam.datasets.validation",
        "dbnslam.ekf.filter",
        "dbnslam.scenes",
    ],
)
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


def test_the_ekf_step_reads_in_short_functions():
    # the run and its step read top to bottom like sec. 2.2: no function over 60 lines
    for name in ("run.py", "filter.py", "updates.py", "options.py", "compiled.py"):
        tree = ast.parse((PACKAGE / "ekf" / name).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef):
                lines = node.end_lineno - node.lineno + 1
                assert lines <= 60, f"ekf/{name}: {node.name} is {lines} lines"


def _code_lines(node) -> int:
    """A function's lines without its docstring."""
    lines = node.end_lineno - node.lineno + 1
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        lines -= body[0].end_lineno - body[0].lineno + 1
    return lines


def test_the_smoothers_read_in_short_functions():
    # graph/ as ekf/: no function over 60 lines of code, and the incremental step loop probes
    # no solver for what it is (the solvers say it, graph/solvers.py) and compares no sensor
    # kind (the landmarks' strategy is the sensor's, graph/arrivals.py)
    for path in sorted((PACKAGE / "graph").glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = _code_lines(node)
                assert lines <= 60, f"graph/{path.name}: {node.name} is {lines} lines"
    loop = (PACKAGE / "graph" / "incremental.py").read_text(encoding="utf-8")
    assert "getattr(" not in loop
    assert not re.search(r"\.sensor\s*[!=]=", loop)


def test_no_module_compares_sensor_kinds():
    # what the toolkit knows of a sensor is on its models.Sensor (places, components, angles,
    # default noise, GTSAM factor, g2o edge), read through the registry models.sensor_model:
    # no module outside models.py compares a sensor kind, as ==, != or in a tuple
    kinds = "|".join(
        re.escape(k) for k in ("relative-position", "range-bearing", "range", "bearing")
    )
    literal = rf"[\"']({kinds})[\"']"
    compared = re.compile(rf"(==|!=|\bin)\s*\(?\s*{literal}|{literal}\s*(==|!=|,\s*{literal}\s*\))")
    hits = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "models.py":
            continue
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if compared.search(line.split("#")[0]):
                hits.append(f"{path.relative_to(PACKAGE)}:{n}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_the_stepper_uses_no_private_name_of_the_run():
    tree = ast.parse((PACKAGE / "ekf" / "stepper.py").read_text(encoding="utf-8"))
    imported = [a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names]
    assert not [n for n in imported if n.startswith("_")], imported
    assert "inspect" not in {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }


#: The import name of each runtime dependency in pyproject.toml (by its distribution name).
_IMPORT_NAMES = {"gtsam": "gtsam", "numpy": "numpy", "scipy": "scipy", "pandas": "pandas",
                 "matplotlib": "matplotlib", "networkx": "networkx", "tqdm": "tqdm",
                 "plotly": "plotly", "threadpoolctl": "threadpoolctl",
                 "numba": "numba"}  # fmt: skip


def test_every_module_level_import_is_a_declared_dependency():
    # `pip install .` (the README's first line) installs the dependencies only: a module-level
    # import of anything else breaks the main job on a fresh machine (threadpoolctl, once)
    import re
    import sys
    from importlib.metadata import requires

    runtime = [r for r in requires("dbnslam") or [] if "extra ==" not in r]
    declared = {re.split(r"[<>=\[ ;(]", d, maxsplit=1)[0].strip().lower() for d in runtime}
    allowed = {_IMPORT_NAMES.get(d, d) for d in declared} | set(sys.stdlib_module_names)
    allowed |= {"dbnslam", "__future__"}
    outside = []
    for name, path in _module_names().items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        skip = _type_checking_blocks(tree)
        for node in tree.body:  # module level only: optional extras are imported where used
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                tops = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                tops = [node.module.split(".")[0]]
            else:
                continue
            outside += [f"{name}: {t}" for t in tops if t not in allowed]
    assert not outside, f"module-level imports that pip install . does not install: {outside}"
