"""The DBN's structure: the graph of fig. 2.5, the EKF stages as graph operations, and the
cross-checks that tie the pictures to the numbers of both estimators."""

from __future__ import annotations

import gtsam
import matplotlib
import networkx as nx
import numpy as np
import pytest
from scipy import sparse

matplotlib.use("Agg")

from dbnslam import cli, datasets, ekf, graph, joint, plotting  # noqa: E402
from dbnslam.errors import GraphError  # noqa: E402
from dbnslam.graph.dbn import dbn, ekf_stage_graphs, eliminate, hidden_moral_graph  # noqa: E402
from dbnslam.graph.elimination import elimination_table  # noqa: E402


def _edges(g) -> set:
    return {tuple(sorted(e)) for e in g.edges()}


def test_dbn_of_the_duration_three_example():
    g = dbn(datasets.load("dissertation"))
    assert sorted(g) == sorted(
        ["x0", "x1", "x2", "u1", "u2", "m1", "m2", "z0^1", "z0^2", "z1^1", "z1^2", "z2^1", "z2^2"]
    )
    assert g.number_of_edges() == 2 * 2 + 3 * 2 * 2  # x-x and u-x, then x->z and m->z
    assert g.nodes["u1"]["observed"] and not g.nodes["m2"]["observed"]
    assert g.has_edge("x0", "x1") and g.has_edge("u2", "x2") and g.has_edge("m1", "z2^1")
    assert g.edges["m1", "z2^1"]["decided_by"] == "id"


def test_dbn_edges_from_an_association_log_and_a_clear_error_without():
    data = datasets.simulate("loop", known_association=False, measurement_sigma=(0.05, 0.05))
    with pytest.raises(GraphError, match="no landmark ids"):
        dbn(data)
    log = ekf.run(data, ekf.EKFOptions(gate=0.999)).association
    g = dbn(data, steps=10, association=log)
    decided = {d["decided_by"] for a, b, d in g.edges(data=True) if a.startswith("m")}
    assert decided == {"association"}


def test_stages_of_the_dissertation_by_hand():
    stages = ekf_stage_graphs(datasets.load("dissertation"))
    names = [(s.stage, s.step, s.figure) for s in stages[:4]]
    assert names == [
        ("initialization", 0, "2.7"),
        ("prediction", 1, "2.9"),
        ("data association", 1, "2.11"),
        ("update", 1, "2.13"),
    ]
    init, pred, assoc, upd = stages[:4]
    # fig. 2.7: robot and each object directly dependent, no edge between the objects
    assert _edges(init.result) == {("m1", "x0"), ("m2", "x0")}
    # fig. 2.9: eliminating x0 connects its neighbours x1, m1, m2: all three are fill-in
    assert _edges(pred.result) == {("m1", "m2"), ("m1", "x1"), ("m2", "x1")}
    assert {tuple(sorted(e)) for e in pred.fill_in} == _edges(pred.result)
    # fig. 2.11: the new measurements hang from x1 and from their landmarks
    assert {("m1", "z1^1"), ("x1", "z1^1")} <= _edges(assoc.result)
    # fig. 2.13: after the update the robot and both objects are fully connected
    assert _edges(upd.result) == {("m1", "m2"), ("m1", "x1"), ("m2", "x1")}


def test_elimination_of_observed_nodes_adds_no_fill_in():
    g = nx.Graph([("a", "z"), ("b", "z")])
    g.nodes["z"]["observed"] = True
    out, fill = eliminate(g, ["z"])
    assert fill == [] and set(out) == {"a", "b"}
    g.nodes["z"]["observed"] = False
    out, fill = eliminate(g, ["z"])
    assert fill == [("a", "b")]


# ---------------------------------------------------------------- cross-checks, numbers


