"""The toolkit's drawing primitives, all in one place, each ``plot_*_on_axes(ax, ...)`` drawing
into a given Axes and returning it: the dependency structure - DBN drawings in the
dissertation's conventions (:func:`dbn_figures`, figs. 2.5-2.13), GTSAM's symbolic elimination
by ordering (the table is computed by :func:`dbnslam.graph.elimination.elimination_table`),
the Bayes tree by ordering (:func:`dbnslam.graph.bayes_tree`), factor graphs - and Gaussians
and matrices (confidence ellipses, covariance, correlation and information heatmaps, labelled
state matrices; written in :mod:`dbnslam.gaussian_plots`, re-exported here).  The structure
itself lives with the math (:mod:`dbnslam.graph.dbn`, :mod:`dbnslam.graph.elimination`); the
comparison's figures (:mod:`dbnslam.compare.figures`)
and the spatial scenes (:mod:`dbnslam.scenes`) are assembled from these primitives.

Drawing conventions (Wang 2004, fig. 2.5): hidden continuous nodes are clear circles, observed
nodes shaded; landmarks are squares; landmark -> measurement edges, which data association
decides, dotted blue; fill-in edges dashed red; the layout is time-ordered
(odometry above, poses in the middle, sightings below, landmarks at the bottom).
"""

from __future__ import annotations

import textwrap

import matplotlib.pyplot as plt
import networkx as nx
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D

from .datasets import Dataset
from .gaussian_plots import (
    CONFIDENCE,
    label_state_axes,
    plot_correlation_on_axes,
    plot_covariance_on_axes,
    plot_ellipse_on_axes,
    plot_ellipses_on_axes,
    plot_information_spy_on_axes,
    plot_state_matrix_on_axes,
)
from .graph.bayes_tree import bayes_tree_top, nearest_the_roots
from .graph.dbn import StageGraph, dbn, ekf_stage_graphs
from .stage import Stage
from .text import printable

__all__ = [
    "CONFIDENCE",
    "bayes_tree_figure",
    "dbn_figures",
    "label_state_axes",
    "layout",
    "legend_on_axes",
    "plot_bayes_tree_on_axes",
    "plot_correlation_on_axes",
    "plot_covariance_on_axes",
    "plot_dbn_on_axes",
    "plot_ellipse_on_axes",
    "plot_ellipses_on_axes",
    "plot_factor_graph_on_axes",
    "plot_fill_in_on_axes",
    "plot_information_spy_on_axes",
    "plot_state_matrix_on_axes",
    "save_png",
]


def save_png(fig, path, dpi: int = 110) -> None:
    """Write ``fig`` as the toolkit's PNGs are written: ``dpi`` 110, and zlib level 1 (the
    heatmaps of a large joint are noise to a compressor: level 6, Pillow's default, made the
    file 3 % smaller at 1.25x the time of the whole save)."""
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": 1})


def legend_on_axes(ax, most: int = 14, **kwargs):
    """``ax.legend(**kwargs)`` with at most ``most`` entries: past that the first ``most - 1``
    and one line saying how many more there are (36 estimators' names beside an 8-inch plot
    collapse its axes; the report's table and its interactive page list them all)."""
    handles, labels = ax.get_legend_handles_labels()
    if len(handles) > most:
        extra = len(handles) - (most - 1)
        handles = [*handles[: most - 1], Line2D([], [], linestyle="none")]
        labels = [*labels[: most - 1], f"\u2026 and {extra} more (see the table)"]
    return ax.legend(handles, labels, **kwargs)


CAPTIONS = {
    "2.5": "A DBN of the SLAM problem of duration {n}: motion measurements u, robot x, "
    "perception measurements z, stationary objects m",
    "2.7": "Initialization: moralize, condition on the observed z; robot and objects directly "
    "dependent",
    "2.9": "Prediction: add u1 and x1, moralize, condition on u1, eliminate x0 (fill-in dashed)",
    "2.11": "Data association: new measurements linked to the map by association edges "
    "(dotted blue)",
    "2.13": "Update: condition on the measurements; robot and objects fully correlated",
}


