"""The SLAM DBN of Wang (2004) fig. 2.5 as a networkx graph, and the EKF's stages as graph
operations on it (figs. 2.6-2.13): moralize, condition on observed nodes, eliminate the past.

Nodes are named ``x0, x1, ...`` (poses, hidden), ``u1, u2, ...`` (odometry, observed),
``z{k}^{j}`` (the sighting of landmark ``j`` at step ``k``, observed) and ``m{j}`` (landmarks,
hidden).  Node attributes: ``kind`` (``pose``, ``odometry``, ``measurement``, ``landmark``),
``observed``, ``time`` (a landmark's first sighting), ``landmark`` and ``measurement`` for
sightings.  Edges: ``x_{k-1} -> x_k <- u_k`` and ``x_k -> z <- m``; a landmark edge carries
``decided_by`` = ``"id"`` (the dataset's ids) or ``"association"`` (a replayed association log).

Observed nodes are conditioned on: they leave the graph without fill-in.  Hidden nodes are
eliminated (summed out): their neighbours become a clique, and the edges that adds are the
*fill-in*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import combinations

from ..datasets import UNKNOWN, Dataset
from ..errors import GraphError
from ..lazy import lazy_import
from ..stage import Stage
from .build import measurement_landmarks

nx = lazy_import("networkx")  # on the first graph drawn or built

__all__ = [
    "STAGE_FIGURES",
    "StageGraph",
    "dbn",
    "eliminate",
    "ekf_stage_graphs",
    "hidden_moral_graph",
    "moralize",
]


def _pose(k: int) -> str:
    return f"x{k}"


def _landmark(j: int) -> str:
    return f"m{j}"


def _sighting(k: int, j: int) -> str:
    return f"z{k}^{j}"


def dbn(data: Dataset, steps: int | None = None, association=None) -> nx.DiGraph:
    """The directed DBN of ``data`` over steps ``0 .. steps`` (all by default).

    Landmark edges come from the dataset's ids or, when it has none, from ``association`` (an
    array of ids per measurement or the EKF's association log); a dataset with neither raises
    :class:`GraphError`.
    """
    decided = "id" if data.known_association and association is None else "association"
    if not data.known_association and association is None:
        raise GraphError(
            f"dataset {data.name!r} has no landmark ids: pass association= (the "
            "EKF's log) to draw the measurement -> landmark edges"
        )
    landmarks = measurement_landmarks(data, association)
    K = data.num_steps if steps is None else steps
    if not 0 <= K <= data.num_steps:
        raise GraphError(f"steps must be in 0..{data.num_steps}, got {steps}")
    g = nx.DiGraph(dataset=data.name)
    for k in range(K + 1):
        g.add_node(_pose(k), kind="pose", observed=False, time=k)
        if k:
            g.add_node(f"u{k}", kind="odometry", observed=True, time=k)
            g.add_edge(_pose(k - 1), _pose(k))
            g.add_edge(f"u{k}", _pose(k))
        rows = data.measurement_slice(k)
        for i in range(rows.start, rows.stop):
            j = int(landmarks[i])
            if j == UNKNOWN:
                continue
            m = _landmark(j)
            if m not in g:
                g.add_node(m, kind="landmark", observed=False, time=k, landmark=j)
            z = _sighting(k, j)
            g.add_node(z, kind="measurement", observed=True, time=k, landmark=j, measurement=i)
            g.add_edge(_pose(k), z)
            g.add_edge(m, z, decided_by=decided)
    return g


def moralize(g: nx.DiGraph) -> nx.Graph:
    """``networkx.moral_graph``: marry the parents of every node, drop the directions."""
    moral = nx.moral_graph(g)
    moral.add_nodes_from(g.nodes(data=True))
    return moral


def eliminate(g: nx.Graph, nodes) -> tuple[nx.Graph, list[tuple[str, str]]]:
    """Remove ``nodes`` in order: observed ones are conditioned on (no fill-in), hidden ones are
    summed out (their neighbours are connected).  Returns the graph and the fill-in edges."""
    g = g.copy()
    fill = []
    for v in nodes:
        if not g.nodes[v].get("observed", False):
            for a, b in combinations(sorted(g.neighbors(v)), 2):
                if not g.has_edge(a, b):
                    g.add_edge(a, b, fill_in=True)
                    fill.append((a, b))
        g.remove_node(v)
    return g, fill


def hidden_moral_graph(g: nx.DiGraph) -> nx.Graph:
    """The moral graph restricted to the hidden nodes (poses and landmarks): the pattern of the
    smoother's information matrix."""
    moral = moralize(g)
    return moral.subgraph([v for v, d in g.nodes(data=True) if not d["observed"]]).copy()


