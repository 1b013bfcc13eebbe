"""An explicit verdict per estimate, from named tests with a stated false-alarm rate.

One run (:func:`single_run_verdict`, the summary's ``verdict`` and ``verdict_reason``): each
test that the estimate and the dataset allow, every one at level :data:`LEVEL` (1 %) under a
consistent estimator, so the verdict "consistent" is wrongly refused in at most
``LEVEL x (tests run)`` of consistent runs (Bonferroni; :data:`SINGLE_RUN_RATE` = 4 % with the
four that can run together; measured on 200 simulated consistent runs in the test suite):

``joint NEES``
    the final joint against the truth: one chi-square(``d``) draw, two-sided;
``worst direction``
    the largest ``z^2`` along the generalized eigenvectors of (``S``, ``S_ref``)
    (:mod:`.joint_nees`) against the Bonferroni bound ``chi2.isf(LEVEL / d, 1)``;
``landmark NEES``
    (truth, and no final joint to test) the largest landmark NEES against the Bonferroni bound
    ``chi2.isf(LEVEL / L, 2)`` over the ``L`` landmarks (valid whatever their correlations);
``NIS``
    the sum of the run's NIS: chi-square with the summed degrees of freedom (a consistent
    filter's innovations are independent), two-sided;
``whiteness``
    the lag-1 autocorrelation of the standardized NIS against ``z(1 - LEVEL/2) / sqrt(K)``.

One more check applies wherever the estimate has a final joint, truth or not; it is **not** a
test with a derived rate but a threshold whose false alarms are measured (none in the test
suite's 200 consistent runs): the final joint against the *batch smoother's* final joint, the
reference fixed by rule (``compare`` adds batch when it was not asked for, so the verdict is
the same beside any other estimators): eigenvalues of ``S_ref^-1 S`` below
:data:`JOINT_RATIO` [0] (over-confident relative to the smoother) or above [1]
(under-confident), or the covariances' KL divergence (``joint_shape_kl``: the means set
equal, for a filter's and a smoother's means differ by their linearizations) above
:data:`JOINT_KL` with the eigenvalues inside (``model differs``: the joint's shape, not its
size, is wrong - a lost cross-covariance).

The per-step covariance against the smoother (``step_cov_ratio_*``) is reported beside the
verdict, not in it: its reference is whichever smoother of the estimate's distribution ran.

Coverage: an estimate of fewer poses than the dataset has says so in the reason ("judged on
P of N poses"); one of fewer than :data:`MIN_POSES` poses is never called ``consistent`` (its
tests' power is that of a handful of draws): ``insufficient data`` unless a test failed.

Verdicts: ``over-confident``, ``under-confident``, ``model differs``, ``innovations not
white``, ``consistent``, ``insufficient data`` (no test applies).  The reason gives the tests
behind the verdict first, each failure in words, then the others that failed, then those that
passed; with fewer than :data:`LOW_POWER_DOF` degrees of freedom in all it says the power is
low.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy import stats

from .metrics import credibility

__all__ = [
    "JOINT_KL",
    "JOINT_RATIO",
    "LEVEL",
    "LOW_POWER_DOF",
    "MIN_POSES",
    "MONTE_CARLO_RATE",
    "RELATIVE_FACTOR",
    "SINGLE_RUN_RATE",
    "VERDICTS",
    "monte_carlo_verdict",
    "nci_under_consistency",
    "single_run_verdict",
]

#: The level of each test of a verdict.
LEVEL = 0.01
#: The false-alarm rate of a single-run verdict with all four tests (Bonferroni).
SINGLE_RUN_RATE = 4 * LEVEL
#: The per-step covariance ratio against the smoother beyond which the report calls an
#: estimate's per-step covariance off (not part of the verdict; module docstring).
RELATIVE_FACTOR = 0.6
#: The band of the eigenvalues of ``S_ref^-1 S`` (final joint against batch's) inside which the
#: verdict's relative check passes, and the KL above which the joint's shape differs.
JOINT_RATIO = (0.5, 2.0)
JOINT_KL = 1.0
#: Below this many degrees of freedom in all, a "consistent" verdict has little power.
LOW_POWER_DOF = 35
#: An estimate of fewer poses than this is never called consistent (module docstring).
MIN_POSES = 10
VERDICTS = (
    "consistent",
    "over-confident",
    "under-confident",
    "model differs",
    "innovations not white",
    "insufficient data",
)


def _two_sided(value: float, dof: float) -> tuple[float, float, str | None]:
    lo, hi = stats.chi2.ppf([LEVEL / 2, 1 - LEVEL / 2], dof)
    side = "over" if value > hi else "under" if value < lo else None
    return float(lo), float(hi), side


def _have(row, key) -> bool:
    value = row.get(key)
    return value is not None and isinstance(value, int | float | np.number) and np.isfinite(value)


def _joint_tests(row, findings, passed) -> float:
    """The final joint against the truth (NEES and its worst direction); its dof."""
    d = float(row["joint_nees_dof"])
    lo, hi, side = _two_sided(row["joint_nees"], d)
    if side == "over":
        findings.append(("over-confident", f"joint NEES {row['joint_nees']:.4g} above {hi:.4g} "
                         f"(chi2({d:.0f}), level {LEVEL:.0%}): the final joint's error is larger "
                         "than its covariance claims"))  # fmt: skip
    elif side == "under":
        findings.append(("under-confident", f"joint NEES {row['joint_nees']:.4g} below {lo:.4g} "
                         f"(chi2({d:.0f}), level {LEVEL:.0%}): the final joint's error is smaller "
                         "than its covariance claims"))  # fmt: skip
    else:
        passed.append(f"joint NEES {row['joint_nees']:.4g} in [{lo:.4g}, {hi:.4g}]")
    if _have(row, "joint_worst_z2"):
        bound = float(stats.chi2.isf(LEVEL / d, 1))
        if row["joint_worst_z2"] > bound:
            findings.append(("over-confident", f"worst direction z2 {row['joint_worst_z2']:.4g} "
                             f"above {bound:.4g} (Bonferroni over {d:.0f}, at "
                             f"{row.get('joint_worst_at', '?')}): one direction of the final "
                             "joint is over-confident"))  # fmt: skip
        else:
            passed.append(f"worst direction z2 {row['joint_worst_z2']:.4g} <= {bound:.4g}")
    return d


def _landmark_test(row, findings, passed) -> float:
    """Without a joint: the largest landmark NEES (Bonferroni over the landmarks)."""
    L = int(row["landmarks_judged"])
    bound = float(stats.chi2.isf(LEVEL / L, 2))
    if row["landmark_nees_max"] > bound:
        findings.append(("over-confident", f"landmark NEES up to {row['landmark_nees_max']:.4g} "
                         f"above {bound:.4g} (Bonferroni over {L} landmarks): a landmark's error "
                         "is larger than its covariance claims"))  # fmt: skip
    else:
        passed.append(f"landmark NEES <= {bound:.4g} ({L} landmarks)")
    return 2.0 * L


def _nis_tests(row, findings, passed) -> float:
    D = float(row["nis_dof_total"])
    lo, hi, side = _two_sided(row["nis_mean"] * D, D)
    band = f"[{lo / D:.4g}, {hi / D:.4g}] (chi2({D:.0f}), level {LEVEL:.0%})"
    if side == "over":
        findings.append(
            (
                "over-confident",
                f"NIS per dof {row['nis_mean']:.4g} above its band "
                f"{band}: the innovations are larger than the filter's S claims",
            )
        )
    elif side == "under":
        findings.append(
            (
                "under-confident",
                f"NIS per dof {row['nis_mean']:.4g} below its band "
                f"{band}: the filter claims less certainty than its innovations show",
            )
        )
    else:
        passed.append(f"NIS per dof {row['nis_mean']:.4g} in {band}")
    if _have(row, "nis_autocorr") and _have(row, "nis_steps"):
        band = float(stats.norm.ppf(1 - LEVEL / 2) / np.sqrt(row["nis_steps"]))
        if abs(row["nis_autocorr"]) > band:
            findings.append(
                (
                    "innovations not white",
                    f"NIS lag-1 autocorrelation "
                    f"{row['nis_autocorr']:.3g} outside +-{band:.3g}: the innovations "
                    "are correlated in time (a model error the covariances hide)",
                )
            )
        else:
            passed.append(f"NIS autocorrelation {row['nis_autocorr']:.3g} within +-{band:.3g}")
    return D


def _relative_joint(row, findings, passed) -> None:
    """The final joint against the batch smoother's (a threshold, module docstring)."""
    ref = row.get("joint_reference")
    lo, hi = float(row["cov_ratio_min"]), float(row["cov_ratio_max"])
    kl = float(row.get("joint_shape_kl", np.nan))
    where = f"relative to {ref}'s final joint"
    if lo < JOINT_RATIO[0]:
        findings.append(
            (
                "over-confident",
                f"{where}: eig(S_ref^-1 S) down to {lo:.3g} < "
                f"{JOINT_RATIO[0]:g}: the final joint claims less variance than the "
                "smoother's in some direction (a threshold, not a test)",
            )
        )
    elif hi > JOINT_RATIO[1]:
        findings.append(
            (
                "under-confident",
                f"{where}: eig(S_ref^-1 S) up to {hi:.3g} > "
                f"{JOINT_RATIO[1]:g}: the final joint claims more variance than the "
                "smoother's in some direction (a threshold, not a test)",
            )
        )
    elif np.isfinite(kl) and kl > JOINT_KL:
        findings.append(
            (
                "model differs",
                f"{where}: covariance KL {kl:.3g} > {JOINT_KL:g} with "
                f"eig(S_ref^-1 S) in [{lo:.3g}, {hi:.3g}]: the joint's shape differs (a "
                "lost cross-covariance or a noise in the wrong frame; a threshold, not a test)",
            )
        )
    else:
        passed.append(f"final joint within [{JOINT_RATIO[0]:g}, {JOINT_RATIO[1]:g}] of {ref}'s "
                      f"(covariance KL {kl:.3g})")  # fmt: skip


