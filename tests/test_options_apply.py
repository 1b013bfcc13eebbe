"""Options are refused, never ignored (DESIGN.md), and every option error is one class.

A table walks every options field of every estimator (the EKF's nine variants, the five
smoothers) against every sensor (relative-position, range-bearing, range-only,
bearing-only), each with known landmark ids, and the EKF's association fields against data
without ids too.  Each
field is set to a value other than the estimator's own, and the run must either be refused
with an :class:`~dbnslam.errors.OptionsError` that names the field, or give a different
result: a value that changes nothing would be an option silently ignored.  The expected side
is stated beside the table for the EKF (where the data decide it) from the options' docs.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from dbnslam import ekf, graph
from dbnslam.compare.builtins import OPTION_TYPES, SMOOTHERS, run_builtins
from dbnslam.datasets.simulate import simulate
from dbnslam.errors import DbnslamError, OptionsError


@pytest.fixture(scope="module")
def worlds():
    """30-step loops, one per sensor, with landmark ids, range-only and bearing-only over 60
    steps so that their landmarks are placed; and the twins world without ids (association
    by distance, where nearest neighbour and JCBB differ)."""
    return {
        "relative-position": simulate("loop", seed=1, steps=30),
        "range-bearing": simulate("loop", seed=1, steps=30, sensor="range-bearing"),
        "range": simulate("loop", seed=1, steps=60, sensor="range"),
        "bearing": simulate("loop", seed=1, steps=60, sensor="bearing"),
        "no-ids": simulate("twins", seed=1, steps=25),
    }


def _other(field: str, value):
    """A value of EKF option ``field`` other than ``value`` (``None`` where the only other
    value is the default, which a variant's own field reads as "not given")."""
    flips = {
        "propagation": {"first-order": "unscented"},
        "association": {None: "nn", "known": "nn", "nn": "jcbb", "jcbb": "nn"},
        "covariance_form": {"cholesky": "joseph", "joseph": "cholesky"},
        "linearization": {"estimate": "first-estimates", "first-estimates": "truth"},
        "update": {"standard": "iterated", "iterated": "invariant"},
        "range_initialization": {"fit": "cloning"},
    }
    if field == "linearization" and value not in flips[field]:
        return "first-estimates"
    if field == "update" and value not in flips[field]:
        return "iterated"
    if field in flips:
        return flips[field].get(value)
    if field == "batch":
        return not value
    return {
        "gate": 0.5,  # far from the default, so that it changes what is matched
        "new_landmark": 0.991,
        "jcbb_max_nodes": 2,
        "iterations": 3,
        "tolerance": 1e-3,
    }[field]


def _ekf_fingerprint(result) -> list:
    log = [(r.landmark, r.decision) for r in result.association]
    d2 = np.array([r.d2 for r in result.association])
    return [result.pose_mean, result.pose_cov, result.nis, result.final.cov, log, d2]


def _same(a: list, b: list) -> bool:
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray):
            if x.shape != y.shape or not np.array_equal(x, y, equal_nan=True):
                return False
        elif x != y:
            return False
    return True


def _outcome(run):
    """``("refused", message)``, ``("failed", message)`` (the run raised another of the
    toolkit's errors: the option changed what it did), ``("warned", message)`` (it warned,
    e.g. JCBB's search cut short: the option was used) or ``("ran", fingerprint)``."""
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        try:
            out = run()
        except OptionsError as exc:
            return "refused", str(exc)
        except DbnslamError as exc:
            return "failed", str(exc)
    if said:
        return "warned", str(said[0].message)
    return "ran", out