def layout(g) -> dict:
    """Time-ordered positions: u above, x in the middle, z below, landmarks at the bottom (on a
    shallow arc when there are more than two)."""
    pos = {}
    lms = sorted(v for v, d in g.nodes(data=True) if d.get("kind") == "landmark")
    for v, d in g.nodes(data=True):
        kind, t = d.get("kind"), d.get("time", 0)
        if kind == "pose":
            pos[v] = (2.0 * t, 1.0)
        elif kind == "odometry":
            pos[v] = (2.0 * t - 1.0, 2.0)
        elif kind == "measurement":
            j = lms.index(f"m{d['landmark']}") if f"m{d['landmark']}" in lms else 0
            pos[v] = (2.0 * t + 0.6 * (j - (len(lms) - 1) / 2), 0.0)
        else:  # on a shallow arc, so that edges between landmarks stay visible
            j = lms.index(v)
            span = max(2.0 * max(dd.get("time", 0) for _, dd in g.nodes(data=True)), 2.0)
            t = (j + 0.5) / max(len(lms), 1)
            pos[v] = (span * t, -1.2 - (0.9 * np.sin(np.pi * t) if len(lms) > 2 else 0.0))
    return pos


def _label(v: str) -> str:
    """``x0`` -> ``$x_{0}$``, ``z1^2`` -> ``$z_{1}^{2}$`` (the dissertation's notation)."""
    base, rest = v[0], v[1:]
    if "^" in rest:
        k, j = rest.split("^")
        return f"${base}_{{{k}}}^{{{j}}}$"
    return f"${base}_{{{rest}}}$"


def plot_dbn_on_axes(ax, g, title: str = "", fill_in=(), pos=None, married=()):
    """Draw a (directed or undirected) DBN fragment in the dissertation's conventions.

    ``pos`` fixes node positions (default :func:`layout`), so that panels of one example line up;
    ``fill_in`` edges are dashed red, ``married`` edges (added by moralizing) dash-dotted green.
    """
    pos = layout(g) if pos is None else {v: pos[v] for v in g.nodes}
    hidden = [v for v, d in g.nodes(data=True) if not d.get("observed")]
    observed = [v for v, d in g.nodes(data=True) if d.get("observed")]
    lms = [v for v in hidden if g.nodes[v].get("kind") == "landmark"]
    poses = [v for v in hidden if v not in lms]
    common = dict(ax=ax, pos=pos, node_size=650, edgecolors="black", linewidths=1.2)
    nx.draw_networkx_nodes(g, nodelist=poses, node_color="white", node_shape="o", **common)
    nx.draw_networkx_nodes(g, nodelist=lms, node_color="white", node_shape="s", **common)
    nx.draw_networkx_nodes(g, nodelist=observed, node_color="0.75", node_shape="o", **common)
    fill = {tuple(sorted(e)) for e in fill_in}
    wed = {tuple(sorted(e)) for e in married} - fill
    plain = [e for e in g.edges() if tuple(sorted(e)) not in fill | wed]
    directed = g.is_directed()
    prior = [e for e in plain if directed and g.edges[e].get("prior")]
    arrows = [e for e in plain if directed and not g.edges[e].get("prior")]
    undirected = plain if not directed else prior
    assoc = [e for e in arrows if g.edges[e].get("decided_by")]  # m -> z: decided by association
    nx.draw_networkx_edges(
        g,
        pos,
        ax=ax,
        edgelist=[e for e in arrows if e not in assoc],
        arrows=True,
        arrowsize=14,
        node_size=650,
    )
    nx.draw_networkx_edges(
        g,
        pos,
        ax=ax,
        edgelist=assoc,
        arrows=True,
        arrowsize=14,
        node_size=650,
        style="dotted",
        edge_color="tab:blue",
    )
    nx.draw_networkx_edges(nx.Graph(undirected), pos, ax=ax, edgelist=undirected, node_size=650)
    for edges, style, color in ((fill, "dashed", "tab:red"), (wed, "dashdot", "tab:green")):
        edges = list(edges)
        nx.draw_networkx_edges(
            nx.Graph(edges),
            pos,
            ax=ax,
            edgelist=edges,
            node_size=650,
            style=style,
            edge_color=color,
            width=1.6,
        )
    nx.draw_networkx_labels(g, pos, ax=ax, labels={v: _label(v) for v in g.nodes}, font_size=10)
    ax.set_title(title, fontsize="small")
    ax.axis("off")
    ax.margins(0.15)
    return ax


#: What the last panel of each stage figure shows (Wang 2004, the text beside each figure).
_RESULT_TITLES = {
    Stage.INITIALIZATION: "3. conditioned on the observed z: robot and objects directly dependent",
    Stage.PREDICTION: "3. conditioned on u, the past pose eliminated (fill-in dashed red)",
    Stage.UPDATE: "3. conditioned on the observed z: robot and objects fully correlated",
}