def single_run_verdict(row: dict) -> tuple[str, str]:
    """``(verdict, reason)`` of one summary row (a dict of its columns; module docstring)."""
    findings: list[tuple[str, str]] = []  # (kind, sentence)
    passed: list[str] = []
    dof = 0.0
    if isinstance(row.get("joint_problem"), str):  # a singular joint claims certainty
        findings.append(("over-confident", f"{row['joint_problem']} (it claims certainty in "
                         "some direction: zero variance)"))  # fmt: skip
    if _have(row, "joint_nees") and _have(row, "joint_nees_dof"):
        dof += _joint_tests(row, findings, passed)
    elif _have(row, "landmark_nees_max") and _have(row, "landmarks_judged"):
        dof += _landmark_test(row, findings, passed)
    if _have(row, "nis_mean") and _have(row, "nis_dof_total"):
        dof += _nis_tests(row, findings, passed)
    relative = _have(row, "cov_ratio_min") and _have(row, "cov_ratio_max")
    if relative and row.get("joint_reference") == "batch":
        _relative_joint(row, findings, passed)
    if not findings and not passed:
        return "insufficient data", "no truth, no NIS and no final joint to test against"
    poses, total = row.get("poses"), row.get("dataset_poses")
    covered = ""
    if _have(row, "poses") and _have(row, "dataset_poses") and poses < total:
        covered = f"; judged on {int(poses)} of {int(total)} poses"
    if dof == 0:
        power = "; no truth and no NIS: relative to the smoother only"
    else:
        power = f"; low power: {dof:.0f} dof in all" if dof < LOW_POWER_DOF else ""
    if findings:
        order = ["over-confident", "under-confident", "model differs", "innovations not white"]
        kind = min((k for k, _ in findings), key=order.index)
        first = [t for k, t in findings if k == kind]
        others = [f"{k}: {t}" for k, t in findings if k != kind]
        reason = "; ".join(first)
        if others:
            reason += "; also " + "; ".join(others)
        if passed:
            reason += "; passed: " + "; ".join(passed)
        return kind, reason + power + covered
    if _have(row, "poses") and poses < MIN_POSES:
        return "insufficient data", (
            f"only {int(poses)} poses (fewer than {MIN_POSES}): too few to call consistent; "
            "passed: " + "; ".join(passed) + power + covered
        )
    return "consistent", "; ".join(passed) + power + covered


