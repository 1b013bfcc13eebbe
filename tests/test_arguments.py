"""Bad arguments get the toolkit's TypeError / ValueError naming the parameter, never a silent
wrong answer; a diverging EKF names the step and the quantity."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from dbnslam import compare, datasets, ekf, graph, models, propagation, spatial
from dbnslam.errors import DatasetError, DbnslamError, EKFError, InvalidArgument, InvalidType

Q = np.diag([0.05, 0.02, 0.01]) ** 2
R = np.diag([0.1, 0.1]) ** 2


def _state():
    return ekf.EKFState(np.zeros(3), np.diag([1e-4, 1e-4, 1e-6]))


def test_a_vector_of_variances_is_refused_not_broadcast():
    state = _state()
    before = state.cov.copy()
    with pytest.raises(InvalidArgument, match=r"predict: Q must be a \(3, 3\) covariance.*np.diag"):
        ekf.predict(state, [1.0, 0.0, 0.1], np.diag(Q))
    assert np.array_equal(state.cov, before)  # nothing changed
    sensor = models.sensor_model("relative-position")
    with pytest.raises(InvalidArgument, match=r"initialize: R must be a \(2, 2\) covariance"):
        ekf.initialize(state, sensor, [2.0, 1.0], np.diag(R), landmark=1)
    assert state.num_landmarks == 0


@pytest.mark.parametrize(
    ("cov", "why"),
    [
        (np.diag([0.01, -0.01, 0.01]), "positive semi-definite"),
        (np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "symmetric"),
        (np.diag([0.01, np.nan, 0.01]), "finite"),
    ],
)
def test_covariances_that_are_not_covariances_are_refused_everywhere(cov, why):
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidArgument, match=f"Q {why}|Q is not {why}"):
        ekf.predict(_state(), [1.0, 0.0, 0.1], cov)
    with pytest.raises(InvalidArgument, match=why):
        models.sample_gaussian(cov, rng)
    with pytest.raises(InvalidArgument, match=why):
        graph.noise_model(cov, "test")
    joint = np.zeros((6, 6))
    joint[:3, :3], joint[3:, 3:] = cov, Q
    with pytest.raises(DbnslamError, match=why):
        propagation.propagate_first_order("compound", np.zeros(6), joint)
    with pytest.raises(DbnslamError, match=why):
        propagation.propagate_unscented("compound", np.zeros(6), joint)


def test_a_negative_variance_is_not_turned_into_a_hard_constraint():
    with pytest.raises(InvalidArgument, match="positive semi-definite"):
        graph.noise_model(np.diag([-1e-4, 1e-4]), "sighting")
    model = graph.noise_model(np.diag([0.0, 1e-4]), "sighting")  # a zero variance still is
    assert isinstance(model, type(graph.noise_model(np.diag([0.0, 0.0]), "x")))


def test_update_with_a_landmark_not_in_the_state_names_it():
    state = _state()
    sensor = models.sensor_model("relative-position")
    with pytest.raises(EKFError, match=r"update: landmarks \[7\] are not in the state"):
        ekf.update(state, sensor, [[1.0, 2.0]], [R], [7])
    ekf.initialize(state, sensor, [1.0, 2.0], R, landmark=7)
    with pytest.raises(InvalidArgument, match=r"update: z must be finite with shape \(1, 2\)"):
        ekf.update(state, sensor, [[1.0, 2.0, 3.0]], [R], [7])
    with pytest.raises(InvalidArgument, match=r"update: 2 covariances R for 1 landmarks"):
        ekf.update(state, sensor, [[1.0, 2.0]], [R, R], [7])


def test_not_a_dataset_is_a_type_error_naming_the_function():
    for call, where in (
        (lambda: ekf.run("loop"), "ekf.run"),
        (lambda: graph.smooth("loop"), "graph.smooth"),
        (lambda: compare.compare({"name": "loop"}), "compare"),
    ):
        with pytest.raises(InvalidType, match=f"{where}: data must be a dbnslam Dataset") as info:
            call()
        assert isinstance(info.value, TypeError) and isinstance(info.value, DbnslamError)


@pytest.mark.parametrize(
    "options",
    [
        {"odometry_sigma": (0.05, -0.02, 0.01)},
        {"measurement_sigma": (np.nan, 0.1)},
        {"prior_sigma": (0.01, 0.01)},
    ],
)
def test_simulate_refuses_negative_nan_or_short_sigmas(options):
    name = next(iter(options))
    with pytest.raises(DatasetError, match=f"{name} needs"):
        datasets.simulate("loop", **options)


@pytest.mark.parametrize("where", ["measurement", "odometry"])
def test_a_diverging_ekf_names_the_step_and_the_quantity(where):
    data = datasets.load("loop")
    if where == "measurement":
        z = data.measurement_value.copy()
        z[40] = [1e308, -1e308]  # huge but finite: the dataset accepts it
        data = replace(data, measurement_value=z)
    else:
        u = data.odometry.copy()
        u[10] = [1e308, 0.0, 0.0]
        data = replace(data, odometry=u)
    with pytest.raises(EKFError, match=r"step \d+ \(pose id \d+\): .*not finite"):
        ekf.run(data)


def test_wrap_angle_treats_nan_and_inf_alike_on_both_paths():
    for value in (math.nan, math.inf, -math.inf):
        assert math.isnan(spatial.wrap_angle(value))
        assert np.all(np.isnan(spatial.wrap_angle(np.array([value, value]))))


def test_bad_options_are_value_errors_of_the_part_they_belong_to():
    data = datasets.load("dissertation")
    for call, part in (
        (lambda: ekf.EKFOptions(association="psychic"), EKFError),
        (lambda: ekf.run(data, joint_every=0), EKFError),
        (lambda: graph.smooth(data, "magic"), graph.GraphError),
        (lambda: graph.smooth(data, "isam2", joint_steps=[99]), graph.GraphError),
    ):
        with pytest.raises(part) as info:
            call()
        assert isinstance(info.value, ValueError) and isinstance(info.value, InvalidArgument)


def test_association_options_ids_and_decisions():
    with pytest.raises(EKFError, match="unknown association 'psychic'") as info:
        ekf.AssociationOptions(method="psychic")
    assert isinstance(info.value, ValueError)
    with pytest.raises(EKFError, match=r"need 0 < gate < new_landmark < 1"):
        ekf.AssociationOptions(method="nn", gate=0.99, new_landmark=0.9)
    state, sensor = _state(), models.sensor_model("relative-position")
    with pytest.raises(EKFError, match="options must be an AssociationOptions, not str"):
        ekf.associate(state, sensor, [[1.0, 2.0]], [R], options="nn")
    ids = ekf.LandmarkIds.after([3, 7])
    records = ekf.associate(
        state,
        sensor,
        [[1.0, 2.0], [5.0, -4.0]],
        [R, R],
        options=ekf.AssociationOptions("nn"),
        ids=ids,
    )
    assert [r.landmark for r in records] == [8, 9] and ids.next_id == 10  # one owner of ids
    assert all(r.decision is ekf.Decision.NEW and r.decision == "new" for r in records)
    assert str(records[0].decision) == "new"


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: datasets.simulate("loop", steps=10.5), r"simulate\('loop'\): steps must be a who"),
        (lambda: datasets.simulate("loop", steps="10"), r"simulate\('loop'\): steps must be a pos"),
        (lambda: datasets.simulate("loop", seed=-1), r"simulate\('loop'\): seed must be a whole"),
        (
            lambda: compare.monte_carlo("loop", runs=2, seed=-1, executor="serial"),
            r"monte_carlo: seed must be a whole number >= 0, got -1",
        ),
        (
            lambda: models.sample_motion(
                np.zeros(3), np.zeros(3), np.eye(2), np.random.default_rng(0)
            ),
            r"models.sample_motion: Q must be a \(3, 3\) covariance",
        ),
        (
            lambda: models.odometry_cov_to_tangent(np.zeros(3), -np.eye(3)),
            r"models.odometry_cov_to_tangent: Q\[0\] is not positive semi-definite",
        ),
        (
            lambda: models.odometry_cov_to_tangent(np.zeros(3), np.eye(2)),
            r"models.odometry_cov_to_tangent: Q must have shape \(\.\.\., 3, 3\)",
        ),
    ],
)
def test_public_functions_name_themselves_and_the_parameter(call, message):
    with pytest.raises(DbnslamError, match=message):
        call()


def test_a_dataset_built_in_python_holds_only_ids_a_gtsam_key_can_hold():
    from dataclasses import replace

    data = datasets.load("dissertation")
    ids = data.measurement_landmark.copy()
    ids[0] = 2**56
    with pytest.raises(DbnslamError, match=r"measurement_landmark\[0\] is 72057594037927936"):
        replace(data, measurement_landmark=ids, truth=None)
    ids[0] = 2**56 - 1  # the largest one is fine
    replace(data, measurement_landmark=ids, truth=None)


def test_whole_number_options_given_as_floats_are_taken():
    assert datasets.simulate("loop", steps=10.0).num_steps == 10
