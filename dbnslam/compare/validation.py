"""One call that validates a filter and says where it is wrong: :func:`validate`.

For a filter given as a callable ``Dataset -> Estimate`` everything below runs; for an estimate
(or an estimate file) only what needs no re-run, and :attr:`Validation.skipped` says which
checks were left out and why.

``probes``
    the probe worlds of :mod:`.probes`, one stage each, held against the smoother's exact
    answer (:mod:`.diagnosis`): the first probe that differs names the stage, and a known
    mistake that reproduces the difference is named in words.  Deterministic: a correct filter
    fails them only by round-off beyond :data:`~dbnslam.compare.diagnosis.TOLERANCE`.
``Monte Carlo``
    ``runs`` simulated runs of a world of the filter's sensor and noise, the filter beside the
    toolkit's EKF of the same DBN (the control): the Monte Carlo verdict
    (:func:`~dbnslam.compare.verdict.monte_carlo_verdict`, every step's ANEES and the map block,
    2 % false alarms).  A failure is the filter's only where the control passes on the same
    worlds (the EKF of a DBN can be inconsistent on a world by linearization alone).
``single run``
    on the user's dataset, when given: the comparison's verdict of the estimate
    (:func:`~dbnslam.compare.verdict.single_run_verdict`, 4 % false alarms at most).
``noise``
    on the user's dataset, when given: the noise calibration of :mod:`.calibration` (each
    standard deviation's scale with its interval, at level 1 % over all components together,
    Bonferroni): a scale whose interval excludes 1 is a finding of stage ``noise``.

A probe or a run the filter cannot do (it raises, returns something that is not an
:class:`~dbnslam.estimates.Estimate`, an estimate of another dataset, or a covariance the
estimate refuses) is a finding of stage ``numerics``, never a crash of :func:`validate`.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from .. import datasets
from ..datasets import Dataset
from ..errors import DbnslamError
from ..estimates import Estimate, align, load_estimate
from ..outputs import write_folder
from ..parallel import CALL_TIMEOUT_S, TaskFailure, run_tasks
from ..progress import progress_bar
from ..text import markdown_text
from .builtins import CompareError, run_builtins
from .calibration import calibrate
from .calibration import calibrated as scaled
from .core import compare
from .diagnosis import diagnose
from .montecarlo import monte_carlo
from .probes import PROBES, probe_worlds
from .verdict import MONTE_CARLO_RATE, SINGLE_RUN_RATE

__all__ = [
    "NOISE_LEVEL",
    "STAGES",
    "TIMEOUT",
    "VERDICTS",
    "Validation",
    "ValidationInputError",
    "validate",
]

#: The stages a finding names.
STAGES = ("prediction", "initialization", "update", "association", "noise", "numerics")
#: A validation's verdicts.
VERDICTS = ("passes", "fails", "insufficient data")
#: The level of the noise calibration's test, over all components together (Bonferroni).
NOISE_LEVEL = 0.01
#: Readings of the noise calibration in ``validate``: one, at the comparison's batch optimum,
#: which tests the model (its interval is valid under the model); its size is the model's
#: optimum's, which a far wrong model moves (``calibrated=True`` iterates to convergence).
NOISE_ITERATIONS = 1
#: Runs of the Monte Carlo by default.
RUNS = 20
#: Seconds a call of the filter may take by default.
TIMEOUT = CALL_TIMEOUT_S

FINDING_COLUMNS = ["stage", "finding", "evidence", "test"]
CHECK_COLUMNS = ["check", "stage", "statistic", "threshold", "outcome", "false_alarm", "note"]


@dataclass(frozen=True, eq=False)
class Validation:
    """What :func:`validate` concluded about one filter.

    Attributes
    ----------
    name
        The filter's name.
    verdict
        ``"passes"`` (every check ran passed), ``"fails"`` (a finding), or ``"insufficient
        data"`` (no check could run).
    findings
        One row per finding: ``stage`` (one of :data:`STAGES`), ``finding`` in words,
        ``evidence`` (the numbers, step and block) and ``test`` (what found it, with its
        false-alarm rate); the first row is the first stage that is wrong.
    checks
        Every check that ran, passed or not: ``check``, ``stage``, ``statistic``,
        ``threshold``, ``outcome`` (``pass`` / ``fail`` / ``error``), ``false_alarm`` and
        ``note``.
    skipped
        ``{check: why}`` for the checks that could not run.
    calibration
        The noise calibration table (:func:`~dbnslam.compare.calibrate`) of the user's
        dataset, or ``None``.
    comparison, monte_carlo
        The :class:`~dbnslam.compare.Comparison` on the user's dataset and the
        :class:`~dbnslam.compare.MonteCarloResult` behind the checks, where they ran.
    """

    name: str
    verdict: str
    findings: pd.DataFrame
    checks: pd.DataFrame
    skipped: dict = field(default_factory=dict)
    calibration: pd.DataFrame | None = None
    comparison: object | None = None
    monte_carlo: object | None = None
    recalibrated: object | None = None

    def __repr__(self) -> str:
        first = "" if self.findings.empty else f"; first: {self.findings.iloc[0]['finding']}"
        return f"Validation({self.name!r}: {self.verdict}, {len(self.findings)} findings{first})"

    @property
    def report(self) -> str:
        """The validation as a section of Markdown (``report.md``)."""
        lines = [f"## Validation of {_text(self.name)}: **{self.verdict}**", ""]
        if not self.findings.empty:
            lines += ["| stage | finding | evidence | test |", "| --- | --- | --- | --- |"]
            for _, f in self.findings.iterrows():
                lines.append(
                    f"| {f['stage']} | {_text(f['finding'])} | {_text(f['evidence'])} | "
                    f"{_text(f['test'])} |"
                )
            lines.append("")
        header = "| check | stage | outcome | statistic | threshold | false alarms | note |"
        lines += ["### Every check", "", header, "| --- | --- | --- | --- | --- | --- | --- |"]
        for _, c in self.checks.iterrows():
            lines.append(
                f"| {_text(c['check'])} | {c['stage']} | {c['outcome']} | "
                f"{_number(c['statistic'])} | {_number(c['threshold'])} | "
                f"{_text(c['false_alarm'])} | {_text(c['note'])} |"
            )
        if self.skipped:
            lines += ["", "Skipped: " + "; ".join(f"{k} ({_text(v)})" for k, v in
                                                 self.skipped.items()) + "."]  # fmt: skip
        if self.calibration is not None and len(self.calibration):
            lines += ["", "### Noise calibration (what the data say each sigma should be)", ""]
            lines += ["| factor | component | sigma | scale | 95 % interval |",
                      "| --- | --- | --- | --- | --- |"]  # fmt: skip
            for _, r in self.calibration.iterrows():
                lines.append(
                    f"| {r['factor']} | {r['component']} | {r['sigma']:.4g} | {r['scale']:.3g}x "
                    f"| {r['lo']:.3g}-{r['hi']:.3g} |"
                )
        return "\n".join(lines) + "\n"

    def write(self, out: str | os.PathLike) -> Path:
        """Write ``report.md``, ``findings.csv``, ``checks.csv`` (and ``calibration.csv``) to the
        folder ``out``, atomically and only over a folder the toolkit wrote."""

        def fill(tmp: Path) -> None:
            (tmp / "report.md").write_text(f"# dbnslam validate\n\n{self.report}", "utf-8")
            self.findings.to_csv(tmp / "findings.csv", index=False)
            self.checks.to_csv(tmp / "checks.csv", index=False)
            if self.calibration is not None:
                self.calibration.to_csv(tmp / "calibration.csv", index=False)

        return write_folder(out, fill, "validation")


def _text(value) -> str:
    """A value for a Markdown table cell: no raw HTML, the pipes escaped."""
    return markdown_text(value).replace("|", "\\|")


def _number(value) -> str:
    return f"{value:.4g}" if isinstance(value, int | float) and math.isfinite(value) else ""


# ------------------------------------------------------------------------------ running


class ValidationInputError(CompareError):
    """The filter cannot be validated at all: it cannot run on the user's data (or a first
    simulated world): it raises, hangs past the timeout, returns something that is not an
    Estimate, or an estimate of another dataset.  The command line exits with status 2."""


def _checked(estimate, data: Dataset) -> tuple[Estimate | None, str | None]:
    """``(estimate, None)`` when it is an Estimate that fits ``data`` with finite poses, else
    ``(None, why not)``."""
    if not isinstance(estimate, Estimate):
        return None, f"it returns {type(estimate).__name__}, not a dbnslam Estimate"
    try:
        align(estimate, data)
    except DbnslamError as exc:
        return None, f"its estimate does not fit the data: {exc}"
    bad = ~np.isfinite(estimate.pose_mean).all(axis=1)
    if bad.any():
        return None, f"its pose is not finite at {int(bad.sum())} of {estimate.num_poses} rows"
    return estimate, None


def _quiet(estimator):
    """``estimator`` with the warnings it raises silenced (a worker's are lost anyway)."""

    def call(data):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return estimator(data)

    return call


def _calls(estimator, worlds: list[Dataset], timeout, executor) -> list[tuple]:
    """The filter on each of ``worlds``, in worker processes (each call ended after
    ``timeout`` seconds): ``[(estimate or None, why not)]``."""
    kind = "serial" if executor == "serial" else None  # the user's own callable: local
    out = []
    for world, value in zip(
        worlds, run_tasks(_quiet(estimator), worlds, kind, False, timeout=timeout), strict=True
    ):
        if isinstance(value, TaskFailure):
            text = value.reason
            if value.kind == "raised":
                text = f"it raises {value.reason}"
            out.append((None, text))
        else:
            out.append(_checked(value, world))
    return out


def _noise_template(data: Dataset | None, world: str):
    """``(sensor, R, Q, P0)``: the user's data's (median covariances) or the world's."""
    source = data if data is not None else datasets.simulate(world, noise=False)
    R = np.median(source.measurement_cov, axis=0) if source.num_measurements else None
    Q = np.median(source.odometry_cov, axis=0)
    if R is None:
        R = datasets.simulate(world, noise=False, sensor=source.sensor).measurement_cov[0]
    return source.sensor, R, Q, np.asarray(source.prior_cov, dtype=float)


def _probes(name, estimator, sensor, R, Q, P0, progress, timeout, executor):
    """The probe checks and findings, the skipped probes; the probes' stages in order."""
    checks, findings, skipped = [], [], {}
    worlds = probe_worlds(sensor, R, Q, P0)
    ran = {p.name for p in worlds}
    for missing in [p for p in PROBES if p not in ran]:
        skipped[f"probe: {missing}"] = f"not a probe of the {sensor} sensor"
    answers = _calls(estimator, [p.data for p in worlds], timeout, executor)
    with progress_bar(len(worlds), f"validate {name}: probes", progress, "probe") as bar:
        for probe, (est, problem) in zip(worlds, answers, strict=True):
            bar.set_postfix_str(probe.name)
            check = f"probe: {probe.name}"
            if est is None:
                stage = "numerics"
                finding = f"the filter cannot run the {probe.name} probe: {problem}"
                if "not positive semi-definite" in problem:  # the stage made it so
                    stage = probe.stage
                    finding = (
                        f"after the {probe.name} probe the filter's covariance is not positive "
                        f"semi-definite{_HINTS.get(probe.name, '')}"
                    )
                checks.append(_check(check, stage, np.nan, np.nan, "error", "0", problem))
                findings.append(_finding(stage, finding, f"{probe.what}: {problem}", check))
                bar.update()
                continue
            runs = run_builtins(("isam2", "batch"), probe.data, progress=False, where="validate")
            result = diagnose(probe, est, runs.estimates["isam2"], runs.estimates["batch"])
            checks.append(
                _check(
                    check,
                    probe.stage,
                    result.statistic,
                    result.threshold,
                    "pass" if result.passed else "fail",
                    _PROBE_RATES[probe.offset is None],
                    f"{probe.what}; largest difference at {result.where}",
                )
            )
            if not result.passed:
                wrong = next((f["stage"] for f in findings if f["stage"] != "numerics"), None)
                if wrong is None or wrong == probe.stage:
                    findings.append(_finding(probe.stage, result.finding, result.evidence, check))
                else:  # a later stage acts on what an earlier one got wrong: said once
                    checks[-1]["note"] += f" (after the {wrong} finding, which it inherits)"
            bar.update()
    return checks, findings, skipped


#: The false-alarm rate of a probe: none (it is deterministic), by how close a correct filter
#: comes to its threshold.
_PROBE_RATES = {
    True: "0 (noise-free: the DBN's filter is the smoother to round-off, about 1e-13)",
    False: "0 (deterministic: the first-order update and the smoother's optimum differ at second "
    "order in the offset, about 0.05 % of the move)",
}
#: What a covariance that is not positive semi-definite after a probe usually means.
_HINTS = {
    "same-step landmarks": " (as when landmarks first seen in the same step get no "
    "cross-covariance with each other: eq. 2.19 as printed; it is G_x1 P_xx G_x2^T)",
    "initialization": " (a new landmark's blocks that do not come from one J P J^T + J_z R J_z^T)",
}


def _check(check, stage, statistic, threshold, outcome, false_alarm, note) -> dict:
    return dict(zip(CHECK_COLUMNS, [check, stage, statistic, threshold, outcome,
                                    false_alarm, note], strict=True))  # fmt: skip


def _finding(stage, finding, evidence, test) -> dict:
    return dict(zip(FINDING_COLUMNS, [stage, finding, evidence, test], strict=True))


def _world_for(data: Dataset | None, world: str | None) -> tuple[str, dict]:
    """The simulated world of the Monte Carlo and its options: ``world`` as given, else a loop
    of the user's data's sensor and noise (each component's median standard deviation)."""
    if world is not None:
        return world, {}
    if data is None:
        return "loop", {}
    options = {"sensor": data.sensor}
    if data.num_measurements:
        options["measurement_sigma"] = tuple(
            float(np.median(np.sqrt(data.measurement_cov[:, c, c])))
            for c in range(data.measurement_cov.shape[1])
        )
    options["odometry_sigma"] = tuple(
        float(np.median(np.sqrt(data.odometry_cov[:, c, c]))) for c in range(3)
    )
    return "loop", options


def _monte_carlo(name, estimator, world, options, runs, seed, executor, progress, timeout):
    """The Monte Carlo check: the filter's verdict beside the EKF's on the same worlds."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mc = monte_carlo(
            world, runs=runs, seed=seed, estimators=("ekf",), executor=executor,
            external={name: estimator}, progress=progress, bound=False, timeout=timeout,
            description=f"validate {name}: Monte Carlo", **options,
        )  # fmt: skip
    verdicts = mc.verdicts()
    mine, control = verdicts.loc[name], verdicts.loc["ekf"]
    failed = mc.failed_runs()
    failed = failed[failed["estimator"] == name]
    checks, findings = [], []
    label = f"Monte Carlo: {runs} runs of {world}"
    rate = f"{MONTE_CARLO_RATE:.0%}"
    if len(failed):
        first = failed.iloc[0]
        checks.append(_check(label + " (runs)", "numerics", float(len(failed)), 0, "fail", "0",
                             f"failed runs; first: {first['reason']}"))  # fmt: skip
        findings.append(
            _finding("numerics", f"the filter fails {len(failed)} of {runs} simulated runs: "
                     f"{first['reason']}", f"run {first['run']}, seed {first['seed']}", label)
        )  # fmt: skip
    outcome = "pass" if mine["verdict"] == "consistent" else "fail"
    note = (
        f"{name}: {mine['verdict']} ({mine['reason']}); the toolkit's EKF on the same worlds: "
        f"{control['verdict']}"
    )
    checks.append(_check(label, "update", np.nan, np.nan, outcome, rate, note))
    if outcome == "fail" and control["verdict"] == "consistent":
        findings.append(
            _finding(
                "update",
                f"the filter is {mine['verdict']} over {runs} runs where the DBN's EKF is "
                "consistent on the same worlds",
                mine["reason"],
                f"{label}: Monte Carlo verdict, {rate} false alarms",
            )
        )
    return checks, findings, mc


def _noise(data: Dataset, cmp, iterations: int) -> tuple[list, list, pd.DataFrame]:
    """The noise calibration of the user's data (from the comparison's batch optimum when there
    is one), at level :data:`NOISE_LEVEL` over its components (the reported interval is the
    95 % one)."""
    batch = None if cmp is None else cmp.results.get("batch")
    step = 1 if iterations <= NOISE_ITERATIONS else None  # a step from the optimum suffices
    if batch is not None and "graph" in batch.gtsam:
        table = calibrate(data, result=batch, association=cmp.association, iterations=iterations,
                          solve_iterations=step)  # fmt: skip
    else:
        table = calibrate(data, iterations=iterations, solve_iterations=step)
    checks, findings = [], []
    n = len(table)
    for _, r in table.iterrows():
        # the interval at NOISE_LEVEL / n: chi-square with the row's dof, around its scale
        a = NOISE_LEVEL / n
        lo = r["scale"] * math.sqrt(r["dof"] / stats.chi2.ppf(1 - a / 2, r["dof"]))
        hi = r["scale"] * math.sqrt(r["dof"] / stats.chi2.ppf(a / 2, r["dof"]))
        outcome = "pass" if lo <= 1 <= hi else "fail"
        label = f"noise: {r['factor']} {r['component']}"
        checks.append(
            _check(label, "noise", r["scale"], 1.0, outcome, f"{NOISE_LEVEL:.0%} over {n}",
                   f"scale {r['scale']:.3g}x, 95 % interval {r['lo']:.3g}-{r['hi']:.3g}")
        )  # fmt: skip
        if outcome == "fail":
            findings.append(
                _finding(
                    "noise",
                    f"the data say the {r['factor']} {r['component'].split(' [')[0]} sigma should "
                    f"be {r['scale']:.2g}x the model's {r['sigma']:.4g} ({r['lo']:.2g}-"
                    f"{r['hi']:.2g}, 95 %"
                    + (", read at the model's own optimum)" if r["iterations"] == 1 else ")"),
                    f"{r['count']} residuals at the batch optimum, leverage-corrected "
                    f"({r['leverage']}); sum of squares {r['scale'] ** 2:.3g} times its "
                    f"{r['dof']:.0f} degrees of freedom; {r['iterations']} solves"
                    + (
                        ""
                        if r["converged"]
                        else ", not converged: the size is a lower "
                        "estimate where it still grows (ds.compare.calibrate for more)"
                    ),
                    f"noise calibration, {NOISE_LEVEL:.0%} false alarms over its {n} components",
                )
            )
    return checks, findings, table


def _single_run(name, spec, data, progress):
    """The comparison on the user's data and the estimate's single-run verdict."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cmp = compare(data, ("ekf", "isam2", "batch"), external={name: spec}, progress=progress)
    row = cmp.summary.loc[name]
    outcome = "pass" if row["verdict"] == "consistent" else (
        "error" if row["verdict"] == "insufficient data" else "fail"
    )  # fmt: skip
    label = f"single run on {data.name}"
    checks = [_check(label, "update", np.nan, np.nan, outcome, f"{SINGLE_RUN_RATE:.0%} at most",
                     f"{row['verdict']} ({row['verdict_reason']})")]  # fmt: skip
    findings = []
    if outcome == "fail":
        findings.append(
            _finding(
                "update",
                f"on {data.name} the estimate is {row['verdict']}",
                row["verdict_reason"],
                f"{label}: the single-run verdict",
            )  # fmt: skip
        )
    return checks, findings, cmp


