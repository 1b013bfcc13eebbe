"""The compiled engine (dbnslam.ekf.compiled, .kernels) against the readable stages, the
definition: every variant that claims exactness, every sensor, published and simulated data,
to 1e-10 (poses, covariances, the final joint, NIS, association and its distances)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from dbnslam import cli, compare, datasets, ekf, models
from dbnslam.compare import MonteCarloResult
from dbnslam.ekf import compiled, kernels
from dbnslam.errors import EKFError, EKFOptionError

EXACT = ("ekf", "ideal-ekf", "fej-ekf", "oc-ekf", "iekf", "invariant-ekf")
TOL = 1e-10


def _assert_equal_runs(a: ekf.EKFResult, b: ekf.EKFResult, tol: float = TOL) -> None:
    np.testing.assert_allclose(b.pose_mean, a.pose_mean, rtol=0, atol=tol)
    np.testing.assert_allclose(b.pose_cov, a.pose_cov, rtol=0, atol=tol)
    assert b.final.landmark_ids.tolist() == a.final.landmark_ids.tolist()
    np.testing.assert_allclose(b.final.mean, a.final.mean, rtol=0, atol=tol)
    np.testing.assert_allclose(b.final.cov, a.final.cov, rtol=0, atol=tol)
    assert np.array_equal(np.isnan(a.nis), np.isnan(b.nis))
    np.testing.assert_allclose(b.nis, a.nis, rtol=tol, atol=tol)
    assert b.nis_dof.tolist() == a.nis_dof.tolist()
    assert [(r.step, r.measurement, r.landmark, r.decision) for r in b.association] == [
        (r.step, r.measurement, r.landmark, r.decision) for r in a.association
    ]
    d2a = np.array([r.d2 for r in a.association])
    d2b = np.array([r.d2 for r in b.association])
    np.testing.assert_allclose(d2b, d2a, rtol=tol, atol=tol)


def _worlds():
    plaza = datasets.load("plaza1")
    return {
        "esde": datasets.load("esde"),
        "esde-range-bearing": datasets.simulate(
            "esde", seed=1, sensor="range-bearing", measurement_sigma=(math.radians(5.0), 0.05)
        ),
        "victoria-park-1k": datasets.load("victoria-park-1k"),
        "city-trees-1k": datasets.load("city-trees-1k"),
        "plaza1-1500": plaza.prefix(1500),  # range-only (published)
        "loop-bearing": datasets.simulate("loop", seed=4, sensor="bearing"),
    }


WORLDS = _worlds()
# Not here: the simulated range-only loop with the fit initialization, on which these filters
# diverge (mean NIS per degree of freedom 27 to 2400), so that rounding alone grows to 1e-8
# (the iterated update's stopping test flips); its cloning initialization is tested below.
CASES = [
    (world, variant)
    for world, data in WORLDS.items()
    for variant in EXACT
    if not (variant == "ideal-ekf" and data.truth is None)
    # the ideal EKF and FEJ on range-only data: ill-conditioned (S with eigenvalues 1e14
    # apart; FEJ's readable run itself fails), where rounding alone moves the numbers
    and not (variant in ("ideal-ekf", "fej-ekf") and data.sensor == "range")
]


@pytest.mark.parametrize(("world", "variant"), CASES, ids=[f"{w}-{v}" for w, v in CASES])
def test_the_compiled_engine_is_the_readable_run(world, variant):
    data, options = WORLDS[world], ekf.VARIANTS[variant]
    readable = ekf.run(data, options, joint_every=max(1, data.num_steps // 3))
    fast = ekf.run(data, options, joint_every=max(1, data.num_steps // 3), engine="compiled")
    _assert_equal_runs(readable, fast)
    for k, joint in readable.joints.items():
        np.testing.assert_allclose(fast.joints[k].cov, joint.cov, rtol=0, atol=TOL)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["ekf", "invariant-ekf"])
def test_the_whole_of_victoria_park(variant):
    data, options = datasets.load("victoria-park"), ekf.VARIANTS[variant]
    _assert_equal_runs(ekf.run(data, options), ekf.run(data, options, engine="compiled"))


@pytest.mark.parametrize(
    "options",
    [
        ekf.EKFOptions(batch=False),
        ekf.EKFOptions(update="iterated", iterations=3, tolerance=1e-6),
        ekf.EKFOptions(range_initialization="cloning"),
    ],
    ids=["one-at-a-time", "iterated-3", "range-cloning"],
)
def test_options_beside_the_variants(options):
    cloning = options.range_initialization == "cloning"
    data = datasets.simulate("loop", seed=3, sensor="range") if cloning else WORLDS["esde"]
    _assert_equal_runs(ekf.run(data, options), ekf.run(data, options, engine="compiled"))


def test_the_sensor_numbers_are_the_kernels():
    assert models.sensor_model("relative-position").kernel == kernels.RELATIVE_POSITION
    assert models.sensor_model("range-bearing").kernel == kernels.RANGE_BEARING
    assert models.sensor_model("range").kernel == kernels.RANGE
    assert models.sensor_model("bearing").kernel == kernels.BEARING


def test_a_subclass_of_a_sensor_does_not_inherit_its_kernel():
    # it may change what the kernel computes: the readable stages run it
    class Swapped(models.RangeBearingSensor):
        kind = "swapped-for-the-test"

    assert models.RangeBearingSensor().kernel == kernels.RANGE_BEARING
    assert Swapped().kernel is None


def test_the_kernels_compute_the_sensor_models():
    # h and [H_x, H_m] of every sensor at a few points, against the readable models
    rng = np.random.default_rng(7)
    for kind in ("relative-position", "range-bearing", "range", "bearing"):
        sensor = models.sensor_model(kind)
        for _ in range(5):
            x, m = rng.normal(size=3) * [3, 3, 2], rng.normal(size=2) * 4
            z = np.empty(sensor.dim)
            kernels._measure(sensor.kernel, *x, *m, z)
            np.testing.assert_allclose(z, sensor.predict(x, m), rtol=0, atol=1e-14)
            H = np.empty((sensor.dim, 5))
            assert kernels._jacobian(sensor.kernel, *x, *m, H)
            H_x, H_m = sensor.jacobians(x, m)
            np.testing.assert_allclose(H, np.hstack([H_x, H_m]), rtol=0, atol=1e-13)


def test_a_failing_update_is_the_readable_error():
    # the same state made wrong before step 30 (a landmark's covariance negative): the
    # compiled step names the problem as the readable one does (the readable stage raises it)
    data, k = WORLDS["esde"], 30
    messages = []
    for engine in ("readable", "compiled"):
        filt = ekf.Filter(data)
        for step in range(k):
            for _ in filt.step(step):
                pass
        j = data.measurement_landmark[data.measurement_slice(k)][0]
        rows = filt.state.landmark_slice(int(j))
        filt.state.cov[rows, rows] = -1e3 * np.eye(2)
        with pytest.raises(EKFError) as caught:
            if engine == "compiled":
                compiled.CompiledSteps(filt).step(k)
            else:
                for _ in filt.step(k):
                    pass
        messages.append(str(caught.value))
    assert "is not positive definite" in messages[0]
    assert messages[1].split("(eigenvalues")[0] == messages[0].split("(eigenvalues")[0]


@pytest.mark.parametrize(
    ("options", "what"),
    [
        (ekf.VARIANTS["ukf"], "propagation 'unscented'"),
        (ekf.EKFOptions(covariance_form="joseph"), "covariance_form 'joseph'"),
    ],
)
def test_what_has_no_kernel_is_refused_or_read(options, what):
    data = WORLDS["esde"]
    with pytest.raises(EKFOptionError, match=f"no kernel for {what}"):
        ekf.run(data, options, engine="compiled")
    auto = ekf.run(data, options, engine="auto")  # the readable stages, bit for bit
    readable = ekf.run(data, options)
    assert np.array_equal(auto.pose_cov, readable.pose_cov)
    assert np.array_equal(auto.final.cov, readable.final.cov)


def test_an_unknown_engine_is_refused():
    with pytest.raises(EKFOptionError, match="unknown engine 'fast'"):
        ekf.run(WORLDS["esde"], engine="fast")


def test_monte_carlo_runs_the_kernels_and_says_so_in_its_fingerprint():
    kw = dict(world="esde", runs=2, seed=3, estimators=("ekf", "fej-ekf"), executor="serial")
    fast = compare.monte_carlo(**kw, bound=False, progress=False)
    readable = compare.monte_carlo(**kw, bound=False, progress=False, engine="readable")
    for name in ("ekf", "fej-ekf"):
        np.testing.assert_allclose(fast.nees[name], readable.nees[name], rtol=1e-9, atol=1e-10)
    assert fast.fingerprint["digest"] != readable.fingerprint["digest"]
    with pytest.raises(compare.CompareError, match="engine must be 'auto' or 'readable'"):
        compare.monte_carlo(**kw, engine="compiled")


def test_the_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("DBNSLAM_KERNEL_CACHE", str(tmp_path / "k"))
    assert kernels.cache_directory() == tmp_path / "k"
    monkeypatch.setenv("DBNSLAM_KERNEL_CACHE", "off")
    assert kernels.cache_directory() is None
    monkeypatch.delenv("DBNSLAM_KERNEL_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert kernels.cache_directory() == tmp_path / "xdg" / "dbnslam" / "kernels"


_CACHE_STATS = """
from dbnslam import ekf
from dbnslam.ekf import kernels
ekf.warm_up(False)
kernels_ = [kernels.predict, kernels.update, kernels.initialize, kernels.finite]
print(sum(sum(k.stats.cache_hits.values()) for k in kernels_),
      sum(sum(k.stats.cache_misses.values()) for k in kernels_))