def _married(stage: StageGraph) -> list:
    """The moral graph's edges that are not edges of the directed model (parents married)."""
    return [
        (a, b)
        for a, b in stage.moral.edges()
        if not stage.directed.has_edge(a, b) and not stage.directed.has_edge(b, a)
    ]


def _stage_figure(stage: StageGraph, number: str, caption: str, pos: dict):
    """The steps the text describes, one panel each: the directed model, the moral graph, and
    (except at data association, which eliminates nothing) the graph after conditioning on the
    observed nodes and eliminating."""
    panels = 2 if stage.stage is Stage.ASSOCIATION else 3
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4.4), layout="constrained")
    plot_dbn_on_axes(
        axes[0],
        stage.directed,
        f"1. {stage.stage} at step {stage.step}: the directed model",
        pos=pos,
    )
    plot_dbn_on_axes(
        axes[1],
        stage.moral,
        "2. moralized (parents married: dash-dotted green)",
        pos=pos,
        married=_married(stage),
    )
    if panels == 3:
        plot_dbn_on_axes(axes[2], stage.result, _RESULT_TITLES[stage.stage], stage.fill_in, pos=pos)
    else:
        axes[1].set_title(
            "2. moralized; association conditions on nothing and eliminates nothing",
            fontsize="small",
        )
    fig.suptitle(textwrap.fill(f"Figure {number} (regenerated): {caption}", 120), fontsize="medium")
    return fig


def dbn_figures(data: Dataset) -> dict:
    """``{figure number: Figure}`` for the duration-``n`` example: fig. 2.5 (the DBN) and the
    stage graphs of figs. 2.7, 2.9, 2.11, 2.13 (the first occurrence of each stage)."""
    figs = {}
    g = dbn(data)
    pos = layout(g)
    fig, ax = plt.subplots(figsize=(8, 4.8), layout="constrained")
    plot_dbn_on_axes(ax, g, "hidden: clear; observed: shaded; landmarks: squares", pos=pos)
    fig.suptitle(
        textwrap.fill("Figure 2.5 (regenerated): " + CAPTIONS["2.5"].format(n=data.num_poses), 80),
        fontsize="medium",
    )
    figs["2.5"] = fig
    for stage in ekf_stage_graphs(data):
        if stage.figure in CAPTIONS:
            figs[stage.figure] = _stage_figure(stage, stage.figure, CAPTIONS[stage.figure], pos)
    return dict(sorted(figs.items(), key=lambda item: tuple(map(int, item[0].split(".")))))


def plot_fill_in_on_axes(ax, table: pd.DataFrame):
    """Bars of the non-zeros of ``R`` per ordering (log scale), labelled with the largest clique."""
    names = [o.split(",")[0] for o in table["ordering"]]
    bars = ax.bar(names, table["nnz_R"], color=["tab:red", "tab:blue", "tab:green"][: len(table)])
    for bar, clique in zip(bars, table["largest_clique"], strict=True):
        ax.annotate(
            f"largest clique {clique}",
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            ha="center",
            va="bottom",
            fontsize="small",
        )
    ax.axhline(table["dense_R"].iloc[0], color="0.5", ls="--", lw=0.8, label="dense R")
    ax.set_yscale("log")
    ax.set_ylabel("non-zeros of R")
    ax.set_title(
        f"{printable(table['dataset'].iloc[0])}: fill-in of GTSAM's elimination by ordering",
        fontsize="small",
    )
    ax.legend(loc="lower left", fontsize="small")
    return ax


def _tree_layout(tree: nx.DiGraph) -> dict:
    """Root at the top, children below; leaves side by side in depth-first order, a parent
    centred over its children."""
    pos, next_x = {}, [0.0]
    roots = [v for v in tree if tree.in_degree(v) == 0]
    for root in roots:
        stack = [(root, 0, False)]
        while stack:  # post-order without recursion (a filter-order tree is a long chain)
            v, depth, done = stack.pop()
            children = list(tree.successors(v))
            if done or not children:
                if children:
                    x = sum(pos[c][0] for c in children) / len(children)
                else:
                    x, next_x[0] = next_x[0], next_x[0] + 1.0
                pos[v] = (x, -float(depth))
                continue
            stack.append((v, depth, True))
            stack.extend((c, depth + 1, False) for c in reversed(children))
    return pos


#: The most cliques, and levels below the root, a Bayes tree figure draws: beyond them, the
#: cliques nearest the root.
READABLE_CLIQUES = 300
READABLE_LEVELS = 24