#: The false-alarm rate of a Monte Carlo verdict (its two tests at LEVEL each, Bonferroni).
MONTE_CARLO_RATE = 2 * LEVEL


@functools.lru_cache(maxsize=64)
def nci_under_consistency(runs: int, dim: int = 3, draws: int = 2000, seed: int = 0):
    """``(mean, 99 % quantile)`` of the non-credibility index of one step over ``runs`` runs of
    a *consistent* estimator (errors drawn from its own covariance): what a credible estimator
    scores for that many runs, positive for any finite ``runs`` (Li & Zhao's NCI compares each
    run's NEES with the sample's own error matrix)."""
    rng = np.random.default_rng(seed)
    eye = np.broadcast_to(np.eye(dim), (runs, dim, dim))
    values = [credibility(rng.standard_normal((runs, dim)), eye)[0] for _ in range(draws)]
    return float(np.mean(values)), float(np.quantile(values, 0.99))


def monte_carlo_verdict(nees: np.ndarray, maps: np.ndarray | None) -> tuple[str, str]:
    """``(verdict, reason)`` of one estimator over ``R`` runs from its per-step NEES
    ``(R, K + 1)`` and map NEES rows ``(R, 3)`` (:attr:`MonteCarloResult.maps`).

    ``per-step ANEES``: at every step ``k >= 1`` covered by all runs, ``R x ANEES_k`` is
    chi-square(``3R``) under consistency; the steps are tested together with a Bonferroni bound
    (``LEVEL / (2K)`` in each tail), so one step outside it is a finding.  ``map block``: the
    final joints' NEES summed over the runs is chi-square with their summed dof, two-sided at
    ``LEVEL``.  Together: at most :data:`MONTE_CARLO_RATE` false alarms."""
    R = nees.shape[0]
    v = nees[:, 1:]
    covered = np.all(np.isfinite(v), axis=0)
    findings, passed = [], []
    if np.any(covered):
        K = int(covered.sum())
        anees = v[:, covered].mean(axis=0)
        lo, hi = stats.chi2.ppf([LEVEL / (2 * K), 1 - LEVEL / (2 * K)], 3 * R) / R
        worst_hi, worst_lo = float(anees.max()), float(anees.min())
        if worst_hi > hi:
            findings.append(
                (
                    "over-confident",
                    f"step ANEES up to {worst_hi:.3g} above {hi:.3g} "
                    f"(chi2({3 * R})/{R}, Bonferroni over {K} steps)",
                )
            )
        if worst_lo < lo:
            findings.append(
                ("under-confident", f"step ANEES down to {worst_lo:.3g} below {lo:.3g}")
            )
        if worst_hi <= hi and worst_lo >= lo:
            passed.append(f"every step's ANEES in [{lo:.3g}, {hi:.3g}] ({K} steps)")
    if maps is not None:
        ok = np.isfinite(maps[:, 1]) & np.isfinite(maps[:, 2])
        if np.any(ok):
            total, dof = float(maps[ok, 1].sum()), float(maps[ok, 2].sum())
            lo, hi, side = _two_sided(total, dof)
            if side:
                findings.append(
                    (
                        f"{side}-confident",
                        f"map block NEES {total / ok.sum():.4g} per run, outside "
                        f"[{lo / ok.sum():.4g}, {hi / ok.sum():.4g}] "
                        f"(chi2({dof:.0f}) over the runs)",
                    )
                )
            else:
                passed.append(
                    f"map block NEES {total / ok.sum():.4g} per run in "
                    f"[{lo / ok.sum():.4g}, {hi / ok.sum():.4g}]"
                )
    if not findings and not passed:
        return "insufficient data", "no step covered by every run and no final joint"
    if findings:
        order = ["over-confident", "under-confident"]
        kind = min((k for k, _ in findings), key=order.index)
        return kind, "; ".join(s for _, s in findings)
    return "consistent", "; ".join(passed)
