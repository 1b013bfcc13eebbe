"""``ISAM2Params(filter_every=N)``: iSAM2's per-step filtering estimate and marginal at every
N-th step and the last only, the same numbers there as an every-step run (issue 25)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbnslam import cli, compare, datasets, graph
from dbnslam.errors import InvalidArgument


def _covered(K: int, every: int) -> np.ndarray:
    steps = np.arange(K + 1)
    return (steps % every == 0) | (steps == K)


@pytest.mark.parametrize(
    "data",
    [
        datasets.load("city-trees-1k").prefix(300),
        datasets.simulate("loop", sensor="range", max_range=20.0, seed=3),
    ],
    ids=["city-trees", "range-only"],
)
def test_the_steps_covered_are_the_every_step_runs_bit_for_bit(data):
    every_step = graph.smooth(data, "isam2", pose_marginals=False)
    sparse = graph.smooth(data, "isam2", params=graph.ISAM2Params(filter_every=7))
    K = data.num_steps
    covered = _covered(K, 7)
    assert covered.sum() == K // 7 + (1 if K % 7 else 0) + 1
    np.testing.assert_array_equal(sparse.filter_mean[covered], every_step.filter_mean[covered])
    np.testing.assert_array_equal(sparse.filter_cov[covered], every_step.filter_cov[covered])
    assert np.isnan(sparse.filter_mean[~covered]).all()
    assert np.isnan(sparse.filter_cov[~covered]).all()
    # the rest of the run is iSAM2's own, untouched by what was read
    np.testing.assert_array_equal(sparse.landmark_mean, every_step.landmark_mean)
    np.testing.assert_array_equal(sparse.final.cov, every_step.final.cov)
    est = sparse.estimate()
    np.testing.assert_array_equal(est.pose_ids, data.pose_ids[covered])
    assert set(est.joints) == {int(covered.sum()) - 1}  # the final joint, on its row


@pytest.mark.parametrize("bad", [0, -3, 2.5, math.nan, math.inf, True, "5"])
def test_a_filter_every_that_is_not_a_positive_integer_is_refused(bad):
    with pytest.raises(InvalidArgument, match="filter_every must be a positive integer"):
        graph.ISAM2Params(filter_every=bad)


def test_filter_every_is_isam2s_only():
    with pytest.raises(InvalidArgument, match="filter_every apply to iSAM2"):
        graph.FixedLagParams(filter_every=2)


def test_the_comparison_covers_those_steps_and_says_so(tmp_path):
    data = datasets.simulate("loop", seed=4)
    cmp = compare.compare(
        data,
        estimators=("ekf", "isam2"),
        options={"isam2": graph.ISAM2Params(filter_every=10)},
    )
    covered = _covered(data.num_steps, 10)
    rows = cmp.per_step[cmp.per_step["estimator"] == "isam2"]
    assert len(rows) == covered.sum()
    np.testing.assert_array_equal(np.sort(rows["step"].to_numpy()), np.flatnonzero(covered))
    assert cmp.summary.loc["isam2", "poses"] == covered.sum()
    assert cmp.summary.loc["ekf", "poses"] == data.num_poses
    note = f"per-step rows cover {covered.sum()} of {data.num_poses} poses"
    assert note in cmp.notes["isam2"]
    assert "ekf" not in cmp.notes
    folder = compare.write_report(cmp, tmp_path / "report", progress=False)
    assert note in (folder / "report.md").read_text()


def test_the_command_line_takes_it_as_an_option(tmp_path, capsys):
    out = tmp_path / "rep"
    code = cli.main(
        [
            "compare",
            "--dataset",
            "loop",
            "--estimators",
            "ekf",
            "isam2",
            "--option",
            "isam2.filter_every=25",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    data = datasets.simulate("loop")
    assert (
        f"cover {_covered(data.num_steps, 25).sum()} of {data.num_poses}"
        in (out / "report.md").read_text()
    )
