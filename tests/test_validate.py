"""validate: the probes name the stage of ten classic bugs planted in a textbook filter, a
correct filter passes, bad input is one line and exit status 2, an estimate file gets the checks
that need no re-run."""

from __future__ import annotations

import sys

import pytest

import dbnslam as ds
from dbnslam import cli
from dbnslam.compare.validation import ValidationInputError, validate

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
import planted_bugs  # noqa: E402


@pytest.fixture(scope="module")
def bearing_world():
    return ds.datasets.simulate("loop", seed=0, sensor="range-bearing")


#: What the first finding says of each planted bug (a known mistake named in words).
WORDS = {
    "unrotated_q": "not rotated into the world frame",
    "identity_f": "ignores the heading",
    "stale_f": "at the predicted pose",
    "no_sensor_term": "lacks the sensor term",
    "no_cross": "cross-covariance with the robot is dropped",
    "same_step": "same step",
    "stale_h": "stale pose",
    "sign": "wrong sign",
    "unwrapped": "not wrapped",
    "no_r": "lacks the measurement noise",
}


@pytest.mark.parametrize("bug", sorted(planted_bugs.BUGS))
def test_every_planted_bug_fails_at_its_stage_with_the_mistake_named(bug, bearing_world):
    v = validate(getattr(planted_bugs, bug), bearing_world, runs=0, noise=False, name=bug,
                 progress=False)  # fmt: skip
    assert v.verdict == "fails", v.checks
    first = v.findings.iloc[0]
    assert first["stage"] == planted_bugs.BUGS[bug], v.findings
    assert WORDS[bug] in first["finding"], first["finding"]


def test_the_correct_filter_passes_every_probe_of_both_sensors(bearing_world):
    for data in (bearing_world, ds.datasets.simulate("loop", seed=0)):
        fine = validate(planted_bugs.correct, data, runs=0, noise=False, progress=False)
        assert fine.verdict == "passes" and fine.findings.empty
        assert set(fine.checks["outcome"]) == {"pass"}
        assert len(fine.checks) == 7  # six probes and the single run


def test_without_data_the_probes_take_the_worlds_sensor():
    v = validate(planted_bugs.no_cross, world="loop", runs=0, progress=False)
    assert v.findings.iloc[0]["stage"] == "initialization"
    assert {"single run", "noise calibration"} <= set(v.skipped)


def test_a_correct_filter_passes_every_check_with_its_monte_carlo():
    data = ds.datasets.simulate("loop", seed=0)
    v = validate(planted_bugs.correct, data, runs=8, name="textbook", progress=False)
    assert v.verdict == "passes", v.findings
    checks = v.checks.set_index("check")
    assert checks.loc["Monte Carlo: 8 runs of loop", "outcome"] == "pass"
    assert checks.loc["single run on loop", "outcome"] == "pass"
    assert {c for c in checks.index if c.startswith("noise: ")}  # the calibration ran
    assert "| probe: prediction | prediction | pass |" in v.report
    # the same filter with a planted bug: the Monte Carlo and the single run see nothing (the
    # issue's "consistent"), the probe names it
    wrong = validate(planted_bugs.unrotated_q, data, runs=8, progress=False)
    checks = wrong.checks.set_index("check")
    assert checks.loc["Monte Carlo: 8 runs of loop", "outcome"] == "pass"
    assert wrong.verdict == "fails" and wrong.findings.iloc[0]["stage"] == "prediction"


def test_an_estimate_file_gets_the_checks_that_need_no_rerun(tmp_path):
    data = ds.datasets.simulate("loop", seed=0)
    path = tmp_path / "mine.npz"
    planted_bugs.correct(data).save(path)
    v = validate(path, data, name="mine", progress=False)
    assert v.verdict == "passes"
    assert "probes" in v.skipped and "Monte Carlo" in v.skipped
    with pytest.raises(ds.compare.CompareError, match="give the data it estimates"):
        validate(path)


def _module(tmp_path, monkeypatch, name, body):
    (tmp_path / f"{name}.py").write_text(body, encoding="utf-8")
    monkeypatch.chdir(tmp_path)


BAD = {
    "raises": "def f(data):\n    raise RuntimeError('no')\n",
    "hangs": "import time\n\ndef f(data):\n    time.sleep(60)\n",
    "exits": "import os\n\ndef f(data):\n    os._exit(4)\n",
    "wrong_type": "def f(data):\n    return 42\n",
    "other_data": (
        "import dbnslam as ds\n\ndef f(data):\n"
        "    return ds.ekf.run(ds.datasets.load('dissertation')).estimate('x')\n"
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_input_is_one_line_exit_2_and_nothing_written(kind, tmp_path, monkeypatch, capsys):
    module = f"bad_{kind}"
    _module(tmp_path, monkeypatch, module, BAD[kind])
    code = cli.main(["validate", "--estimate", f"mine={module}:f", "--dataset", "loop",
                     "--timeout", "3", "--no-progress", "--out", "v"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("dbnslam: error: validate: 'mine' on loop"), err
    assert not (tmp_path / "v").exists()
    expected = {
        "raises": "it raises RuntimeError: no",
        "hangs": "timeout of 3 s",
        "exits": "exited with status 4",
        "wrong_type": "returns int, not a dbnslam Estimate",
        "other_data": "does not fit the data",
    }[kind]
    assert expected in err[0]


def test_a_module_that_cannot_be_imported_is_bad_input(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["validate", "--estimate", "mine=nowhere:f", "--no-progress"]) == 2
    assert "cannot import 'nowhere'" in capsys.readouterr().err
    with pytest.raises(ValidationInputError, match="it returns NoneType"):
        validate(lambda data: None, runs=0, progress=False)


def test_the_command_writes_the_report_and_says_the_finding(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(__import__("pathlib").Path(__file__).parent))
    code = cli.main(["validate", "--estimate", "mine=planted_bugs:no_cross", "--runs", "0",
                     "--no-progress", "--out", "v"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 1
    assert "mine: fails" in out and "initialization: the new landmark's cross-covariance" in out
    findings = __import__("pandas").read_csv(tmp_path / "v" / "findings.csv")
    assert findings.loc[0, "stage"] == "initialization"
    lines = (tmp_path / "v" / "report.md").read_text().splitlines()
    assert sum(line.startswith("| probe:") for line in lines) == 6  # a row per probe
    checks = __import__("pandas").read_csv(tmp_path / "v" / "checks.csv")
    assert len(checks) == 6  # the six probes: no dataset, no runs


def test_the_same_dbn_check_says_model_differs_for_a_singular_landmark_covariance():
    # esde's prior is exact: a landmark placed without the sensor term has a singular
    # covariance; the check used to crash with LinAlgError
    result = ds.compare.model_check(planted_bugs.no_sensor_term, "esde")
    assert result.verdict == "model differs"
    assert "its covariance is singular" in result.reason