def top_of_tree(tree: nx.DiGraph, most: int, levels: int = READABLE_LEVELS):
    """The ``most`` cliques nearest the roots (breadth first, at most ``levels`` levels deep) as
    a tree, and for each drawn clique whose children are not all drawn, how many cliques hang
    below it undrawn."""
    roots = [v for v in tree if tree.in_degree(v) == 0]
    kept = nearest_the_roots(roots, tree.successors, most, levels)
    hidden = {}
    for v in kept:
        below = [c for c in tree.successors(v) if c not in kept]
        if below:
            hidden[v] = sum(1 + len(nx.descendants(tree, c)) for c in below)
    return tree.subgraph(kept).copy(), hidden


def plot_bayes_tree_on_axes(
    ax,
    tree: nx.DiGraph,
    labels: bool | None = None,
    vmax: int | None = None,
    most: int = READABLE_CLIQUES,
):
    """A Bayes tree from :func:`dbnslam.graph.bayes_tree`: one node per clique, area and colour
    by the clique's size (variables), labelled ``frontals : separator`` when ``labels`` (default:
    trees of at most 12 cliques); ``vmax``: the clique size at the top of the colour scale
    (default the largest here), to compare trees on one scale.  A tree of more than ``most``
    cliques is summarized: the ``most`` nearest the root are drawn, each undrawn subtree is a
    grey triangle under its parent, and the title says how many are shown.  A tree from
    :func:`dbnslam.graph.bayes_tree_top` is that summary already (``most`` is its own)."""
    largest = tree.graph["largest"]
    if "hidden" in tree.graph:  # summarized where it was built
        total, hidden = tree.graph["cliques"], tree.graph["hidden"]
    else:
        total = tree.number_of_nodes()
        tree, hidden = top_of_tree(tree, most)
    pos = _tree_layout(tree)
    sizes = [tree.nodes[v]["size"] for v in tree]
    labels = tree.number_of_nodes() <= 12 if labels is None else labels
    small = tree.number_of_nodes() > 40
    nx.draw_networkx_edges(tree, pos, ax=ax, arrows=False, width=0.5 if small else 1.0)
    if hidden:
        xs, ys = zip(*(pos[v] for v in hidden), strict=True)
        ax.scatter(xs, [y - 0.45 for y in ys], marker="v", s=14, color="0.6", zorder=0)
    # the largest node as wide as the room one level or one leaf has (in points), so that
    # nodes do not cover each other; area proportional to the clique's size
    box = ax.get_window_extent()
    levels = 1 + max(-y for _, y in pos.values())
    leaves = 1 + max(x for x, _ in pos.values()) - min(x for x, _ in pos.values())
    room = min(0.8 * box.height / levels, 0.8 * box.width / leaves, 40.0) * 72 / ax.figure.dpi
    scale = max(room, 3.0) ** 2 / max(largest, 1)
    nodes = nx.draw_networkx_nodes(
        tree,
        pos,
        ax=ax,
        node_size=[scale * s for s in sizes],
        node_color=sizes,
        cmap="viridis",
        vmin=1,
        vmax=max(vmax or largest, 2),
        edgecolors="black",
        linewidths=0.3 if small else 0.8,
    )
    ax.figure.colorbar(nodes, ax=ax, label="clique size (variables)", shrink=0.8)
    note = ""
    if labels and not _clique_labels(ax, tree, pos, [scale * s for s in sizes]):
        note = "\n(clique labels hidden: they would overlap at this size)"
    shown = (
        f"\nthe {tree.number_of_nodes()} nearest the root shown; ▼: {sum(hidden.values())} more"
        if hidden
        else ""
    )
    ax.set_title(
        f"{tree.graph['ordering']}: {total} cliques, the largest {largest} variables{shown}{note}",
        fontsize="small",
    )
    ax.axis("off")
    ax.margins(0.1)
    return ax


