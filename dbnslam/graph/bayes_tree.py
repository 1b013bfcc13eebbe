"""GTSAM's factor graph of the DBN and its symbolic Bayes tree by elimination ordering, as
networkx graphs (for drawing and teaching).

Eliminating the factor graph in an order gives a Bayes tree (Kaess et al., "The Bayes tree",
2010): each clique holds the variables eliminated together (frontals) and the variables they are
still conditioned on (separator).  The filter's order - past poses first, landmarks last - is
the one the EKF uses: eliminating every pose leaves the landmarks and the current pose in one
dense root clique, which is the EKF's full covariance.  COLAMD keeps the cliques small.
"""

from __future__ import annotations

import gtsam
import networkx as nx

from ..datasets import Dataset
from ..errors import GraphError
from .build import build
from .elimination import FILTER_ORDER, _orderings, _symbolic_graph
from .factors import is_pose, key_dim
from .stack import deep_stack

__all__ = ["BAYES_TREE_ORDERINGS", "bayes_tree", "factor_graph"]

#: Orderings by short name: ``"filter"`` (chronological poses, then landmarks: the EKF's),
#: ``"colamd"`` and ``"metis"`` (GTSAM's fill-reducing orderings).
BAYES_TREE_ORDERINGS = ("filter", "colamd", "metis")


def _name(key: int) -> str:
    """``x3`` / ``m17``: the DBN's node names (:mod:`dbnslam.graph.dbn`)."""
    sym = gtsam.Symbol(key)
    return f"{'x' if is_pose(key) else 'm'}{sym.index()}"


@deep_stack  # symbolic elimination recurses over the tree too (.stack)
def bayes_tree(data: Dataset, ordering: str = "colamd", association=None) -> nx.DiGraph:
    """The Bayes tree of ``data``'s factor graph eliminated in ``ordering`` (GTSAM's symbolic
    multifrontal elimination), as a tree of cliques, edges from parent to child.

    Each node is a clique, labelled ``"frontals : separator"`` with attributes ``frontals`` and
    ``separator`` (DBN node names, ``x3``, ``m17``), ``size`` (variables in the clique) and
    ``dim`` (scalar dimension: poses 3, landmarks 2).  Graph attributes: ``ordering``,
    ``dataset``, ``largest`` (the largest clique's size).

    Raises
    ------
    GraphError
        for an unknown ordering (or METIS missing from the GTSAM wheel).
    """
    if ordering not in BAYES_TREE_ORDERINGS:
        raise GraphError(
            f"bayes_tree: unknown ordering {ordering!r}; choose from {BAYES_TREE_ORDERINGS}"
        )
    sfg, keys = _symbolic_graph(data, association)
    long = {"filter": FILTER_ORDER, "colamd": "COLAMD", "metis": "METIS"}[ordering]
    by_name = _orderings(data, sfg, keys, only=long)
    if long not in by_name:  # pragma: no cover - a wheel without METIS
        raise GraphError("bayes_tree: this GTSAM has no METIS ordering")
    tree = sfg.eliminateMultifrontal(by_name[long])
    out = nx.DiGraph(ordering=ordering, dataset=data.name)
    names = {k: _name(k) for k in keys}  # once per variable, not once per clique it is in
    dims = {k: key_dim(k) for k in keys}
    labels: dict[int, str] = {}  # a clique's label by its first frontal variable

    def label(clique) -> str:
        c = clique.conditional()
        first = c.firstFrontalKey()
        if (name := labels.get(first)) is not None:
            return name
        ks = list(c.keys())
        front, sep = (
            [names[k] for k in ks[: c.nrFrontals()]],
            [names[k] for k in ks[c.nrFrontals() :]],
        )
        name = ", ".join(front) + (" : " + ", ".join(sep) if sep else "")
        out.add_node(
            name, frontals=front, separator=sep, size=len(ks), dim=sum(dims[k] for k in ks)
        )
        labels[first] = name
        return name

    for key in keys:  # every variable is a frontal of exactly one clique
        clique = tree[key]
        child = label(clique)
        if not clique.isRoot():
            out.add_edge(label(clique.parent()), child)
    out.graph["largest"] = max(d["size"] for _, d in out.nodes(data=True))
    return out


def factor_graph(data: Dataset, steps: int | None = None, association=None) -> nx.Graph:
    """GTSAM's factor graph of ``data`` over the first ``steps`` steps (:func:`build`) as a
    bipartite networkx graph: variable nodes ``x3``, ``m17`` (``kind`` ``"pose"`` /
    ``"landmark"``, ``time`` the step or first sighting) and one node per factor ``f0``, ``f1``,
    ... (``kind`` ``"factor"``, ``factor`` the GTSAM class name, ``time`` its latest pose), an
    edge between a factor and each variable it involves."""
    g, _ = build(data, steps, association=association)
    out = nx.Graph(dataset=data.name)
    for i in range(g.size()):
        f = g.at(i)
        keys = list(f.keys())
        names = [_name(k) for k in keys]
        times = [gtsam.Symbol(k).index() for k in keys if is_pose(k)]
        for k, name in zip(keys, names, strict=True):
            if name not in out:
                first = max(times) if times else 0
                kind = "pose" if is_pose(k) else "landmark"
                out.add_node(name, kind=kind, time=gtsam.Symbol(k).index() if is_pose(k) else first)
        out.add_node(f"f{i}", kind="factor", factor=type(f).__name__, time=max(times, default=0))
        out.add_edges_from((f"f{i}", name) for name in names)
    return out
