"""GTSAM's symbolic elimination of the DBN's factor graph: the fill-in each ordering costs."""

from __future__ import annotations

import gtsam
import pandas as pd

from ..datasets import Dataset
from .build import build
from .factors import X, is_pose, key_dim
from .stack import deep_stack

__all__ = ["elimination_table"]


def _symbolic_graph(data: Dataset, association=None) -> tuple[gtsam.SymbolicFactorGraph, list]:
    g, values = build(data, association=association)
    sfg = gtsam.SymbolicFactorGraph()
    for i in range(g.size()):
        sfg.push_factor(*g.at(i).keys())  # every factor here has one or two keys
    return sfg, list(values.keys())


def _orderings(data: Dataset, sfg, keys) -> dict:
    poses = [X(k) for k in range(data.num_poses)]
    lms = sorted(k for k in keys if not is_pose(k))
    chrono = gtsam.Ordering()
    for k in poses + lms:
        chrono.push_back(k)
    out = {
        "chronological, landmarks last (the filter's)": chrono,
        "COLAMD": gtsam.Ordering.ColamdSymbolicFactorGraph(sfg),
    }
    try:
        out["METIS"] = gtsam.Ordering.MetisSymbolicFactorGraph(sfg)
    except (RuntimeError, AttributeError):  # pragma: no cover - a wheel without METIS
        pass
    return out


@deep_stack  # symbolic elimination recurses over the tree too (.stack)
def elimination_table(data: Dataset, association=None) -> pd.DataFrame:
    """Fill-in of GTSAM's symbolic elimination for the filter's order, COLAMD and METIS.

    Per ordering: non-zeros of the square-root information ``R`` (scalar entries, poses 3 and
    landmarks 2 dimensions), the largest clique (variables; for an elimination the largest
    clique is ``1 + parents`` of some conditional) and the number of Bayes-tree cliques.
    """
    sfg, keys = _symbolic_graph(data, association)
    dim = {k: key_dim(k) for k in keys}
    rows = []
    for name, ordering in _orderings(data, sfg, keys).items():
        bn = sfg.eliminateSequential(ordering)
        nnz, largest = 0, 0
        for i in range(bn.size()):
            c = bn.at(i)
            ks = list(c.keys())
            front, parents = ks[: c.nrFrontals()], ks[c.nrFrontals() :]
            df = sum(dim[k] for k in front)
            nnz += df * (df + 1) // 2 + df * sum(dim[k] for k in parents)
            largest = max(largest, len(ks))
        tree = sfg.eliminateMultifrontal(ordering)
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