def _gtsam_information_pattern(data) -> tuple[np.ndarray, list[str]]:
    """Block pattern of GTSAM's linearized information A^T A, variables in Values order."""
    g, values = graph.build(data)
    lin = g.linearize(values)
    keys = sorted(values.keys())  # sparseJacobian_ orders the columns by key
    triplets = lin.sparseJacobian_()  # 1-based (row, column, value); the last column is b
    rows, cols, vals = triplets[0].astype(int) - 1, triplets[1].astype(int) - 1, triplets[2]
    dims = [3 if gtsam.Symbol(k).chr() == ord("x") else 2 for k in keys]
    n = sum(dims)
    keep = cols < n
    A = sparse.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(rows.max() + 1, n))
    info = (A.T @ A).tocoo()
    block = np.repeat(np.arange(len(keys)), dims)
    pattern = np.zeros((len(keys), len(keys)), dtype=bool)
    nz = np.abs(info.data) > 0
    pattern[block[info.row[nz]], block[info.col[nz]]] = True
    return pattern, _names_of(keys)


@pytest.mark.parametrize("name", ["dissertation", "loop", "victoria-park"])
@pytest.mark.slow
def test_gtsam_information_pattern_is_the_moral_graph_on_hidden_nodes(name):
    data = datasets.load(name)
    pattern, names = _gtsam_information_pattern(data)
    moral = hidden_moral_graph(dbn(data))
    index = {v: i for i, v in enumerate(names)}
    expected = np.eye(len(names), dtype=bool)
    for a, b in moral.edges():
        expected[index[a], index[b]] = expected[index[b], index[a]] = True
    assert set(moral) == set(names)
    assert np.array_equal(pattern, expected)


def _past_eliminated_edges(data) -> set:
    """Edges among (x_K, landmarks) after eliminating x_0 .. x_{K-1}, from GTSAM's symbolic
    partial elimination (the filter's marginalization of the past): two remaining variables
    are linked when a factor joins them or both are parents of one eliminated conditional."""
    g, values = graph.build(data)
    sfg = gtsam.SymbolicFactorGraph()
    for i in range(g.size()):
        sfg.push_factor(*g.at(i).keys())
    past = gtsam.Ordering()
    for k in range(data.num_steps):
        past.push_back(graph.X(k))
    bayes_net, _ = sfg.eliminatePartialSequential(past)
    eliminated = {graph.X(k) for k in range(data.num_steps)}
    groups = [list(g.at(i).keys()) for i in range(g.size())]
    for i in range(bayes_net.size()):
        c = bayes_net.at(i)
        groups.append(list(c.keys())[c.nrFrontals() :])
    unique = {frozenset(k for k in keys if k not in eliminated) for keys in groups}
    unique = [u for u in unique if not any(u < v for v in unique)]  # maximal sets suffice
    edges = set()
    for keys in unique:
        ks = sorted(_names_of(list(keys)))
        edges |= {(a, b) for i, a in enumerate(ks) for b in ks[i + 1 :]}
    return edges


def _names_of(keys) -> list[str]:
    return [
        f"x{gtsam.Symbol(k).index()}"
        if gtsam.Symbol(k).chr() == ord("x")
        else f"m{gtsam.Symbol(k).index()}"
        for k in keys
    ]


def test_ekf_covariance_is_fully_correlated_after_the_first_update():
    data = datasets.load("dissertation")
    P = ekf.run(data.prefix(1)).final.cov
    blocks = [slice(0, 3), slice(3, 5), slice(5, 7)]
    for a in blocks:
        for b in blocks:
            assert np.all(np.abs(P[a, b]) > 0), (a, b)


@pytest.mark.parametrize("name", ["dissertation", "loop", "victoria-park"])
@pytest.mark.slow
def test_ekf_information_pattern_is_inside_the_graph_with_the_past_eliminated(name):
    data = datasets.load(name)
    result = ekf.run(data)
    info = np.linalg.inv(result.final.cov)
    d = np.sqrt(np.abs(np.diag(info)))
    normalized = np.abs(info) / np.outer(d, d)
    labels = [f"x{data.num_steps}"] + [f"m{j}" for j in result.landmark_ids]
    rows = np.repeat(np.arange(len(labels)), [3] + [2] * len(result.landmark_ids))
    allowed = _past_eliminated_edges(data)
    if name != "victoria-park":  # the networkx elimination agrees with GTSAM's
        moral = hidden_moral_graph(dbn(data))
        mine, _ = eliminate(moral, [f"x{k}" for k in range(data.num_steps)])
        assert _edges(mine) == allowed
    for i, j in zip(*np.nonzero(normalized > 1e-9), strict=True):
        a, b = labels[rows[i]], labels[rows[j]]
        assert a == b or tuple(sorted((a, b))) in allowed, (a, b, normalized[i, j])


