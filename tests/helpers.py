"""Shared test helpers: hypothesis strategies and central differences."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from dbnslam.spatial import wrap_angle

coordinate = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
# Headings anywhere, with extra weight right next to +-pi and next to 0 (small-angle branches).
heading = st.one_of(
    st.floats(-math.pi, math.pi),
    st.floats(math.pi - 1e-6, math.pi),
    st.floats(-math.pi, -math.pi + 1e-6),
    st.floats(-1e-6, 1e-6),
)
pose = st.tuples(coordinate, coordinate, heading).map(np.array)
point = st.tuples(coordinate, coordinate).map(np.array)


def pose_close(a, b, atol=1e-9):
    """Poses equal up to ``atol``, headings compared on the circle."""
    a, b = np.asarray(a), np.asarray(b)
    d = a - b
    d[..., 2] = wrap_angle(d[..., 2])
    return np.allclose(d, 0.0, atol=atol)


def central_difference(f, x, angles_out=(), step=1e-6):
    """Jacobian of ``f`` at ``x`` by central differences (angle outputs wrapped)."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = step
        d = np.asarray(f(x + e)) - np.asarray(f(x - e))
        for j in angles_out:
            d[j] = wrap_angle(d[j])
        cols.append(d / (2 * step))
    return np.stack(cols, axis=-1)