#: Where the EKF's own rules (EKFOptions' docs) say a field is refused on the base EKF: the
#: association fields where the association is 'known' (decided by the ids), the iterated
#: update's fields without it, range_initialization on data that are not range-only, and
#: what range-only data cannot do (association by distance, a 2-D sensor's unscented
#: initialization is not refused: the prediction still uses it).
_EKF_REFUSED = {
    "relative-position": {"gate", "new_landmark", "jcbb_max_nodes", "iterations", "tolerance",
                          "range_initialization"},
    "range-bearing": {"gate", "new_landmark", "jcbb_max_nodes", "iterations", "tolerance",
                      "range_initialization"},
    "range": {"gate", "new_landmark", "jcbb_max_nodes", "iterations", "tolerance",
              "association"},
    "bearing": {"gate", "new_landmark", "jcbb_max_nodes", "iterations", "tolerance",
                "association", "range_initialization"},
    "no-ids": {"iterations", "tolerance", "range_initialization"},
}  # fmt: skip


@pytest.mark.parametrize("variant", list(ekf.VARIANTS))
def test_every_ekf_option_is_used_or_refused(worlds, variant):
    # on every world, a field set to another value is refused naming it, or accepted; an
    # accepted field must change the run on at least one world (on an easy world a gate may
    # pair the same measurements: that is not ignoring it, never changing anything would be)
    own = ekf.VARIANTS[variant]
    changed: dict[str, list[str]] = {}
    refused: dict[str, set[str]] = {world: set() for world in worlds}
    for world, data in worlds.items():
        kind, base = _outcome(
            lambda data=data: _ekf_fingerprint(ekf.run(data, own, progress=False))
        )
        for f in dataclasses.fields(ekf.EKFOptions):
            value = _other(f.name, getattr(own, f.name))
            if value is None:  # only the default is left, which reads as "not given"
                continue

            def run(f=f, value=value, data=data):
                options = ekf.variant_options(variant, ekf.EKFOptions(**{f.name: value}))
                return _ekf_fingerprint(ekf.run(data, options, progress=False))

            outcome, out = _outcome(run)
            where = f"{variant} on {world}: {f.name}={value!r}"
            if outcome == "refused":
                assert f.name in out or kind == "refused", f"{where}: refused unnamed: {out}"
                refused[world].add(f.name)
                continue
            assert kind != "refused", f"{where}: ran where the variant itself is refused"
            changed.setdefault(f.name, [])
            if outcome != "ran" or kind != "ran" or not _same(out, base):
                changed[f.name].append(world)
    ignored = sorted(name for name, where in changed.items() if not where)
    assert not ignored, f"{variant}: accepted and changed nothing on any world: {ignored}"
    if variant == "ekf":  # the refusals the options' docs state, field by field
        for world, names in refused.items():
            assert names == _EKF_REFUSED[world], (world, names ^ _EKF_REFUSED[world])


#: A value of each smoother option other than its default (ISAM2Params' converge_tolerance
#: and max_updates apply with converge only; FixedLagParams refuses iSAM2's own three).
_SMOOTHER_VALUES = {
    "relinearize_threshold": 0.001,
    "relinearize_skip": 1,
    "converge": True,
    "converge_tolerance": 1e-2,
    "max_updates": 2,
    "error_every": 2,
    "filter_every": 3,
    "lag": 5.0,
    "max_iterations": 1,
    "relative_error_tol": 0.5,
    "absolute_error_tol": 1e3,
    "every": 2,
    "steps": (3,),
    "factorization": "qr",
}

_SMOOTHER_REFUSED = {
    "isam2": {"converge_tolerance", "max_updates"},
    "fixed-lag": {"converge", "converge_tolerance", "max_updates", "error_every",
                  "filter_every"},
    "batch-fixed-lag": set(),
    "batch": set(),
    "prefix-batch": set(),
}  # fmt: skip


def _smoother_fingerprint(r) -> list:
    step_error = np.array([]) if r.step_error is None else r.step_error
    joints = sorted(r.joints)
    return [r.pose_mean, r.pose_cov, r.filter_mean, r.filter_cov, step_error, r.final.cov, joints]


