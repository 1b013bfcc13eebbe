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
import numpy as np

from ..datasets import UNKNOWN, Dataset
from ..errors import GraphError
from ..lazy import lazy_import
from .build import build, measurement_landmarks
from .elimination import FILTER_ORDER, structure
from .factors import is_pose, key_dim
from .stack import deep_stack

nx = lazy_import("networkx")  # on the first graph drawn or built

__all__ = ["BAYES_TREE_ORDERINGS", "bayes_tree", "bayes_tree_top", "factor_graph"]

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
    tree, keys = _eliminated(data, ordering, association)
    return _labelled(data, ordering, tree, keys, _Skeleton(tree, keys))[0]


@deep_stack
def bayes_tree_top(
    data: Dataset,
    ordering: str = "colamd",
    association=None,
    most: int = 300,
    levels: int = 24,
) -> nx.DiGraph:
    """The part of :func:`bayes_tree` a figure can show: the ``most`` cliques nearest the root
    (breadth first, at most ``levels`` levels below it), labelled as there, without labelling
    the others (in the filter's order each of thousands of cliques names every landmark in its
    separator).  Graph attributes as :func:`bayes_tree`'s (``largest`` over the whole tree),
    plus ``cliques``, the whole tree's count, and ``hidden``: for each drawn clique whose
    children are not all drawn, how many cliques hang below it undrawn (GTSAM's
    ``treeSize``).  The same nodes, attributes and edges as the whole tree cut by
    ``plotting.top_of_tree``, each clique's children in the whole tree's order (tested)."""
    tree, keys = _eliminated(data, ordering, association)
    skeleton = _Skeleton(tree, keys)
    roots = [v for v in skeleton.order if v not in skeleton.parent]
    kept = nearest_the_roots(roots, skeleton.children.__getitem__, most, levels)
    out, label_of = _labelled(data, ordering, tree, keys, skeleton, kept)
    out.graph["cliques"] = len(skeleton.order)
    hidden = {}
    for v in kept:
        if below := [c for c in skeleton.children[v] if c not in kept]:
            hidden[label_of[v]] = sum(tree[c].treeSize() for c in below)
    out.graph["hidden"] = hidden
    return out


def nearest_the_roots(roots, children, most: int, levels: int) -> set:
    """The ``most`` nodes nearest ``roots`` of a tree, breadth first, at most ``levels`` levels
    below them (``children(v)``: ``v``'s children in order): what a tree figure can show."""
    kept, queue = set(), [(v, 0) for v in roots]
    for v, depth in queue:  # breadth first; the queue grows as it is read
        if len(kept) >= most:
            break
        if depth >= levels:
            continue
        kept.add(v)
        queue.extend((c, depth + 1) for c in children(v))
    return kept


def _eliminated(data: Dataset, ordering: str, association):
    """GTSAM's symbolic Bayes tree of ``data`` in ``ordering`` and the variables' keys."""
    if ordering not in BAYES_TREE_ORDERINGS:
        raise GraphError(
            f"bayes_tree: unknown ordering {ordering!r}; choose from {BAYES_TREE_ORDERINGS}"
        )
    shape = structure(data, association)  # shared with the fill-in table of the same data
    long = {"filter": FILTER_ORDER, "colamd": "COLAMD", "metis": "METIS"}[ordering]
    if long not in shape.orderings(long):  # pragma: no cover - a wheel without METIS
        raise GraphError("bayes_tree: this GTSAM has no METIS ordering")
    return shape.tree(long), shape.keys


class _Skeleton:
    """The shape of a Bayes tree without its labels, a clique named by its first frontal key:
    ``order`` (the order in which walking the variables meets the cliques, child before
    parent), ``parent``, ``children`` (in the order they are met), ``largest`` clique size
    (variables).  Reads only counts and one key per clique from GTSAM."""

    def __init__(self, tree, keys):
        self.order: list[int] = []
        self.parent: dict[int, int] = {}
        self.children: dict[int, list[int]] = {}
        self.largest = 0
        done: set[int] = set()  # cliques whose parent is known (or that are roots)
        for key in keys:  # every variable is a frontal of exactly one clique
            clique = tree[key]
            c = clique.conditional()
            child = c.firstFrontalKey()
            if child in done:
                continue
            done.add(child)
            if child not in self.children:
                self._meet(child, c)
            if clique.isRoot():
                continue
            up = clique.parent().conditional()
            parent = up.firstFrontalKey()
            if parent not in self.children:
                self._meet(parent, up)
            self.parent[child] = parent
            self.children[parent].append(child)

    def _meet(self, first: int, conditional) -> None:
        self.order.append(first)
        self.children[first] = []
        self.largest = max(self.largest, conditional.nrFrontals() + conditional.nrParents())


def _labelled(data: Dataset, ordering: str, tree, keys, skeleton: _Skeleton, kept=None):
    """``(graph, labels)``: the cliques of ``tree`` in ``kept`` (first frontal keys; default
    all) as networkx nodes ``"frontals : separator"`` with their attributes (:func:`bayes_tree`),
    in the skeleton's order, and the edges between them, parent to child; ``labels`` the node
    of each clique."""
    out = nx.DiGraph(ordering=ordering, dataset=data.name)
    names = {k: _name(k) for k in keys}  # once per variable, not once per clique it is in
    dims = {k: key_dim(k) for k in keys}
    cliques = [v for v in skeleton.order if kept is None or v in kept]
    label_of: dict[int, str] = {}
    for first in cliques:
        c = tree[first].conditional()
        ks = list(c.keys())
        front, sep = (
            [names[k] for k in ks[: c.nrFrontals()]],
            [names[k] for k in ks[c.nrFrontals() :]],
        )
        name = ", ".join(front) + (" : " + ", ".join(sep) if sep else "")
        out.add_node(
            name, frontals=front, separator=sep, size=len(ks), dim=sum(dims[k] for k in ks)
        )
        label_of[first] = name
    for first in cliques:
        for child in skeleton.children[first]:
            if child in label_of:
                out.add_edge(label_of[first], label_of[child])
    out.graph["largest"] = skeleton.largest
    return out, label_of


def factor_graph(data: Dataset, steps: int | None = None, association=None) -> nx.Graph:
    """GTSAM's factor graph of ``data`` over the first ``steps`` steps (:func:`build`) as a
    bipartite networkx graph: variable nodes ``x3``, ``m17`` (``kind`` ``"pose"`` /
    ``"landmark"``, ``time`` the step or first sighting) and one node per factor ``f0``, ``f1``,
    ... (``kind`` ``"factor"``, ``factor`` the GTSAM class name, ``time`` its latest pose), an
    edge between a factor and each variable it involves."""
    # the structure only: any start will do (data whose landmarks wait need none placed);
    # the values of landmarks past the prefix are not read
    ids = set(measurement_landmarks(data, association).tolist()) - {UNKNOWN}
    poses = data.dead_reckoning()[: (data.num_poses if steps is None else steps + 1)]
    g, _ = build(
        data, steps, initial=(poses, {j: np.zeros(2) for j in ids}), association=association
    )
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
