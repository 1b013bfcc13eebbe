"""The per-step reference checked in every comparison (issue: iSAM2's marginal was rotated
with the estimate's heading), and iSAM2's ``converge`` on an exact anchor."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import dbnslam as ds
from dbnslam import compare, graph
from dbnslam.compare.reference_gap import COV_RATIO_TOLERANCE, KL_TOLERANCE
from dbnslam.errors import GraphError, GraphOptionError, ReferenceWarning
from dbnslam.graph import solvers
from dbnslam.graph.build import has_constraints

#: The esde preset at 10 deg/step of heading noise (docs/reference_at_10deg.py)
WORLD = {
    "sensor": "range-bearing",
    "measurement_sigma": (math.radians(5.0), 0.05),
    "odometry_sigma": (0.025, 0.01, math.radians(10.0)),
}


def _preset(run: int):
    return ds.datasets.simulate("esde", seed=compare.run_seeds(2026, 50)[run], **WORLD)


@pytest.mark.slow
def test_a_correct_isam2_passes_and_one_rotated_with_the_estimates_heading_is_replaced(
    monkeypatch,
):
    data = _preset(24)  # the worst run of the 50 (per-run ANEES 10.2 for the exact filter)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ReferenceWarning)
        cmp = compare.compare(data, ("ekf", "isam2"), progress=False)
    row = cmp.summary.loc["isam2"]
    lo, hi = COV_RATIO_TOLERANCE
    assert lo <= row["reference_cov_ratio_min"] <= row["reference_cov_ratio_max"] <= hi
    assert row["reference_kl_max"] <= KL_TOLERANCE
    assert cmp.references["filtering"] == "isam2" and "prefix-batch" not in cmp.estimates
    # the old conversion, planted: the marginal rotated with the estimate's heading
    monkeypatch.setattr(
        solvers._OnISAM2, "marginals", lambda self: (self.isam2, self.isam2.calculateEstimate())
    )
    with pytest.warns(ReferenceWarning, match="per-step covariance differs from the exact"):
        wrong = compare.compare(data, ("ekf", "isam2"), progress=False)
    assert wrong.summary.loc["isam2", "reference_cov_ratio_min"] < lo
    # the reference rule: the filters are judged against prefix batch, and the notes say so
    assert wrong.references["filtering"] == "prefix-batch"
    assert wrong.summary.loc["ekf", "per_step_reference"] == "prefix-batch"
    assert "instead of iSAM2" in wrong.notes["prefix-batch"]
    exact = graph.smooth(data, "prefix-batch", progress=False, pose_marginals=False)
    est = wrong.estimates["prefix-batch"]
    steps = ds.estimates.align(est, data)
    # the same optima, reached from two starts, to LM's stopping tolerance (step 0: anchored)
    for P, P_exact in zip(est.pose_cov[1:], exact.filter_cov[steps][1:], strict=True):
        w = np.linalg.eigvals(np.linalg.solve(P_exact, P)).real
        np.testing.assert_allclose(w, 1.0, atol=1e-3)


def test_converge_runs_on_an_exact_anchor():
    # run 33 of the preset: with iSAM2's default Cholesky, the marginal at step 28 after the
    # extra updates was "under-determined near X(0)", the anchor's constrained prior
    data = _preset(33)
    assert np.all(data.prior_cov == 0)
    assert has_constraints(data)
    result = graph.smooth(
        data.prefix(60), "isam2", params=graph.ISAM2Params(converge=True), progress=False
    )
    assert result.gtsam["isam2"].params().getFactorization() == "QR"
    assert np.all(np.isfinite(result.filter_cov[1:]))


def test_converge_on_that_anchor_fails_under_cholesky_alone():
    # why "auto" falls back: the same run with Cholesky only is declared indeterminate
    data = _preset(33).prefix(60)
    params = graph.ISAM2Params(converge=True, factorization="cholesky")
    with pytest.raises(GraphError, match=r"X\(0\)"):
        graph.smooth(data, "isam2", params=params, progress=False)


def test_an_exact_anchor_that_cholesky_handles_keeps_cholesky():
    # QR on every clique costs 1.4-2x an update; Cholesky is GTSAM's default and handles the
    # anchor's clique by QR itself (EliminatePreferCholesky)
    data = ds.datasets.load("victoria-park").prefix(300)
    assert has_constraints(data)
    result = graph.smooth(data, "isam2", pose_marginals=False, progress=False)
    assert result.gtsam["isam2"].params().getFactorization() == "CHOLESKY"
    qr = graph.smooth(data, "isam2", params=graph.ISAM2Params(factorization="qr"), progress=False)
    assert qr.gtsam["isam2"].params().getFactorization() == "QR"
    # the two factorizations reach the same estimates to iSAM2's path sensitivity (rounding
    # flips which deltas pass the wildfire threshold, 1e-3 in the tangent space)
    np.testing.assert_allclose(result.filter_mean, qr.filter_mean, rtol=0, atol=1e-5)
    np.testing.assert_allclose(result.filter_cov, qr.filter_cov, rtol=1e-5, atol=1e-9)


def test_factorization_is_checked():
    with pytest.raises(GraphOptionError, match="factorization must be one of auto, cholesky"):
        graph.ISAM2Params(factorization="lu")


def test_the_exact_reference_is_the_same_solved_half_beside():
    # the fallback's prefix solves in two runs of about equal cost, the earlier one in a
    # worker with jobs=2: the same numbers bit for bit as both here, and each step the batch
    # optimum of its prefix (an independent solve)
    from dbnslam.compare.reference_gap import _halves, exact_reference

    data = ds.datasets.simulate("loop", seed=4, steps=60)
    start = ds.ekf.run(data, progress=False).estimate()
    isam2 = graph.smooth(data, "isam2", progress=False).estimate()
    one = exact_reference(data, isam2, None, start, "its test", jobs=1)
    two = exact_reference(data, isam2, None, start, "its test", jobs=2)
    for a, b in ((one.pose_mean, two.pose_mean), (one.pose_cov, two.pose_cov)):
        assert np.array_equal(a, b)
    assert one.metadata == two.metadata and one.num_poses == 61
    earlier, later = _halves(list(range(61)))
    # the cut: the first step whose prefixes' lengths 1 + 2 + ... + (k + 1) reach half of
    # 1 + ... + 61 = 1891, (k + 1)(k + 2) >= 1891: k = 42
    assert earlier == list(range(42)) and later == list(range(42, 61))
    for k in (earlier[-1], later[0]):
        alone = graph.smooth(data.prefix(k), "batch", progress=False)
        np.testing.assert_allclose(one.pose_mean[k], alone.pose_mean[k], atol=1e-6)
        np.testing.assert_allclose(one.pose_cov[k], alone.pose_cov[k], rtol=1e-5, atol=1e-10)