def validate(
    estimator,
    data: Dataset | None = None,
    *,
    world: str | None = None,
    runs: int = RUNS,
    seed: int = 0,
    executor=None,
    name: str = "estimate",
    noise: bool = True,
    calibrated: bool = False,
    progress: bool | None = None,
    timeout: float | None = TIMEOUT,
) -> Validation:
    """Validate a filter (module docstring) and say where it is wrong.

    Parameters
    ----------
    estimator
        A callable ``Dataset -> Estimate`` (every check runs), or an
        :class:`~dbnslam.estimates.Estimate` / a path to an NPZ or CSV estimate of ``data``
        (only the single-run checks; :attr:`Validation.skipped` says which were left out).
    data
        The user's dataset (optional for a callable): the probes and the Monte Carlo take its
        sensor and noise; the single-run verdict and the noise calibration run on it.
    world, runs, seed, executor
        The Monte Carlo: ``runs`` runs (0: none) of ``world`` (default: a loop of the data's
        sensor and noise, or ``"loop"``), seeded by ``seed``, on ``executor``
        (:func:`~dbnslam.compare.monte_carlo`).
    noise
        Run the noise calibration on ``data``.
    calibrated
        Also compare on ``data`` with the calibrated noise (``Validation.recalibrated``: the
        comparison with every sigma scaled as the calibration says).
    progress
        A bar per phase on stderr (default: as the output can show it (dbnslam.progress)).
    timeout
        Seconds each call of the filter may take (default :data:`TIMEOUT`; ``None``: no limit).
        The filter's calls run in worker processes (``executor="serial"``: in this one, and then
        without a timeout), so that one that hangs or exits ends its call, not the validation.

    Raises
    ------
    ValidationInputError
        when the filter cannot run on ``data`` (or, without data, on the first simulated world):
        it raises, hangs past ``timeout``, returns something that is not an Estimate or an
        estimate of another dataset.  Nothing is validated then.
    """
    if not isinstance(name, str) or not name.strip():
        raise CompareError("validate: name must be a non-empty string")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 0:
        raise CompareError(f"validate: runs must be a whole number >= 0, got {runs!r}")
    if runs and runs < 4:
        raise CompareError(f"validate: runs must be 0 or at least 4 (credibility), got {runs}")
    if data is not None and not isinstance(data, Dataset):
        raise CompareError(f"validate: data must be a dbnslam Dataset, not {type(data).__name__}")
    if world is not None and world not in datasets.WORLDS:
        raise CompareError(
            f"validate: world {world!r} is not a simulated world; choose from "
            f"{sorted(datasets.WORLDS)}"
        )
    is_callable = callable(estimator) and not isinstance(estimator, Estimate)
    if not is_callable:
        if data is None:
            raise CompareError(
                f"validate: {name!r} is an estimate, not a callable; give the data it estimates"
            )
        if isinstance(estimator, str | os.PathLike):
            estimator = load_estimate(estimator, name=name)
        if not isinstance(estimator, Estimate):
            raise CompareError(
                f"validate: {name!r} must be a callable Dataset -> Estimate, an Estimate or a "
                f"path to an .npz/.csv estimate, not {type(estimator).__name__}"
            )
        align(estimator, data)  # an estimate of another dataset: refused here, one line
    checks, findings, skipped = [], [], {}
    mc = cmp = table = again = None
    own = None  # the filter's estimate of the user's data
    if is_callable:
        first = data
        if first is None:
            mc_world, options = _world_for(data, world)
            first = datasets.simulate(mc_world, seed=seed, **options)
        ((own, problem),) = _calls(estimator, [first], timeout, executor)
        sensor, R, Q, P0 = _noise_template(data, world or "loop")
        c, f, s = _probes(name, estimator, sensor, R, Q, P0, progress, timeout, executor)
        if problem is not None and not any(x["stage"] != "numerics" for x in f):
            # it fails on the user's data, and no probe says why: nothing can be validated
            raise ValidationInputError(f"validate: {name!r} on {first.name}: {problem}")
        if problem is not None:  # a stage is wrong (the probes say which) and it shows here
            where = f"run on {first.name}"
            checks.append(_check(where, "numerics", np.nan, np.nan, "error", "0", problem))
            f.append(_finding("numerics", f"on {first.name} the filter fails: {problem}", "",
                              where))  # fmt: skip
        if data is None:
            own = None
        checks += c
        findings += f
        skipped.update(s)
        if runs and problem is not None:
            skipped["Monte Carlo"] = "the filter fails on the first simulated world"
        elif runs:
            mc_world, options = _world_for(data, world)
            c, f, mc = _monte_carlo(name, estimator, mc_world, options, runs, seed, executor,
                                    progress, timeout)  # fmt: skip
            checks += c
            findings += f
        else:
            skipped["Monte Carlo"] = "runs=0"
    else:
        skipped["probes"] = "an estimate cannot be rerun on the probe worlds: give a callable"
        skipped["Monte Carlo"] = "an estimate cannot be rerun on simulated worlds"
    if data is not None:
        spec = own if is_callable else estimator
        if spec is None:
            skipped["single run"] = "the filter fails on the data (a finding above)"
        else:
            c, f, cmp = _single_run(name, spec, data, progress)
            checks += c
            findings += f
        if noise:
            try:
                c, f, table = _noise(data, cmp, NOISE_ITERATIONS if not calibrated else 5)
                checks += c
                findings += f
            except DbnslamError as exc:
                skipped["noise calibration"] = str(exc)
            if calibrated and table is not None:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    again = compare(scaled(data, table), ("ekf", "isam2", "batch"),
                                    external={name: spec}, progress=progress)  # fmt: skip
        else:
            skipped["noise calibration"] = "noise=False"
    else:
        skipped["single run"] = "no dataset given"
        skipped["noise calibration"] = "no dataset given"
    findings = _in_stage_order(_attributed(findings))
    if findings:
        verdict = "fails"
    elif any(c["outcome"] == "pass" for c in checks):
        verdict = "passes"
    else:
        verdict = "insufficient data"
    return Validation(
        name,
        verdict,
        pd.DataFrame(findings, columns=FINDING_COLUMNS),
        pd.DataFrame(checks, columns=CHECK_COLUMNS),
        skipped,
        table,
        cmp,
        mc,
        again,
    )


