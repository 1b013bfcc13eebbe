"""The consistency lab: sweeps over a noise parameter, the tidy table, its files and errors."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from dbnslam import cli, compare, datasets, ekf  # noqa: E402
from dbnslam.compare.consistency import COLUMNS, _options_at, parse_sweep  # noqa: E402


def test_a_heading_sweep_sets_only_the_heading_noise():
    base = datasets.simulate("esde", noise=False).metadata["parameters"]["odometry_sigma"]
    opts = _options_at("esde", {}, "heading-sigma", 5.0)
    assert opts["odometry_sigma"] == pytest.approx((base[0], base[1], math.radians(5.0)))
    data = datasets.simulate("esde", seed=1, **opts)
    assert data.odometry_cov[0, 2, 2] == pytest.approx(math.radians(5.0) ** 2)
    rb = _options_at("esde", {"sensor": "range-bearing"}, "range-sigma", 0.2)
    assert rb["measurement_sigma"][1] == 0.2


def test_sweep_table_has_a_row_per_estimator_and_value_with_the_documented_columns():
    lab = compare.consistency(
        "loop",
        runs=5,
        seed=1,
        estimators=("ekf", "fej-ekf"),
        executor="serial",
        sweep="heading-sigma=0.5,3",
    )
    t = lab.table
    assert list(t.columns) == ["heading-sigma", *COLUMNS]
    assert len(t) == 4 and sorted(set(t["heading-sigma"])) == [0.5, 3.0]
    # each row is its grid point's Monte Carlo result, recomputed from the runs' NEES
    for value, mc in lab.results.items():
        for name in ("ekf", "fej-ekf"):
            row = t[(t["heading-sigma"] == value) & (t.estimator == name)].iloc[0]
            assert row["anees"] == pytest.approx(np.nanmean(mc.nees[name][:, 1:]))
            assert row["frac_outside"] == pytest.approx(mc.outside()[name])
    phase = lab.phase_diagram(resamples=20)
    assert len(phase) == 4 and (phase["frac_outside_se"] >= 0).all()
    assert set(lab.figures()) == {"nees", "phase_diagram"}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("wind=1,2", "NAME one of heading-sigma, range-sigma"),
        ("heading-sigma=", "empty grid"),
        ("heading-sigma=1,x", "the values must be numbers"),
        ("heading-sigma=0,1", "the values must be positive"),
    ],
)
def test_bad_sweeps_are_named(text, message):
    with pytest.raises(compare.CompareError, match=message):
        parse_sweep(text)


def test_a_range_sweep_on_a_world_without_range_is_refused():
    with pytest.raises(compare.CompareError, match="relative-position sensor has no range"):
        compare.consistency("loop", runs=4, sweep="range-sigma=0.1")


@pytest.mark.slow
def test_the_command_writes_the_lab_folder_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "lab"
    argv = ["consistency", "--world", "loop", "--runs", "4", "--estimators", "ekf", "iekf"]
    assert cli.main([*argv, "--out", str(out), "--sweep", "heading-sigma=1,2"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"consistency.csv", "nees.png", "phase_diagram.png", "report.md"} <= names
    header = (out / "consistency.csv").read_text().splitlines()[0].split(",")
    assert header == ["heading-sigma", *COLUMNS]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert cli.main([*argv, "--out", str(mine)]) == 1
    assert (mine / "notes.txt").read_text() == "keep"
    assert cli.main(["consistency", "--world", "victoria-park", "--out", str(out)]) == 1
    with pytest.raises(SystemExit) as info:  # argument errors: one line, exit code 1
        cli.main([*argv, "--estimators", "fastslam", "--out", str(out)])
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert "not a simulated world" in err and "refusing to replace this folder (no readable" in err


def test_map_block_nees_is_the_final_joints_nees_against_the_truth():
    mc = compare.monte_carlo("loop", runs=3, seed=4, estimators=("ekf",), executor="serial")
    table = mc.map_credibility()
    # recomputed here for each run from a fresh EKF on the same simulated world
    values = []
    for s in compare.run_seeds(4, 3):
        data = datasets.simulate("loop", seed=s)
        r = ekf.run(data)
        truth = np.concatenate(
            [data.truth.poses[-1], *[data.truth.landmark(j) for j in r.landmark_ids]]
        )
        e = truth - r.final.mean
        e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
        values.append(e @ np.linalg.solve(r.final.cov, e))
    assert table.loc["ekf", "map_anees"] == pytest.approx(np.mean(values), rel=1e-9)
    assert table.loc["ekf", "map_dof"] == 3 + 2 * 24
    lo, hi = table.loc["ekf", ["map_lo", "map_hi"]]
    assert lo < 51 < hi
