"""The non-zero pattern of the smoother's information matrix, from the DBN's structure."""

from __future__ import annotations

import numpy as np
from scipy import sparse

from ..datasets import UNKNOWN, Dataset
from ..errors import InvalidArgument
from .build import measurement_landmarks

__all__ = ["information_pattern"]


def information_pattern(
    data: Dataset, association=None, level: str = "scalar"
) -> sparse.csr_matrix:
    """Pattern (ones) of the linearized information matrix ``J^T J`` of the whole DBN.

    Variables are ordered poses ``X(0..K)``, then landmarks by id.  Block ``(a, b)`` is
    non-zero exactly when a factor involves both variables: the prior (``X(0)``), each odometry
    factor (``X(k-1)``, ``X(k)``) and each sighting (``X(k)``, ``L(j)``) of the factor graph
    :func:`~dbnslam.graph.build` makes.  ``level="scalar"``: 3 rows per pose and 2 per
    landmark; ``"variable"``: one row per variable (far fewer entries to draw).
    """
    if level not in ("scalar", "variable"):
        raise InvalidArgument(f"level must be 'scalar' or 'variable', not {level!r}")
    landmarks = measurement_landmarks(data, association)
    used = landmarks != UNKNOWN
    ids = np.unique(landmarks[used])
    K1 = data.num_poses
    lm_index = K1 + np.searchsorted(ids, landmarks[used])
    a = np.concatenate([[0], np.arange(1, K1), data.measurement_step[used]])
    b = np.concatenate([[0], np.arange(0, K1 - 1), lm_index])
    n = K1 + len(ids)
    rows, cols = np.concatenate([a, b, a, b]), np.concatenate([a, b, b, a])
    blocks = sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    blocks.data[:] = 1.0
    if level == "variable":
        return blocks
    dims = np.r_[np.full(K1, 3), np.full(len(ids), 2)]
    start = np.r_[0, np.cumsum(dims)[:-1]]
    coo = blocks.tocoo()
    r, c = [], []
    for i, j in zip(coo.row, coo.col, strict=True):
        ri, cj = np.arange(start[i], start[i] + dims[i]), np.arange(start[j], start[j] + dims[j])
        r.append(np.repeat(ri, len(cj)))
        c.append(np.tile(cj, len(ri)))
    total = int(dims.sum())
    r, c = np.concatenate(r), np.concatenate(c)
    return sparse.csr_matrix((np.ones(len(r)), (r, c)), shape=(total, total))
