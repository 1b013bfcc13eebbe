"""Teaching section 2.2 from the running code: the stage-by-stage stepper (the explorer's
engine), the spatial figures drawn from its states, the three-step DBN figures and GTSAM's
Bayes tree by ordering."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402
from scipy import stats  # noqa: E402

from dbnslam import datasets, ekf, graph, models, plotting, propagation, scenes, spatial  # noqa: E402
from dbnslam.errors import EKFOptionError, GraphError, InvalidArgument  # noqa: E402
from dbnslam.graph.elimination import elimination_table  # noqa: E402


@pytest.mark.parametrize(
    ("world", "options"),
    [
        (datasets.simulate("loop", seed=3), {}),
        (datasets.simulate("loop", seed=3, known_association=False), {}),
        (datasets.simulate("loop", seed=5), {"update": "invariant", "batch": False}),
        (datasets.simulate("loop", seed=6, sensor="range"), {}),
    ],
    ids=["known", "jcbb", "invariant", "range-only"],
)
@pytest.mark.slow
def test_the_stepper_after_k_steps_is_the_run_of_the_first_k(world, options):
    data, options = world.prefix(60), ekf.EKFOptions(**options)
    full = ekf.run(data, options, joint_every=1)
    stepper = ekf.Stepper(data, options)
    for k in (0, 1, 2, 7, 33, 60):
        joint = stepper.run_to(k)
        ref = full.joints[k]
        assert list(joint.landmark_ids) == list(ref.landmark_ids)
        assert np.abs(joint.mean - ref.mean).max() <= 1e-12
        assert np.abs(joint.cov - ref.cov).max() <= 1e-12
        prefix = ekf.run(data.prefix(k), options).final  # and the run of the prefix itself
        assert np.abs(joint.cov - prefix.cov).max() <= 1e-12


def test_the_stepper_walks_the_stages_of_the_dbn():
    # the EKF's stages, one at a time, are the DBN's stage graphs of the same world, in order
    for data in (
        datasets.load("dissertation"),
        datasets.simulate("dissertation", duration=10, landmarks=6),
    ):
        walked = [(v.stage, v.step) for v in ekf.Stepper(data)]
        assert walked == [(s.stage, s.step) for s in graph.ekf_stage_graphs(data)]


def test_stage_views_hold_what_each_stage_computed():
    data = datasets.load("dissertation")
    views = list(ekf.Stepper(data))
    by_stage = {v.stage: v for v in reversed(views)}  # the first of each
    assert isinstance(by_stage["prediction"].outcome, ekf.Prediction)
    (update,) = by_stage["update"].outcome
    assert update.H is not None and update.S.shape == (4, 4)
    assert all(r.decision is ekf.Decision.KNOWN for r in by_stage["data association"].outcome)
    # the update's view is the state the update left, not a later one
    assert by_stage["update"].joint.cov[0, 0] < by_stage["prediction"].joint.cov[0, 0]


def test_stepper_errors_are_named():
    data = datasets.load("dissertation")
    with pytest.raises(EKFOptionError, match="ekf.Stepper: options must be an ekf.EKFOptions"):
        ekf.Stepper(data, {"propagation": "unscented"})
    with pytest.raises(EKFOptionError, match="ekf.Stepper: linearization 'truth' .* needs ground"):
        ekf.Stepper(datasets.load("victoria-park").prefix(5), ekf.VARIANTS["ideal-ekf"])
    stepper = ekf.Stepper(data)
    stepper.run_to(2)
    with pytest.raises(EKFOptionError, match=r"step 2 is done already"):
        stepper.run_to(1)
    with pytest.raises(EKFOptionError, match=r"k must be a step in 0\.\.2, got 3"):
        stepper.run_to(3)
    assert stepper.advance() is None


def test_tail_to_tail_covariance_is_the_monte_carlo_one():
    # eqs. 2.8-2.10: J Sigma J^T with the cross-covariance of robot and object, against the
    # sample covariance of the exact relationship for a small (near-linear) uncertainty
    rng = np.random.default_rng(0)
    mean = np.array([1.0, -0.5, 0.7, 4.0, 2.0])
    A = rng.normal(size=(5, 5)) * 0.005  # heading std ~0.01 rad: second-order bias ~2e-4 m
    cov = A @ A.T + np.diag([1e-4, 1e-4, 1e-4, 4e-4, 4e-4])
    seen_first_order = propagation.propagate_first_order("relative_point", mean, cov)
    rel, rel_cov = seen_first_order.mean, seen_first_order.cov
    samples = rng.multivariate_normal(mean, cov, size=400_000)
    seen = spatial.relative_point(samples[:, :3], samples[:, 3:])
    assert np.allclose(rel, seen.mean(axis=0), atol=5e-4)
    mc = np.cov(seen.T)
    se = np.sqrt((mc**2 + np.outer(np.diag(mc), np.diag(mc))) / len(seen))  # of each entry
    assert np.all(np.abs(mc - rel_cov) < 5 * se)  # second-order terms ~r^2 sigma^4 ~ 1e-7
    # ignoring the cross-covariance gives another (wrong) answer
    blocks = np.zeros_like(cov)
    blocks[:3, :3], blocks[3:, 3:] = cov[:3, :3], cov[3:, 3:]
    alone = propagation.propagate_first_order("relative_point", mean, blocks).cov
    assert np.abs(alone - mc).max() > 10 * se.max()


def _on_ellipse(patch: Ellipse, mean, cov) -> np.ndarray:
    """Squared Mahalanobis distance of points on the drawn boundary (the patch's transform of
    the unit circle)."""
    t = np.linspace(0, 2 * np.pi, 40)
    pts = patch.get_patch_transform().transform(np.column_stack([np.cos(t), np.sin(t)]))
    d = pts - mean
    return np.einsum("ki,ij,kj->k", d, np.linalg.inv(cov), d)


def test_the_update_scene_draws_the_covariance_the_update_computed():
    data = datasets.load("dissertation")
    figs = scenes.spatial_figures(data)
    assert sorted(figs, key=lambda n: int(n.split(".")[1])) == ["2.4", "2.6", "2.8", "2.10", "2.12"]
    after = ekf.run(data.prefix(1)).final  # the first update is at step 1
    level = stats.chi2.ppf(0.95, 2)
    drawn = [p for p in figs["2.12"].axes[0].patches if isinstance(p, Ellipse)]
    wanted = [(after.mean[:2], after.cov[:2, :2])]
    wanted += [(after.mean[i : i + 2], after.cov[i : i + 2, i : i + 2]) for i in (3, 5)]
    for mean, cov in wanted:
        assert any(np.allclose(_on_ellipse(p, mean, cov), level, rtol=1e-6) for p in drawn)
    for fig in figs.values():
        assert fig._suptitle.get_text().startswith("Figure 2.")
    plt.close("all")


def test_stage_figures_show_directed_moral_and_eliminated_panels():
    figs = plotting.dbn_figures(datasets.load("dissertation"))
    for number, panels in (("2.7", 3), ("2.9", 3), ("2.11", 2), ("2.13", 3)):
        titles = [ax.get_title() for ax in figs[number].axes]
        assert len(titles) == panels, number
        assert titles[0].startswith("1.") and "directed" in titles[0]
        assert titles[1].startswith("2. moralized")
    assert "eliminates nothing" in figs["2.11"].axes[1].get_title()
    assert "eliminated" in figs["2.9"].axes[2].get_title()
    plt.close("all")


@pytest.mark.parametrize("name", ["dissertation", "loop"])
def test_bayes_tree_by_ordering(name):
    data = datasets.load(name)
    table = elimination_table(data).set_index("ordering")
    variables = {f"x{k}" for k in range(data.num_poses)}
    variables |= {f"m{j}" for j in np.unique(data.measurement_landmark)}
    for ordering, row in (("filter", table.iloc[0]), ("colamd", table.loc["COLAMD"])):
        tree = graph.bayes_tree(data, ordering)
        frontals = [v for _, d in tree.nodes(data=True) for v in d["frontals"]]
        assert sorted(frontals) == sorted(variables)  # each variable eliminated once
        assert tree.number_of_nodes() == row["cliques"]
        assert tree.graph["largest"] == row["largest_clique"]
        roots = [v for v in tree if tree.in_degree(v) == 0]
        assert len(roots) == 1
        for parent, child in tree.edges():  # a child's separator lies in its parent clique
            d = tree.nodes[parent]
            assert set(tree.nodes[child]["separator"]) <= set(d["frontals"]) | set(d["separator"])
    filt = graph.bayes_tree(data, "filter")
    (root,) = [v for v in filt if filt.in_degree(v) == 0]
    landmarks = {v for v in variables if v.startswith("m")}
    assert landmarks <= set(filt.nodes[root]["frontals"])  # the EKF's dense clique
    with pytest.raises(GraphError, match="unknown ordering 'amd'"):
        graph.bayes_tree(data, "amd")


@pytest.mark.parametrize("ordering", ["filter", "colamd"])
@pytest.mark.parametrize("most, levels", [(300, 24), (12, 3), (10**6, 10**6)])
def test_the_drawn_top_of_a_bayes_tree_is_the_whole_trees_top(ordering, most, levels):
    # built without labelling the rest, against the whole tree cut by top_of_tree
    from dbnslam.plotting import top_of_tree

    data = datasets.load("city-trees-1k")
    whole = graph.bayes_tree(data, ordering)
    expected, hidden = top_of_tree(whole, most, levels)
    top = graph.bayes_tree_top(data, ordering, most=most, levels=levels)
    assert dict(top.nodes(data=True)) == dict(expected.nodes(data=True))
    assert set(top.edges()) == set(expected.edges())
    for v in top:  # children in the whole tree's order (the layout reads it)
        assert list(top.successors(v)) == [c for c in whole.successors(v) if c in top]
    assert top.graph["hidden"] == hidden  # GTSAM's treeSize against networkx's descendants
    assert top.graph["cliques"] == whole.number_of_nodes()
    assert top.graph["largest"] == whole.graph["largest"]
    assert (top.number_of_nodes() < whole.number_of_nodes()) == bool(hidden)


def test_range_only_scenes_draw_the_beacons_once_placed():
    data = datasets.simulate("loop", seed=6, sensor="range").prefix(40)
    assert models.sensor_model(data.sensor).kind == "range"
    figs = scenes.spatial_figures(data)
    assert set(figs) == {"2.4", "2.6", "2.8", "2.10", "2.12"}
    plt.close("all")


@pytest.mark.slow
def test_the_explorer_driven_headless_shows_the_run_of_each_prefix(tmp_path):
    from dbnslam import explorer as ex

    data = datasets.simulate("dissertation", duration=8, landmarks=5)
    explorer = ex.StageExplorer(data)
    box = explorer.widget()  # ipywidgets without a front end
    slider, forward = box.controls["slider"], box.controls["next"]
    last_of_step = {}
    for i in range(explorer.num_stages):
        slider.value = i  # what moving the slider does
        assert explorer.index == i
        last_of_step[explorer.view.step] = i
    for k, i in sorted(last_of_step.items(), reverse=True):  # going back too
        slider.value = i
        ref = ekf.run(data.prefix(k)).final
        assert np.abs(explorer.view.joint.mean - ref.mean).max() <= 1e-12
        assert np.abs(explorer.view.joint.cov - ref.cov).max() <= 1e-12
    slider.value = 0
    forward.click()
    assert explorer.index == 1
    (shown,) = box.children[1].outputs  # the Output widget holds the one current figure
    assert shown["output_type"] == "display_data"
    box.controls["world"].value = "dissertation"  # another world resets the stages
    assert explorer.data.name == "dissertation" and slider.max == explorer.num_stages - 1
    with pytest.raises(InvalidArgument, match="unknown world 'moon'"):
        ex.StageExplorer("moon")
    n = explorer.num_stages
    with pytest.raises(InvalidArgument, match=rf"index must be in 0\.\.{n - 1}, got {n}"):
        explorer.go_to(n)
    plt.close("all")


@pytest.mark.slow
def test_the_explorer_writes_every_stage_without_a_notebook(tmp_path, capsys):
    from dbnslam import explorer as ex

    out = tmp_path / "stages"
    assert ex.main(["--world", "dissertation", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.glob("stage_*.png"))
    assert names == [f"stage_{i:02d}.png" for i in range(1, 8)]  # 2 steps: 1 + 3 + 3 stages
    assert "update 2" in capsys.readouterr().out


def test_the_explorer_takes_the_short_world_names_its_help_shows(capsys):
    from dbnslam import explorer as ex

    assert ex.StageExplorer("loop").data.num_steps == 30  # as the README writes it
    assert ex.StageExplorer("loop (first 30 steps)").world == "loop"  # the earlier label
    with pytest.raises(SystemExit):
        ex.main(["--help"])
    text = capsys.readouterr().out
    assert "{dissertation,dissertation-8,loop}" in text and "--out OUT" in text
    assert "``" not in text and ":class:" not in text and ":meth:" not in text


def test_the_explorer_exports_a_range_of_stages(tmp_path, capsys):
    from dbnslam import explorer as ex

    assert ex.stage_selection(95, "90-95", 2) == [89, 91, 93]
    assert ex.stage_selection(7, None, 3) == [0, 3, 6]
    for stages, every, message in (("90-99", 1, "stages 1..95"), ("x", 1, "expected A-B"),
                                   (None, 0, "--every must be")):  # fmt: skip
        with pytest.raises(InvalidArgument, match=message):
            ex.stage_selection(95, stages, every)
    out = tmp_path / "some"
    assert (
        ex.main(["--world", "dissertation", "--stages", "2-5", "--every", "2", "--out", str(out)])
        == 0
    )
    assert sorted(p.name for p in out.glob("stage_*.png")) == ["stage_02.png", "stage_04.png"]


def test_the_explorers_panels_summarize_past_a_readable_size():
    # the loop's last stage: 15 landmarks and 31 poses; the panels draw a readable part and
    # say what they left out
    from dbnslam import explorer as ex

    explorer = ex.StageExplorer("loop")
    stage = explorer._stages[explorer.num_stages - 1]
    shown, note = ex.readable_dbn(stage.result, stage.directed)
    kinds = [d["kind"] for _, d in shown.nodes(data=True)]
    assert kinds.count("landmark") == ex.READABLE_LANDMARKS and "more landmarks" in note
    full = graph.factor_graph(explorer.data.prefix(30))
    window, note = ex.readable_factor_graph(full)
    poses = [v for v, d in window.nodes(data=True) if d["kind"] == "pose"]
    assert "x30" in poses and f"the last {ex.READABLE_POSES} of 31 poses" in note
    assert all(v in window for f in window if window.nodes[f]["kind"] == "factor" for v in full[f])
    small = graph.factor_graph(datasets.load("dissertation"))
    assert ex.readable_factor_graph(small) == (small, "")
