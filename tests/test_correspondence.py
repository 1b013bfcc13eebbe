"""Landmarks are matched through the measurements they absorbed, never by raw id: an outside
filter with its own ids (1000, 1001, ...) or with ids that coincide with the dataset's but name
other landmarks gets the same joint columns and map credibility as hand matching gives."""

from __future__ import annotations

import numpy as np
import pytest
from nn_ekf import nn_estimate, nn_from_1000, nn_permuted  # the outside NN filter (tests/)

from dbnslam import compare, datasets, ekf
from dbnslam.compare.montecarlo import run_seeds
from dbnslam.errors import EstimateError


def hand_match(ids, log, labels) -> dict[int, int]:
    """``{estimated id: label}`` by the majority of the labelled measurements each absorbed."""
    out = {}
    for j in np.asarray(ids).tolist():
        values = labels[(log == j) & (labels >= 0)]
        if values.size:
            u, c = np.unique(values, return_counts=True)
            out[j] = int(u[np.argmax(c)])
    return out


def hand_kl(m0, S0, m1, S1) -> float:
    """KL(N0 || N1), heading (index 2) wrapped, by the textbook formula with dense inverses."""
    d = m1 - m0
    d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
    S1i = np.linalg.inv(S1)
    _, ld1 = np.linalg.slogdet(S1)
    _, ld0 = np.linalg.slogdet(S0)
    return 0.5 * (np.trace(S1i @ S0) + d @ S1i @ d - len(d) + ld1 - ld0)


def restricted(est, match: dict, labels_order):
    """Mean and covariance of ``est``'s final joint over (last pose, landmarks whose label is
    in ``labels_order``, in that order)."""
    by_label = {lab: j for j, lab in match.items()}
    col = {int(j): i for i, j in enumerate(est.landmark_ids)}
    rows = [0, 1, 2]
    for lab in labels_order:
        a = col[by_label[lab]]
        rows += [3 + 2 * a, 4 + 2 * a]
    mean = np.concatenate([est.pose_mean[-1], est.landmark_mean.ravel()])
    return mean[rows], est.final_cov[np.ix_(rows, rows)]


@pytest.fixture(scope="module")
def unknown_loop():
    return datasets.simulate("loop", seed=3, known_association=False)


@pytest.mark.parametrize("factory", [nn_from_1000, nn_permuted])
def test_joint_columns_match_landmarks_through_the_measurements(unknown_loop, factory):
    data = unknown_loop
    cmp = compare.compare(data, estimators=("ekf", "isam2"), external={"x": factory})
    mine, ref = cmp.estimates["x"], cmp.estimates[cmp.references["joint"]]  # batch, by rule
    labels = data.truth.association
    m_mine = hand_match(mine.landmark_ids, mine.association, labels)
    m_ref = hand_match(ref.landmark_ids, cmp.association, labels)
    common = sorted(set(m_mine.values()) & set(m_ref.values()))
    assert len(common) == 24  # every landmark of the loop is mapped, not only the pose block
    expected = hand_kl(*restricted(mine, m_mine, common), *restricted(ref, m_ref, common))
    assert cmp.summary.loc["x", "joint_kl"] == pytest.approx(expected, rel=1e-9)
    assert cmp.summary.loc["x", "joint_landmarks"] == 24
    # the landmark table's truth follows the same matching
    lm = cmp.landmarks[cmp.landmarks["estimator"] == "x"]
    index = {int(j): i for i, j in enumerate(data.truth.landmark_ids)}
    for j, tx in zip(lm["landmark"], lm["true_x"], strict=True):
        assert tx == data.truth.landmarks[index[m_mine[int(j)]], 0]


def hand_map_nees(data, est) -> float:
    match = hand_match(est.landmark_ids, est.association, data.truth.association)
    index = {int(j): i for i, j in enumerate(data.truth.landmark_ids)}
    values = []
    for a, j in enumerate(est.landmark_ids.tolist()):
        e = data.truth.landmarks[index[match[j]]] - est.landmark_mean[a]
        values.append(e @ np.linalg.solve(est.landmark_cov[a], e))
    return float(np.mean(values))


