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


def esde_inconsistency_runs(runs: int):
    """The README's inconsistency preset (esde world, range-bearing sensor, 5 deg bearing and
    5 deg/step heading noise), seeds ``0 .. runs - 1``."""
    from dbnslam import datasets

    return [
        datasets.simulate(
            "esde",
            sensor="range-bearing",
            measurement_sigma=(0.087, 0.05),
            odometry_sigma=(0.025, 0.01, 0.087),
            min_range=0.5,
            max_range=5.0,
            seed=s,
        )
        for s in range(runs)
    ]


def mean_pose_nees(data, options=None) -> np.ndarray:
    """``(K,)`` per-step pose NEES of ``ekf.run`` (with the ``EKFOptions`` ``options``)
    averaged over the datasets ``data``, from the truth (the first pose, anchored with zero
    covariance, left out)."""
    from dbnslam import ekf

    values = []
    for d in data:
        r = ekf.run(d, options)
        e = d.truth.poses - r.pose_mean
        e[:, 2] = wrap_angle(e[:, 2])
        values.append(np.einsum("ki,kij,kj->k", e[1:], np.linalg.inv(r.pose_cov[1:]), e[1:]))
    return np.mean(values, axis=0)
