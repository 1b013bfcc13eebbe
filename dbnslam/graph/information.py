"""The non-zero pattern of the smoother's information matrix, from the factor graph's keys."""

from __future__ import annotations

import gtsam
import numpy as np
from scipy import sparse

from ..datasets import Dataset
from .build import build

__all__ = ["information_pattern"]


def _dim(key: int) -> int:
    return 3 if gtsam.Symbol(key).chr() == ord("x") else 2


def information_pattern(data: Dataset, association=None) -> sparse.csr_matrix:
    """Block pattern (ones) of the linearized information matrix ``J^T J`` of the whole DBN,
    poses ``X(0..K)`` then landmarks by id, 3 rows per pose and 2 per landmark: block ``(a, b)``
    is non-zero exactly when a factor involves both variables."""
    graph, values = build(data, association=association)
    order = list(values.keys())
    dims = np.array([_dim(k) for k in order])
    start = dict(zip(order, np.concatenate([[0], np.cumsum(dims)[:-1]]), strict=True))
    dim = dict(zip(order, dims, strict=True))
    rows, cols = [], []
    for i in range(graph.size()):
        keys = list(graph.at(i).keys())
        for a in keys:
            for b in keys:
                ra = np.arange(start[a], start[a] + dim[a])
                cb = np.arange(start[b], start[b] + dim[b])
                rows.append(np.repeat(ra, len(cb)))
                cols.append(np.tile(cb, len(ra)))
    n = int(dims.sum())
    r, c = np.concatenate(rows), np.concatenate(cols)
    pattern = sparse.csr_matrix((np.ones(len(r)), (r, c)), shape=(n, n))
    pattern.data[:] = 1.0  # repeated factor pairs were summed
    return pattern