@dataclass(frozen=True)
class StageGraph:
    """One EKF stage as a graph operation (Wang 2004, figs. 2.7, 2.9, 2.11, 2.13).

    ``stage``: which (:class:`~dbnslam.stage.Stage`); ``step``: the time step; ``figure``: the
    dissertation's figure number on the first stage of each kind, ``"-"`` on later ones;
    ``directed``: the model of this stage, the previous undirected model's edges (attribute
    ``prior``) plus the new directed edges; ``moral``: after moralizing; ``result``: after
    conditioning on observed nodes and eliminating the past pose; ``fill_in``: edges the
    elimination added.
    """

    stage: Stage
    step: int
    figure: str
    directed: nx.DiGraph
    moral: nx.Graph
    result: nx.Graph
    fill_in: list = field(default_factory=list)


#: The dissertation's figure of each EKF stage; the first occurrence of a stage in a run is
#: labelled with it, later ones ``"-"``.
STAGE_FIGURES = {s: s.figure for s in Stage}


def _stage(
    stage: Stage, step, prior: nx.Graph, full: nx.DiGraph, new_nodes, eliminate_nodes, figure="-"
) -> StageGraph:
    directed = nx.DiGraph()
    directed.add_nodes_from(prior.nodes(data=True))
    for a, b in prior.edges():
        directed.add_edge(a, b, prior=True)
    directed.add_nodes_from((v, full.nodes[v]) for v in new_nodes)
    for a, b, d in full.edges(data=True):
        if (a in new_nodes or b in new_nodes) and a in directed and b in directed:
            for e in ((a, b), (b, a)):  # the model's own arrow, not the undirected copy
                if directed.has_edge(*e) and directed.edges[e].get("prior"):
                    directed.remove_edge(*e)
            directed.add_edge(a, b, **d)
    # moralize the new directed part, keep the prior's undirected edges
    new_part = nx.DiGraph((a, b) for a, b, d in directed.edges(data=True) if not d.get("prior"))
    moral = nx.Graph(prior)
    moral.add_nodes_from(directed.nodes(data=True))
    if new_part.number_of_edges():
        moral.add_edges_from(moralize(new_part).edges())
    result, fill = eliminate(moral, [v for v in eliminate_nodes if v in moral])
    return StageGraph(stage, step, figure, directed, moral, result, fill)


def ekf_stage_graphs(
    data: Dataset, steps: int | None = None, association=None, placed_at=None
) -> list[StageGraph]:
    """The EKF's stages on the DBN of ``data``, step by step: at ``k = 0`` initialization; at
    every later step prediction (add ``u_k``, ``x_k``; condition on ``u_k``; eliminate
    ``x_{k-1}``), data association (add the sightings and their landmark edges), update
    (condition on the sightings), and initialization of landmarks first seen there.

    ``placed_at``: ``{landmark id: step}`` where one sighting does not place a landmark
    (range-only, bearing-only: the step the EKF's state first holds it; missing: never).
    Until then each of its sightings is an initialization, not an association: the landmark's
    node is in the DBN from its first sighting, with its sightings' edges, but the filter
    holds it only once they place it (:mod:`dbnslam.ekf.cloning`)."""
    full = dbn(data, steps, association)
    K = max(d["time"] for _, d in full.nodes(data=True) if d["kind"] == "pose")
    stages: list[StageGraph] = []
    current = nx.Graph()
    unlabelled = dict(STAGE_FIGURES)  # each figure goes to the first stage of its kind

    def stage(which: Stage, *args):
        return _stage(which, *args, figure=unlabelled.pop(which, "-"))

    sightings: dict[int, list[str]] = {}
    first_seen: dict[int, set[str]] = {}
    for v, d in full.nodes(data=True):  # group once by time, not per step
        if d["kind"] == "measurement":
            sightings.setdefault(d["time"], []).append(v)
        elif d["kind"] == "landmark":
            first_seen.setdefault(d["time"], set()).add(v)

    for k in range(K + 1):
        zs = sightings.get(k, [])
        fresh = first_seen.get(k, set())

        def waits(z, k=k):
            j = full.nodes[z]["landmark"]
            return placed_at is not None and k <= placed_at.get(j, math.inf)

        old_z = [
            z for z in zs if _landmark(full.nodes[z]["landmark"]) not in fresh and not waits(z)
        ]
        new_z = [z for z in zs if z not in old_z]
        if k == 0:
            current.add_node(_pose(0), **full.nodes[_pose(0)])
        else:
            new, gone = [f"u{k}", _pose(k)], [f"u{k}", _pose(k - 1)]
            s = stage(Stage.PREDICTION, k, current, full, new, gone)
            stages.append(s)
            current = s.result
        if old_z:
            s = stage(Stage.ASSOCIATION, k, current, full, old_z, [])
            stages.append(s)
            # the update's own model: the sightings' arrows x_k -> z <- m (fig. 2.13's first
            # panel), moralized into what association left, then conditioned on z
            s = stage(Stage.UPDATE, k, s.result, full, old_z, old_z)
            stages.append(s)
            current = s.result
        if new_z:
            s = stage(Stage.INITIALIZATION, k, current, full, sorted(fresh) + new_z, new_z)
            stages.append(s)
            current = s.result
    return stages