@pytest.mark.parametrize("name", ["loop", "victoria-park"])
@pytest.mark.slow
def test_fill_in_by_ordering(name):
    data = datasets.load(name)
    table = elimination_table(data).set_index("ordering")
    chrono = table.iloc[0]
    # the filter's order ends with the last pose and every landmark in one clique
    assert chrono["largest_clique"] >= data.num_landmarks + 1
    assert table.loc["COLAMD", "nnz_R"] < chrono["nnz_R"] <= chrono["dense_R"]
    assert table.loc["COLAMD", "largest_clique"] < chrono["largest_clique"]
    assert "METIS" in table.index


def test_information_sparsity_of_the_two_estimators():
    assert joint.information_sparsity(np.array([[4.0, 0.0], [0.0, 1.0]])) == 0.5
    data = datasets.load("loop")
    pattern, _ = _gtsam_information_pattern(data)
    assert 1 - pattern.mean() > 0.9  # the smoother's information is exactly sparse
    info = np.linalg.inv(ekf.run(data).final.cov)
    assert 0.0 < joint.information_sparsity(info, 1e-2) < 1.0


@pytest.mark.slow
def test_cli_regenerates_the_duration_three_figures(tmp_path, capsys):
    out = tmp_path / "figures"
    assert cli.main(["dbn", "--steps", "3", "--landmarks", "2", "--out", str(out)]) == 0
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == sorted(f"figure_2_{n}.png" for n in range(4, 14))  # all ten of sec. 2.2
    readme = (out / "README.md").read_text()
    assert "(figure 2.13)" in readme and "fully correlated" in readme
    assert "(figure 2.4)" in readme and "tail-to-tail" in readme


@pytest.mark.slow
def test_cli_draws_every_stage_figure_for_a_longer_world_or_says_why_not(tmp_path, capsys):
    # a world whose first step sees nothing: each figure is the first occurrence of its stage
    out = tmp_path / "ten"
    assert cli.main(["dbn", "--steps", "10", "--landmarks", "6", "--out", str(out)]) == 0
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == sorted(f"figure_2_{n}.png" for n in range(4, 14))
    figs = plotting.dbn_figures(datasets.simulate("dissertation", duration=10, landmarks=6))
    for number, fig in figs.items():  # each titled with its own number
        assert fig._suptitle.get_text().startswith(f"Figure {number} (regenerated)")
        matplotlib.pyplot.close(fig)
    # one pose: no prediction, association or update can exist; said, and nothing written
    assert (
        cli.main(["dbn", "--steps", "1", "--landmarks", "2", "--out", str(tmp_path / "one")]) == 1
    )
    err = capsys.readouterr().err
    assert "figure 2.9 (no prediction stage)" in err and not (tmp_path / "one").exists()
    assert "figure 2.8 (no prediction stage)" in err and "figure 2.12 (no update stage)" in err


def test_the_update_stage_shows_the_sightings_arrows_before_moralizing():
    # fig. 2.13's first panel is the update's own directed model, x_k -> z <- m, not a copy
    # of the moral graph: its panels differ
    stages = ekf_stage_graphs(datasets.load("dissertation"))
    update = next(s for s in stages if s.stage == "update")
    arrows = {(a, b) for a, b, d in update.directed.edges(data=True) if not d.get("prior")}
    assert arrows == {("x1", "z1^1"), ("x1", "z1^2"), ("m1", "z1^1"), ("m2", "z1^2")}
    association = next(s for s in stages if s.stage == "data association")
    assert sorted(update.moral.edges()) == sorted(association.result.edges())  # nothing new
    assert not any(v.startswith("z") for v in update.result)  # conditioned on the sightings
