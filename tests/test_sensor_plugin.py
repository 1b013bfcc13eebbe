"""A sensor added from outside the package, with no edit to it: a model registered with
``models.register`` and its GTSAM factor with ``graph.register_factor``.

The sensor is range-bearing with its components the other way round, ``z = [range,
bearing]``: the same information, so on the same sightings (columns swapped) every estimator
must give what it gives with the built-in range-bearing sensor (an independent reference:
the built-in code path), and a simulated dataset, the CSV format and a comparison must run.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from dbnslam import compare, datasets, ekf, graph, models
from dbnslam.datasets.csvdata import write_csv_dataset
from dbnslam.graph import factors


class RangeFirstSensor(models.Sensor):
    """``z = [range, bearing]`` (m, rad): range-bearing's two components swapped."""

    kind = "range-first"
    components = ("range [m]", "bearing [rad]")
    angle_components = (1,)
    default_sigma = (0.1, math.radians(1.0))
    gtsam_factor = "RangeFirstFactor"
    _rb = models.RangeBearingSensor()

    def predict(self, x, m):
        return self._rb.predict(x, m)[..., ::-1]

    def linearize(self, x, m):
        z, H_x, H_m = self._rb.linearize(x, m)
        return z[..., ::-1], H_x[..., ::-1, :], H_m[..., ::-1, :]

    def jacobians(self, x, m):
        return self.linearize(x, m)[1:]

    def inverse(self, x, z):
        return self._rb.inverse(x, np.asarray(z, dtype=float)[..., ::-1])

    def inverse_jacobians(self, x, z):
        G_x, G_z = self._rb.inverse_jacobians(x, np.asarray(z, dtype=float)[..., ::-1])
        return G_x, G_z[..., ::-1]


def _range_first_factor(k, landmark, z, R, validated):
    noise = factors.noise_model(R[::-1, ::-1], f"L({landmark}) from X({k})", validated)
    bearing, rng = gtsam.Rot2(float(z[1])), float(z[0])
    return gtsam.BearingRangeFactor2D(factors.X(k), factors.L(landmark), bearing, rng, noise)


@pytest.fixture
def plugged(monkeypatch):
    """The sensor registered for this test only (the registries restored after it)."""
    monkeypatch.setattr(models, "_SENSORS", dict(models._SENSORS))
    monkeypatch.setattr(factors, "_SIGHTING_FACTORS", dict(factors._SIGHTING_FACTORS))
    models.register(RangeFirstSensor())
    graph.register_factor("RangeFirstFactor", _range_first_factor)
    return models.sensor_model("range-first")


def _swapped(data):
    return datasets.Dataset(
        name=data.name,
        sensor="range-first",
        prior_mean=data.prior_mean,
        prior_cov=data.prior_cov,
        odometry=data.odometry,
        odometry_cov=data.odometry_cov,
        measurement_step=data.measurement_step,
        measurement_value=data.measurement_value[:, ::-1],
        measurement_cov=data.measurement_cov[:, ::-1, ::-1],
        measurement_landmark=data.measurement_landmark,
        truth=data.truth,
        metadata=dict(data.metadata),
    )


def test_a_sensor_from_outside_runs_as_the_built_in_it_mirrors(plugged):
    data = datasets.simulate("loop", sensor="range-bearing", seed=3, steps=60)
    mine = _swapped(data)
    for variant in ("ekf", "fej-ekf", "invariant-ekf"):
        a = ekf.run(data, ekf.VARIANTS[variant], progress=False)
        b = ekf.run(mine, ekf.VARIANTS[variant], progress=False)
        np.testing.assert_allclose(b.pose_mean, a.pose_mean, rtol=0, atol=1e-10)
        np.testing.assert_allclose(b.pose_cov, a.pose_cov, rtol=0, atol=1e-10)
        np.testing.assert_allclose(b.nis, a.nis, rtol=0, atol=1e-8)
    for method in ("isam2", "batch"):
        a = graph.smooth(data, method, progress=False)
        b = graph.smooth(mine, method, progress=False)
        np.testing.assert_allclose(b.pose_mean, a.pose_mean, rtol=0, atol=1e-8)
        np.testing.assert_allclose(b.final.cov, a.final.cov, rtol=0, atol=1e-8)


def test_a_sensor_from_outside_is_simulated_saved_and_compared(plugged, tmp_path):
    sim = datasets.simulate("loop", sensor="range-first", seed=1, steps=40)
    assert sim.sensor == "range-first" and sim.measurement_value.shape[1] == 2
    # its default noise, and the range first: the simulated ranges are positive distances
    assert np.allclose(np.sqrt(sim.measurement_cov[0].diagonal()), plugged.default_sigma)
    assert (sim.measurement_value[:, 0] > 0).all()
    back = datasets.load(write_csv_dataset(sim, tmp_path / "mine.csv"))
    np.testing.assert_array_equal(back.measurement_value, sim.measurement_value)
    cmp = compare.compare(back, ("ekf", "isam2", "batch"), progress=False)
    assert np.all(np.isfinite(cmp.summary["ate_rmse"]))