def _attributed(findings: list[dict]) -> list[dict]:
    """The statistical findings (single run, Monte Carlo) given the stage of the first probe
    that differs, when one does: they see its effect, it says where it is."""
    stage = next(
        (
            f["stage"]
            for f in findings
            if f["test"].startswith("probe") and f["stage"] != "numerics"
        ),
        None,
    )
    out = []
    for f in findings:
        if stage is not None and not f["test"].startswith(("probe", "noise")):
            f = {**f, "stage": stage, "evidence": f"{f['evidence']} (the {stage} probe's "
                 "finding above explains it)"}  # fmt: skip
        elif not f["test"].startswith(("probe", "noise")) and f["stage"] == "update":
            f = {**f, "evidence": f"{f['evidence']} (every noise-free probe passes: what differs "
                 "acts only on noisy data, in the update or a linearization point)"}  # fmt: skip
        out.append(f)
    return out


def _in_stage_order(findings: list[dict]) -> list[dict]:
    """Findings in the order the stages act (the first wrong stage first), probes before the
    statistics that only see their effect."""
    order = {s: i for i, s in enumerate(STAGES)}
    probe_first = [f for f in findings if f["test"].startswith("probe")]
    rest = [f for f in findings if not f["test"].startswith("probe")]
    return sorted(probe_first, key=lambda f: order[f["stage"]]) + rest
