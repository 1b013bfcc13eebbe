"""An explicit verdict per estimate, from named tests with a stated false-alarm rate.

One run (:func:`single_run_verdict`, the summary's ``verdict`` and ``verdict_reason``): each
test that the estimate and the dataset allow, every one at level :data:`LEVEL` (1 %) under a
consistent estimator, so the verdict "consistent" is wrongly refused in at most
``LEVEL x (tests run)`` of consistent runs (Bonferroni; :data:`SINGLE_RUN_RATE` = 4 % with all
four; measured on simulated consistent runs in the test suite):

``joint NEES``
    the final joint against the truth: one chi-square(``d``) draw, two-sided;
``worst direction``
    the largest ``z^2`` along the generalized eigenvectors of (``S``, ``S_ref``)
    (:mod:`.joint_nees`) against the Bonferroni bound ``chi2.isf(LEVEL / d, 1)``;
``NIS``
    the sum of the run's NIS: chi-square with the summed degrees of freedom (a consistent
    filter's innovations are independent), two-sided;
``whiteness``
    the lag-1 autocorrelation of the standardized NIS against ``z(1 - LEVEL/2) / sqrt(K)``.

One more check applies wherever the estimate has a per-step reference, truth or not; it is
**not** a test with a derived rate, but a threshold whose false alarms are measured (none in the
test suite's 200 consistent runs): the estimate's per-step covariance against the smoother of
the same DBN: ``step_cov_ratio_median_lo`` (the median over the steps of the smallest
eigenvalue of ``P_ref^-1 P``) below :data:`RELATIVE_FACTOR` (at most steps it claims under 60 %
of the smoother's variance along some direction: over-confident), or
``step_cov_ratio_median_hi`` above its inverse (under-confident).

Verdicts: ``over-confident``, ``under-confident``, ``innovations not white``, ``consistent``,
``insufficient data`` (no test applies).  With fewer than :data:`LOW_POWER_DOF` degrees of
freedom in all, the reason says the power is low.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy import stats

from .metrics import credibility

__all__ = [
    "LEVEL",
    "LOW_POWER_DOF",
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
#: The per-step covariance ratio against the smoother beyond which an estimate is called over-
#: (below) or under-confident (above the inverse).
RELATIVE_FACTOR = 0.6
#: Below this many degrees of freedom in all, a "consistent" verdict has little power.
LOW_POWER_DOF = 35
VERDICTS = (
    "consistent",
    "over-confident",
    "under-confident",
    "innovations not white",
    "insufficient data",
)


def _two_sided(value: float, dof: float) -> tuple[float, float, str | None]:
    lo, hi = stats.chi2.ppf([LEVEL / 2, 1 - LEVEL / 2], dof)
    side = "over" if value > hi else "under" if value < lo else None
    return float(lo), float(hi), side


def single_run_verdict(row: dict) -> tuple[str, str]:
    """``(verdict, reason)`` of one summary row (a dict of its columns)."""
    findings: list[tuple[str, str]] = []  # (kind, sentence)
    passed: list[str] = []
    dof = 0.0

    def have(key):
        value = row.get(key)
        return value is not None and np.isfinite(value)

    if have("joint_nees") and have("joint_nees_dof"):
        d = float(row["joint_nees_dof"])
        dof += d
        lo, hi, side = _two_sided(row["joint_nees"], d)
        if side:
            bound = hi if side == "over" else lo
            findings.append(
                (
                    f"{side}-confident",
                    f"joint NEES {row['joint_nees']:.4g} {'above' if side == 'over' else 'below'}"
                    f" {bound:.4g} (chi2({d:.0f}), level {LEVEL:.0%})",
                )
            )
        else:
            passed.append(f"joint NEES {row['joint_nees']:.4g} in [{lo:.4g}, {hi:.4g}]")
        if have("joint_worst_z2"):
            bound = float(stats.chi2.isf(LEVEL / d, 1))
            if row["joint_worst_z2"] > bound:
                findings.append(
                    (
                        "over-confident",
                        f"worst direction z2 {row['joint_worst_z2']:.4g} above {bound:.4g} "
                        f"(Bonferroni over {d:.0f}, at {row.get('joint_worst_at', '?')})",
                    )
                )
            else:
                passed.append(f"worst direction z2 {row['joint_worst_z2']:.4g} <= {bound:.4g}")
    if have("nis_mean") and have("nis_dof_total"):
        D = float(row["nis_dof_total"])
        dof += D
        lo, hi, side = _two_sided(row["nis_mean"] * D, D)
        if side:
            findings.append(
                (
                    f"{side}-confident",
                    f"NIS per dof {row['nis_mean']:.4g} outside [{lo / D:.4g}, {hi / D:.4g}] "
                    f"(chi2({D:.0f}), level {LEVEL:.0%})",
                )
            )
        else:
            passed.append(f"NIS per dof {row['nis_mean']:.4g} in [{lo / D:.4g}, {hi / D:.4g}]")
    if have("nis_autocorr") and have("nis_steps"):
        band = float(stats.norm.ppf(1 - LEVEL / 2) / np.sqrt(row["nis_steps"]))
        if abs(row["nis_autocorr"]) > band:
            findings.append(
                (
                    "innovations not white",
                    f"NIS lag-1 autocorrelation {row['nis_autocorr']:.3g} outside +-{band:.3g}",
                )
            )
        else:
            passed.append(f"NIS autocorrelation {row['nis_autocorr']:.3g} within +-{band:.3g}")
    if have("step_cov_ratio_median_lo"):  # the smoother of the same DBN, step by step
        lo, hi = row["step_cov_ratio_median_lo"], row["step_cov_ratio_median_hi"]
        ref = row.get("per_step_reference", "the smoother")
        if lo < RELATIVE_FACTOR:
            findings.append(
                (
                    "over-confident",
                    f"relative to {ref}: median over steps of the smallest eigenvalue of "
                    f"P_ref^-1 P {lo:.3g} "
                    f"< {RELATIVE_FACTOR:g} (a threshold, not a test)",
                )
            )
        elif hi > 1 / RELATIVE_FACTOR:
            findings.append(
                (
                    "under-confident",
                    f"relative to {ref}: median over steps of the largest eigenvalue of "
                    f"P_ref^-1 P {hi:.3g} "
                    f"> {1 / RELATIVE_FACTOR:g} (a threshold, not a test)",
                )
            )
        else:
            passed.append(
                f"per-step covariance within a factor {1 / RELATIVE_FACTOR:.3g} of {ref}'s"
            )
    if not findings and not passed:
        return "insufficient data", "no truth, no NIS and no per-step reference to test against"
    if dof == 0:
        power = "; no truth and no NIS: relative to the smoother only"
    else:
        power = f"; low power: {dof:.0f} dof in all" if dof < LOW_POWER_DOF else ""
    if findings:
        order = ["over-confident", "under-confident", "innovations not white"]
        kind = min((k for k, _ in findings), key=order.index)
        return kind, "; ".join(s for _, s in findings) + power
    return "consistent", "; ".join(passed) + power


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