def _clique_labels(ax, tree: nx.DiGraph, pos: dict, node_sizes: list[float]) -> bool:
    """Label each clique below its node, ``frontals`` over ``: separator``, on a white box (edges
    never run through the text); when two labels, or a label and another node, would overlap,
    the frontals alone are tried, then nothing.  ``True`` when labels were drawn."""
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    radius = {v: np.sqrt(s) / 2 for v, s in zip(tree, node_sizes, strict=True)}  # points

    def node_box(v):
        x, y = ax.transData.transform(pos[v])
        r = radius[v] * fig.dpi / 72
        return (x - r, y - r, x + r, y + r)

    def overlap(a, b) -> bool:
        return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]

    for form in ("full", "frontals"):
        texts = {}
        for v, (x, y) in pos.items():
            frontals, _, separator = v.partition(" : ")
            text = f"{frontals}\n: {separator}" if form == "full" and separator else frontals
            texts[v] = ax.annotate(
                text, (x, y), xytext=(0, -radius[v] - 2), textcoords="offset points",
                ha="center", va="top", fontsize="x-small", zorder=5,
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none",
                      "alpha": 0.9},
            )  # fmt: skip
        boxes = {v: t.get_window_extent(renderer).extents for v, t in texts.items()}
        clash = any(
            overlap(boxes[a], boxes[b]) for i, a in enumerate(boxes) for b in list(boxes)[i + 1 :]
        ) or any(overlap(boxes[a], node_box(b)) for a in boxes for b in pos if b != a)
        if not clash:
            return True
        for t in texts.values():
            t.remove()
    return False


def bayes_tree_figure(data: Dataset, association=None):
    """GTSAM's Bayes tree of ``data``'s factor graph for the filter's order (past poses first,
    landmarks last) beside COLAMD's: the filter's order ends in one dense root clique (the
    EKF's full covariance), COLAMD's cliques stay small."""
    trees = [
        bayes_tree_top(data, ordering, association, READABLE_CLIQUES, READABLE_LEVELS)
        for ordering in ("filter", "colamd")
    ]  # only what is drawn is labelled (time in proportion to it)
    top = max(t.graph["largest"] for t in trees)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    for ax, tree in zip(axes, trees, strict=True):
        plot_bayes_tree_on_axes(ax, tree, vmax=top)
    fig.suptitle(
        f"{printable(data.name)}: the Bayes tree by elimination ordering (node area = clique size)",
        fontsize="medium",
    )
    return fig


def plot_factor_graph_on_axes(ax, g: nx.Graph, title: str = ""):
    """A factor graph from :func:`dbnslam.graph.factor_graph`: poses circles, landmarks squares,
    factors small black squares, laid out by time like the DBN drawings."""
    pos = {}
    lms = sorted(v for v, d in g.nodes(data=True) if d["kind"] == "landmark")
    pose_times = [d["time"] for _, d in g.nodes(data=True) if d["kind"] == "pose"]
    t0 = min(pose_times, default=0)  # a window of a longer run starts at its left edge
    span = max(2.0 * (max(pose_times, default=0) - t0), 2.0)
    for v, d in g.nodes(data=True):
        if d["kind"] == "pose":
            pos[v] = (2.0 * (d["time"] - t0), 1.0)
        elif d["kind"] == "landmark":
            t = (lms.index(v) + 0.5) / len(lms)
            pos[v] = (span * t, -1.0 - (0.9 * np.sin(np.pi * t) if len(lms) > 2 else 0.0))
    for v, d in g.nodes(data=True):
        if d["kind"] == "factor":
            xs = [pos[u] for u in g.neighbors(v)]
            x, y = (sum(p[0] for p in xs) / len(xs), sum(p[1] for p in xs) / len(xs))
            pos[v] = (x, y + (0.45 if len(xs) == 1 else 0.0))
    small = g.number_of_nodes() > 60
    size = 90 if small else 420
    kinds = {k: [v for v, d in g.nodes(data=True) if d["kind"] == k] for k in ("pose", "landmark")}
    factors = [v for v, d in g.nodes(data=True) if d["kind"] == "factor"]
    nx.draw_networkx_edges(g, pos, ax=ax, width=0.5 if small else 1.0, edge_color="0.4")
    common = dict(ax=ax, pos=pos, edgecolors="black", node_color="white")
    nx.draw_networkx_nodes(g, nodelist=kinds["pose"], node_shape="o", node_size=size, **common)
    nx.draw_networkx_nodes(g, nodelist=kinds["landmark"], node_shape="s", node_size=size, **common)
    nx.draw_networkx_nodes(
        g, pos, ax=ax, nodelist=factors, node_shape="s", node_size=size / 8, node_color="black"
    )
    if not small:
        names = {v: _label(v) for v in kinds["pose"] + kinds["landmark"]}
        nx.draw_networkx_labels(g, pos, ax=ax, labels=names, font_size=8)
    ax.set_title(title or f"GTSAM's factor graph: {len(factors)} factors", fontsize="small")
    ax.axis("off")
    ax.margins(0.1)
    return ax
