"""GTSAM's symbolic elimination of the DBN's factor graph: the fill-in each ordering costs."""

from __future__ import annotations

import gtsam
import numpy as np
import pandas as pd

from ..datasets import UNKNOWN, Dataset
from .build import measurement_landmarks
from .factors import L, X, is_pose, key_dim
from .stack import deep_stack

__all__ = ["elimination_table"]


def _symbolic_graph(data: Dataset, association=None) -> tuple[gtsam.SymbolicFactorGraph, list]:
    """The structure of :func:`~.build.build`'s graph, factor for factor and in its order (the
    prior on ``X(0)``; per step its odometry, then its sightings), without building the
    nonlinear factors; and the variables, sorted as ``gtsam.Values`` keeps them."""
    landmarks = measurement_landmarks(data, association)
    sfg = gtsam.SymbolicFactorGraph()
    sfg.push_factor(X(0))
    for k in range(data.num_poses):
        if k:
            sfg.push_factor(X(k - 1), X(k))
        rows = data.measurement_slice(k)
        for i in range(rows.start, rows.stop):
            if landmarks[i] != UNKNOWN:
                sfg.push_factor(X(k), L(int(landmarks[i])))
    seen = sorted(set(landmarks.tolist()) - {UNKNOWN})
    return sfg, sorted([X(k) for k in range(data.num_poses)] + [L(j) for j in seen])


FILTER_ORDER = "chronological, landmarks last (the filter's)"


def _orderings(data: Dataset, sfg, keys, only: str | None = None) -> dict:
    """The orderings by name (:data:`FILTER_ORDER`, ``"COLAMD"``, ``"METIS"`` where the wheel
    has it); ``only``: just that one (each fill-reducing ordering costs a pass over the graph)."""
    out = {}
    if only in (None, FILTER_ORDER):
        chrono = gtsam.Ordering()
        for k in [X(k) for k in range(data.num_poses)] + sorted(k for k in keys if not is_pose(k)):
            chrono.push_back(k)
        out[FILTER_ORDER] = chrono
    if only in (None, "COLAMD"):
        out["COLAMD"] = gtsam.Ordering.ColamdSymbolicFactorGraph(sfg)
    if only in (None, "METIS"):
        try:
            out["METIS"] = gtsam.Ordering.MetisSymbolicFactorGraph(sfg)
        except (RuntimeError, AttributeError):  # pragma: no cover - a wheel without METIS
            pass
    return out


class _Structure:
    """One dataset's symbolic factor graph (:func:`_symbolic_graph`), its orderings and their
    multifrontal Bayes trees, each computed once, when first asked for."""

    def __init__(self, data: Dataset, association):
        self.data = data
        self.association = None if association is None else np.array(association, copy=True)
        self.sfg, self.keys = _symbolic_graph(data, association)
        self._orderings: dict = {}
        self._trees: dict = {}

    def is_for(self, data: Dataset, association) -> bool:
        if self.data is not data:
            return False
        if association is None or self.association is None:
            return association is None and self.association is None
        return np.array_equal(self.association, association)

    def orderings(self, only: str | None = None) -> dict:
        """:func:`_orderings` of this graph (``only``: that one), each computed once."""
        names = (FILTER_ORDER, "COLAMD", "METIS") if only is None else (only,)
        for name in names:
            if name not in self._orderings:
                self._orderings.update(_orderings(self.data, self.sfg, self.keys, only=name))
        return {n: self._orderings[n] for n in names if n in self._orderings}

    def tree(self, name: str):
        """GTSAM's multifrontal Bayes tree in ordering ``name``."""
        if name not in self._trees:
            self._trees[name] = self.sfg.eliminateMultifrontal(self.orderings(name)[name])
        return self._trees[name]


_LAST: list[_Structure] = []  # the last dataset's: a report's fill-in and Bayes-tree figures


def structure(data: Dataset, association=None) -> _Structure:
    """The :class:`_Structure` of ``data`` (with ``association``), the one kept from the last
    call when it was for the same dataset object and association (datasets are immutable),
    else a new one, which is then kept."""
    if _LAST and _LAST[0].is_for(data, association):
        return _LAST[0]
    _LAST[:] = [_Structure(data, association)]
    return _LAST[0]


@deep_stack  # symbolic elimination recurses over the tree too (.stack)
def elimination_table(data: Dataset, association=None) -> pd.DataFrame:
    """Fill-in of GTSAM's symbolic elimination for the filter's order, COLAMD and METIS.

    Per ordering: non-zeros of the square-root information ``R`` (scalar entries, poses 3 and
    landmarks 2 dimensions), the largest clique (variables; for an elimination the largest
    clique is ``1 + parents`` of some conditional) and the number of Bayes-tree cliques.
    """
    shape = structure(data, association)
    sfg, keys = shape.sfg, shape.keys
    dim = {k: key_dim(k) for k in keys}
    rows = []
    for name, ordering in shape.orderings().items():
        bn = sfg.eliminateSequential(ordering)
        nnz, largest = 0, 0
        for i in range(bn.size()):
            c = bn.at(i)
            dims = list(map(dim.__getitem__, c.keys()))  # (map: up to every landmark each)
            df = sum(dims[: c.nrFrontals()])
            nnz += df * (df + 1) // 2 + df * sum(dims[c.nrFrontals() :])
            largest = max(largest, len(dims))
        tree = shape.tree(name)
        rows.append(
            {
                "dataset": data.name,
                "ordering": name,
                "nnz_R": nnz,
                "largest_clique": largest,
                "cliques": tree.size(),
            }
        )
    n = sum(dim.values())
    frame = pd.DataFrame(rows)
    frame["dense_R"] = n * (n + 1) // 2
    return frame
