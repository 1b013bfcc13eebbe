"""Every test starts with no figure open: a figure a test leaves open would otherwise count
against matplotlib's open-figure warning in the tests after it (warnings are errors here)."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import sys

    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