@pytest.mark.parametrize("method", list(SMOOTHERS))
def test_every_smoother_option_is_used_or_refused(worlds, method):
    kind = OPTION_TYPES[method]
    for world in ("relative-position", "range-bearing", "range", "bearing"):
        data = worlds[world]
        start = ekf.run(data, progress=False).estimate()

        def smooth(params=None, data=data, start=start, **extra):
            r = graph.smooth(
                data, method, params=params, initial=start, progress=False, check=False, **extra
            )
            return _smoother_fingerprint(r)

        outcome, base = _outcome(smooth)
        if outcome == "refused":  # the method itself does not take these data
            assert method == "prefix-batch" and world in ("range", "bearing"), base
            continue
        refused = set()
        for f in dataclasses.fields(kind):
            value = _SMOOTHER_VALUES[f.name]
            where = f"{method} on {world}: {f.name}={value!r}"
            outcome, out = _outcome(lambda f=f, value=value, s=smooth: s(kind(**{f.name: value})))
            if outcome == "refused":
                assert f.name in out, f"{where}: refused without naming it: {out}"
                refused.add(f.name)
                continue
            assert outcome == "ran", f"{where}: {out}"
            assert not _same(out, base), f"{where}: accepted and changed nothing (ignored)"
        assert refused == _SMOOTHER_REFUSED[method], (method, world, refused)
        outcome, out = _outcome(lambda s=smooth: s(joint_every=5))
        if method == "isam2":
            assert outcome == "ran" and not _same(out, base)
        else:
            assert outcome == "refused" and "joint_every" in out, (method, out)


def test_an_option_that_does_not_apply_names_both_it_and_the_data(worlds):
    data = worlds["relative-position"]
    with pytest.raises(OptionsError, match=r"range_initialization applies to range-only data; "
                       rf"dataset '{data.name}' is relative-position"):  # fmt: skip
        ekf.run(data, ekf.EKFOptions(range_initialization="cloning"), progress=False)
    with pytest.raises(OptionsError, match=r"gate applies to association 'nn' or 'jcbb'; .*"
                       r"names its landmarks, so its association is 'known'"):  # fmt: skip
        ekf.run(data, ekf.EKFOptions(gate=0.999), progress=False)
    with pytest.raises(OptionsError, match=r"jcbb_max_nodes applies to association 'jcbb', "
                       r"not 'nn'"):  # fmt: skip
        ekf.EKFOptions(association="nn", jcbb_max_nodes=5)


def test_compare_refuses_it_before_any_run(worlds):
    # one message up front, not a failure in every run of a Monte Carlo
    from dbnslam.compare import monte_carlo

    data = worlds["relative-position"]
    options = {"ekf": ekf.EKFOptions(gate=0.999)}
    with pytest.raises(OptionsError, match=r"monte_carlo: options of 'ekf': .*gate applies"):
        monte_carlo("loop", runs=2, estimators=("ekf",), options=options, executor="serial")
    with pytest.raises(OptionsError, match=r"run_builtins: options of 'ekf': .*gate applies"):
        run_builtins(["ekf"], data, options=options, progress=False)


def test_every_option_error_is_one_class():
    # whichever estimator raised it, one except clause catches it, and it is a ValueError
    from dbnslam.compare.builtins import options_from_text
    from dbnslam.errors import DbnslamError

    raised = []
    for make in (
        lambda: ekf.EKFOptions(update="magic"),
        lambda: graph.ISAM2Params(relinearize_skip=0),
        lambda: graph.PrefixBatchParams(every=2, steps=(1,)),
        lambda: options_from_text(["ekf.nothing=1"]),
        lambda: graph.smooth(simulate("loop", steps=5), "batch", lag=3),
    ):
        with pytest.raises(OptionsError) as info:
            make()
        raised.append(type(info.value))
    assert all(issubclass(t, ValueError) and issubclass(t, DbnslamError) for t in raised)
