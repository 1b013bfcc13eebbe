"""Third-party modules loaded on first use (Python's own ``importlib.util.LazyLoader``): the
names are bound where they are used, the import cost is paid by the first call that needs them,
not by every ``import dbnslam.graph`` (scipy.stats 0.4 s, scipy.optimize 0.3 s, networkx 0.3 s
on this machine)."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

__all__ = ["lazy_import"]


def lazy_import(name: str) -> ModuleType:
    """Module ``name``, executed when an attribute of it is first read (at once when it is
    already imported)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:  # pragma: no cover - a dependency is missing
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
