"""Association scored against the truth: outcomes of a hand-made log, zero errors with known
ids, the simulator's detection / clutter / twins options, and the contrast of Neira & Tardos
(2001): nearest neighbour fails on the twins world where JCBB does not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import dbnslam as ds
from dbnslam import compare, datasets, ekf
from dbnslam.compare.association import OUTCOMES, association_outcomes
from dbnslam.datasets import Dataset, GroundTruth
from dbnslam.errors import DatasetError
from dbnslam.estimates import correspondence


def tiny(labels) -> Dataset:
    """Two poses, measurements split between them, truth labels ``labels`` (-1 clutter)."""
    M = len(labels)
    return Dataset(
        name="tiny",
        sensor="relative-position",
        prior_mean=np.zeros(3),
        prior_cov=np.eye(3) * 1e-4,
        odometry=np.array([[1.0, 0.0, 0.0]]),
        odometry_cov=np.eye(3)[None] * 1e-3,
        measurement_step=np.r_[np.zeros(M // 2, int), np.ones(M - M // 2, int)],
        measurement_value=np.ones((M, 2)),
        measurement_cov=np.broadcast_to(np.eye(2) * 0.01, (M, 2, 2)),
        measurement_landmark=np.full(M, -1),
        truth=GroundTruth(np.zeros((2, 3)), np.array([0, 1]), np.ones((2, 2)), np.array(labels)),
    )


def logged(data, ids, log) -> ds.Estimate:
    n = len(ids)
    return ds.Estimate(
        name="x",
        distribution="filtering",
        pose_ids=data.pose_ids,
        pose_mean=np.zeros((2, 3)),
        pose_cov=np.broadcast_to(np.eye(3), (2, 3, 3)),
        landmark_ids=ids,
        landmark_mean=np.ones((n, 2)),
        landmark_cov=np.broadcast_to(np.eye(2), (n, 2, 2)),
        association=np.array(log),
    )


def test_each_outcome_of_a_hand_made_log():
    # truth:     0   1   0  clutter  1   0  clutter  1
    # estimator: 10  11  10   12     13  -   -       10
    data = tiny([0, 1, 0, -1, 1, 0, -1, 1])
    est = logged(data, np.array([10, 11, 12, 13]), [10, 11, 10, 12, 13, -1, -1, 10])
    match = correspondence(est, data)
    assert match.labels.tolist() == [0, 1, -1, 1]  # 10: two of 0, one of 1; 12: clutter only
    assert match.spurious == (12,) and match.merged == (10,) and match.split == 1
    assert match.primary.tolist() == [True, True, False, False]  # 11 started first of 1's
    got = [OUTCOMES[k] for k in association_outcomes(est, data, match)]
    assert got == [
        "correct",  # starts 10, mostly landmark 0
        "correct",  # starts 11 for landmark 1
        "correct",  # re-sighting of 0
        "spurious_new",  # clutter started 12
        "missed",  # landmark 1 was in the map (11), a new landmark 13 started
        "rejected",  # a real measurement left unused
        "clutter_rejected",
        "wrong",  # landmark 1's measurement given to 10 (landmark 0)
    ]


def test_a_tie_is_reported_and_left_unmatched():
    data = tiny([0, 1, 0, 1])
    est = logged(data, np.array([5, 6]), [5, 5, 6, 6])  # each absorbed one of 0 and one of 1
    match = correspondence(est, data)
    assert match.ties == (5, 6) and match.labels.tolist() == [-1, -1]


def test_known_ids_score_no_error_by_construction():
    data = datasets.load("loop")
    cmp = compare.compare(data, estimators=("ekf", "isam2", "ekf-jcbb"), progress=False)
    row = cmp.summary.loc["ekf"]
    assert row["da_correct"] == data.num_measurements
    assert row[["da_wrong", "da_spurious_new", "da_missed", "da_rejected"]].sum() == 0
    per_step = cmp.per_step[cmp.per_step["estimator"] == "ekf"]
    expected = np.bincount(data.measurement_step, minlength=data.num_poses)
    assert np.array_equal(per_step["da_correct"].to_numpy(), expected)


def test_detection_probability_is_the_share_of_visible_landmarks_seen():
    full = datasets.simulate("loop", seed=1, noise=False)
    half = datasets.simulate("loop", seed=1, noise=False, detection_probability=0.5)
    n, k = full.num_measurements, half.num_measurements
    lo, hi = stats.binom.ppf([1e-4, 1 - 1e-4], n, 0.5)
    assert lo <= k <= hi


def test_clutter_is_poisson_uniform_in_the_field_and_the_same_without_noise():
    opts = dict(known_association=False, clutter_rate=2.0, min_range=1.0, max_range=6.0, fov=np.pi)
    noisy = datasets.simulate("loop", seed=2, **opts)
    clean = datasets.simulate("loop", seed=2, noise=False, **opts)
    c = noisy.truth.association == -1
    steps = noisy.num_poses
    lo, hi = stats.poisson.ppf([1e-4, 1 - 1e-4], 2.0 * steps)
    assert lo <= c.sum() <= hi
    q = noisy.measurement_value[c]  # relative positions: clutter carries no noise
    r, b = np.hypot(q[:, 0], q[:, 1]), np.arctan2(q[:, 1], q[:, 0])
    assert r.min() >= 1.0 - 1e-9 and r.max() <= 6.0 + 1e-9 and np.all(np.abs(b) <= np.pi / 2)
    # uniform by area: r^2 uniform on [1, 36] (Kolmogorov-Smirnov, a fixed seed)
    assert stats.kstest((r**2 - 1) / 35, "uniform").pvalue > 1e-3
    assert np.allclose(clean.measurement_value[clean.truth.association == -1], q)


def test_twins_are_placed_at_the_given_distance():
    data = datasets.simulate("loop", twins=0.6)
    t = data.truth
    L = len(t.landmark_ids) // 2
    assert np.allclose(np.hypot(*(t.landmarks[L:] - t.landmarks[:L]).T), 0.6)
    assert set(t.landmark_ids[L:]).isdisjoint(t.landmark_ids[:L])


@pytest.mark.parametrize(
    "option", [{"detection_probability": 0}, {"clutter_rate": -1}, {"twins": float("nan")}]
)
def test_bad_scene_options_are_refused(option):
    with pytest.raises(DatasetError, match=next(iter(option))):
        datasets.simulate("loop", **option)


def test_clutter_survives_the_csv_dataset_format(tmp_path):
    data = datasets.simulate("twins", seed=4)
    path = datasets.write_csv_dataset(data, tmp_path / "twins.csv")
    back = datasets.load(path)
    assert np.array_equal(back.truth.association, data.truth.association)
    assert (back.truth.association == -1).any()


def test_known_ids_with_clutter_reject_the_clutter():
    data = datasets.simulate("loop", clutter_rate=0.5)  # ids for landmarks, -1 for clutter
    est = ekf.run(data, ekf.EKFOptions(association="known"), progress=False).estimate()
    assert np.array_equal(est.association == -1, data.measurement_landmark == -1)


@pytest.mark.slow
def test_nearest_neighbour_fails_on_twins_where_jcbb_does_not():
    """Neira & Tardos (2001): with landmarks closer than the gate and an uncertain loop
    closure, nearest neighbour pairs measurements with the wrong twin and the filter becomes
    over-confident; joint compatibility does not."""
    runs = 8
    mc = compare.monte_carlo("twins", runs=runs, estimators=("ekf-nn", "ekf-jcbb"), progress=False)
    cred, rates = mc.credibility(), mc.association_rates()
    wrong = {n: mc.association[n][:, OUTCOMES.index("wrong")].sum() for n in mc.association}
    assert wrong["ekf-nn"] > 3 * max(wrong["ekf-jcbb"], 1)
    assert cred.loc["ekf-nn", "anees"] > cred.loc["ekf-nn", "anees_hi"]
    assert cred.loc["ekf-jcbb", "anees"] < cred.loc["ekf-jcbb", "anees_hi"]
    assert rates.loc["ekf-nn", "da_error_rate"] > rates.loc["ekf-jcbb", "da_error_rate"]


def test_jcbb_search_is_capped_with_a_warning():
    from dbnslam.errors import AssociationWarning, EKFOptionError

    data = datasets.simulate("twins", seed=1)
    capped = ekf.EKFOptions(association="jcbb", jcbb_max_nodes=5)
    with pytest.warns(AssociationWarning, match=r"step \d+: JCBB stopped after 5 joint"):
        result = ekf.run(data, capped, progress=False)
    import warnings

    with warnings.catch_warnings():  # the default limit is far above what the world needs
        warnings.simplefilter("error", AssociationWarning)
        full = ekf.run(data, ekf.EKFOptions(association="jcbb"), progress=False)
    assert result.estimate().association.shape == full.estimate().association.shape
    with pytest.raises(EKFOptionError, match="jcbb_max_nodes must be a whole number"):
        ekf.EKFOptions(jcbb_max_nodes=0)