def test_monte_carlo_map_credibility_of_the_builtin_ekf_without_ids():
    mc = compare.monte_carlo(
        "loop", runs=2, estimators=("ekf",), executor="serial", known_association=False
    )
    for i, seed in enumerate(run_seeds(0, 2)):
        data = datasets.simulate("loop", seed=seed, known_association=False)
        expected = hand_map_nees(data, ekf.run(data, progress=False).estimate())
        assert mc.maps["ekf"][i, 0] == pytest.approx(expected, rel=1e-9)
    assert mc.map_credibility().loc["ekf", "landmark_anees"] < 10  # 1e5 when matched by raw id


@pytest.mark.parametrize("factory", [nn_from_1000, nn_permuted])
def test_monte_carlo_runs_an_outside_filter_with_its_own_ids(factory):
    mc = compare.monte_carlo(
        "loop",
        runs=2,
        estimators=("ekf", "isam2"),
        external={"x": factory},
        executor="serial",
        known_association=False,
    )
    for i, seed in enumerate(run_seeds(0, 2)):
        data = datasets.simulate("loop", seed=seed, known_association=False)
        assert mc.maps["x"][i, 0] == pytest.approx(hand_map_nees(data, factory(data)), rel=1e-9)


def test_an_estimate_without_a_log_on_unknown_association_gets_no_landmark_numbers(unknown_loop):
    from dataclasses import replace

    est = replace(nn_estimate(unknown_loop), association=None, name="nolog")
    cmp = compare.compare(unknown_loop, estimators=("ekf", "isam2"), external={"nolog": est})
    row = cmp.summary.loc["nolog"]
    assert np.isnan(row["landmark_nees"]) and np.isnan(row["joint_kl"])
    assert np.isfinite(row["pose_nees"])
    assert "nolog" in cmp.notes and "association" in cmp.notes["nolog"]


def test_an_association_log_naming_a_landmark_the_estimate_lacks_is_refused(unknown_loop):
    from dataclasses import replace

    est = nn_estimate(unknown_loop)
    log = est.association.copy()
    log[7] = 4242
    with pytest.raises(EstimateError, match=r"association\[7\].*4242"):
        compare.compare(
            unknown_loop, estimators=("ekf",), external={"x": replace(est, association=log)}
        )


@pytest.mark.parametrize(
    "log, message",
    [
        (lambda log: log[:-3], r"association has \d+ entries for \d+ measurements"),
        (
            lambda log: np.where(np.arange(len(log)) == 4, -2, log),
            r"association holds ids below -1",
        ),
    ],
)
def test_a_bad_association_log_is_refused_before_anything_runs(unknown_loop, log, message):
    from dataclasses import replace

    est = nn_estimate(unknown_loop)
    with pytest.raises(EstimateError, match=message):
        compare.compare(
            unknown_loop,
            estimators=("ekf",),
            external={"x": replace(est, association=log(est.association))},
        )


def test_a_landmark_that_absorbed_nothing_is_refused(unknown_loop):
    from dataclasses import replace

    est = nn_estimate(unknown_loop)
    log = np.where(est.association == est.landmark_ids[2], -1, est.association)
    with pytest.raises(
        EstimateError, match=rf"landmark_ids\[2\] = {est.landmark_ids[2]} absorbed no"
    ):
        compare.compare(unknown_loop, estimators=(), external={"x": replace(est, association=log)})


def test_the_contingency_counts_are_a_plain_count():
    # the table behind every match, against counting pairs one by one (ids unsorted, some
    # never in the log, log entries of landmarks the estimate does not hold)
    from dbnslam.estimates.correspondence import _counts_of, _cross_counts

    rng = np.random.default_rng(7)
    for _ in range(200):
        ids = rng.choice(20, size=rng.integers(0, 8), replace=False)
        m = int(rng.integers(0, 30))
        log, labels = rng.integers(0, 22, size=m), rng.integers(0, 6, size=m)
        columns, counts = _cross_counts(ids, log, labels)
        assert columns.tolist() == sorted(set(labels.tolist()))
        for a, j in enumerate(ids):
            for c, label in enumerate(columns):
                pairs = zip(log, labels, strict=True)
                assert counts[a, c] == sum(1 for x, y in pairs if x == j and y == label)
            assert _counts_of(ids, log)[a] == int(np.sum(log == j))