"""


@pytest.mark.slow
def test_the_kernels_are_cached_where_the_environment_says(tmp_path):
    # a fresh process with its own cache compiles and writes the kernels there (numba's misses);
    # the next process reads them back (hits, no miss)
    env = {**os.environ, "DBNSLAM_KERNEL_CACHE": str(tmp_path)}
    stats = []
    for _ in range(2):
        out = subprocess.run(
            [sys.executable, "-c", _CACHE_STATS], env=env, capture_output=True, text=True
        )
        assert out.returncode == 0, out.stderr
        stats.append(tuple(map(int, out.stdout.split())))
    assert list(tmp_path.rglob("*.nbi")), "no numba index written to the cache directory"
    (hits_1, misses_1), (hits_2, misses_2) = stats
    assert hits_1 == 0 and misses_1 == 4
    assert hits_2 == 4 and misses_2 == 0


def test_a_slow_warm_up_says_it_compiles(monkeypatch, capsys):
    monkeypatch.setattr(compiled, "_exercise", lambda: time.sleep(1.3))
    monkeypatch.setattr(compiled, "_LOADED", [])  # as in a process that has not loaded them
    compiled.warm_up(progress=True)
    assert "compiling the EKF kernels (once)" in capsys.readouterr().err
    compiled.warm_up(progress=False)
    assert capsys.readouterr().err == ""


def test_compare_runs_the_readable_stages_and_never_loads_numba():
    # the README's first command (compare) never compiles: numba is not even imported
    code = (
        "import sys, dbnslam as ds\n"
        "ds.compare.compare(ds.datasets.simulate('loop', seed=1, steps=20), progress=False)\n"
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_the_consistency_command_takes_the_engine(tmp_path):
    base = ["consistency", "--world", "loop", "--runs", "4", "--seed", "5"]
    base += ["--estimators", "ekf", "--executor", "serial", "--no-progress"]
    saved = {}
    for engine in ("auto", "readable"):
        path = tmp_path / f"{engine}.mc"
        assert cli.main([*base, "--engine", engine, "--save", str(path)]) == 0
        saved[engine] = MonteCarloResult.load(path)
    fast, readable = saved["auto"], saved["readable"]
    np.testing.assert_allclose(fast.nees["ekf"], readable.nees["ekf"], rtol=1e-9, atol=1e-10)
    assert fast.fingerprint["digest"] != readable.fingerprint["digest"]


@pytest.mark.parametrize("update", ["standard", "iterated", "invariant"])
def test_one_landmark_sighted_twice_in_one_update(update):
    # two sightings of landmark 0 and one of landmark 1 in one batch: grad h has the
    # landmark's columns once, as the readable layout has them
    sensor = models.sensor_model("range-bearing")
    state = ekf.EKFState([0.0, 0.0, 0.1], np.diag([0.01, 0.02, 0.003]))
    R = np.diag([1e-3, 1e-2])
    for j, z in enumerate(([0.3, 4.0], [-0.5, 6.0])):
        ekf.initialize(state, sensor, z, R, j)
    twin = state.copy()
    z = np.array([[0.31, 4.02], [0.29, 3.97], [-0.52, 6.05]])
    Rs = np.array([R, 2 * R, R])
    options = ekf.EKFOptions(update=update)
    at_the_estimate = SimpleNamespace(standard=True)  # a Linearization("estimate")'s answer
    readable = ekf.updates.choose(options.resolved(True))(
        state, sensor, z, Rs, [0, 0, 1], at_the_estimate, 1
    )
    o = options.resolved(True)
    d2 = np.empty(3)
    status, nis = kernels.update(
        twin._x, twin._P, twin.size, sensor.kernel, z, Rs, np.array([3, 3, 5], dtype=np.int64),
        np.zeros(3), np.zeros((0, 2)), False, np.zeros((0, 5, 3)), False,
        int(o.iterations or 1), float(o.tolerance or 0.0), update == "invariant",
        np.zeros(twin.size, dtype=bool), d2,
    )  # fmt: skip
    assert status == kernels.OK
    np.testing.assert_allclose(twin.mean, state.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(twin.cov, state.cov, rtol=0, atol=1e-12)
    assert nis == pytest.approx(readable.nis, rel=1e-12)
    np.testing.assert_allclose(d2, ekf.stages.individual_d2(readable), rtol=1e-12)
