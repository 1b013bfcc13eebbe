"""The result of a Monte Carlo experiment (:func:`~.montecarlo.monte_carlo`) and the tables over
its runs: credibility, verdicts, map, per-run quantiles, association rates, efficiency against
the information bound, the failed runs; saved, loaded and merged from shards
(:mod:`.montecarlo_files`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ..errors import DbnslamError
from . import metrics
from .association import ERRORS, OUTCOMES
from .builtins import CompareError
from .efficiency import efficiency_table
from .information_sums import InformationSums
from .montecarlo_files import load_result, merge_results, save_result
from .montecarlo_shards import run_seed, seeds_of
from .verdict import monte_carlo_verdict, nci_under_consistency

__all__ = ["MonteCarloResult"]


def _run_mean(values: np.ndarray) -> np.ndarray:
    """Average over runs per step; NaN at steps no run covers (no warning)."""
    count = np.sum(np.isfinite(values), axis=0)
    total = np.nansum(values, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


@dataclass(frozen=True, eq=False)
class MonteCarloResult:
    """``nees``: ``{estimator: (runs, K + 1)}``; ``average``: tidy table of the average NEES per
    step with the band; ``band``: the two-sided chi-square band of the average of ``runs``;
    ``errors`` ``{estimator: (runs, K + 1, 3)}``, the pose errors behind them
    (:meth:`credibility`), and ``covs`` ``{estimator: (runs, K + 1, 3, 3)}`` the claimed
    covariances where every run's is kept (``monte_carlo(keep_runs=True)``; otherwise their
    sums, ``cov_sums``, :meth:`claimed_mean`)."""

    world: str
    runs: int
    seed: int
    confidence: float
    nees: dict
    band: tuple[float, float]
    errors: dict | None = None
    covs: dict | None = None
    seconds: dict | None = None  # {estimator: (runs,)} runtime of each run
    maps: dict | None = None  # {estimator: (runs, 3)} landmark NEES, map-block NEES, its dof
    # {estimator: (runs,)} 1 / 0 whether a batch run's optimum passed its check, NaN otherwise
    reference_ok: dict | None = None
    # {estimator: (runs, len(OUTCOMES))} association outcome counts per run (NaN: no log)
    association: dict | None = None
    known_association: bool | None = None  # whether the world's measurements carry ids
    # (runs, K + 1, d, d) each run's Fisher information over (x_k, map) at the truth
    # (dbnslam.bound), or None where the bound does not exist
    bound_information: np.ndarray | None = None
    # {estimator: {run: {"error": one line, "traceback": text}}}: the runs an estimator failed
    # (it raised; its entries are NaN and left out of every average)
    failures: dict | None = None
    # {estimator: "filtering" | "smoothed"}: the distribution each estimate claims (which bound
    # efficiency() holds it against)
    distributions: dict | None = None
    # (runs, K + 1, d, d) each run's information over (x_k, map) given all its data, at the
    # truth (graph.smoothing_bound), where a smoothed estimator ran and the bound exists
    smoothing_information: np.ndarray | None = None
    # (runs,) the run numbers held (a shard's share of its experiment; None: 0 .. runs - 1)
    run_ids: np.ndarray | None = None
    # the experiment's number of runs (None: runs)
    runs_total: int | None = None
    # the runs' information reduced to sums (dbnslam.compare.information_sums), where it is
    # not kept per run (monte_carlo(keep_runs=False), the default)
    bound_sums: InformationSums | None = None
    smoothing_sums: InformationSums | None = None
    # what experiment these runs are of (montecarlo_shards.fingerprint); None: made by hand
    fingerprint: dict | None = None
    # the runs that gave nothing at all (their worker died, they timed out, the run raised)
    lost_runs: frozenset = frozenset()
    # {estimator: sums of its claimed pose covariances (K + 1, 3, 3) over the runs it ran},
    # where covs is not kept per run (keep_runs=False, the default)
    cov_sums: dict | None = None

    @property
    def held_runs(self) -> np.ndarray:
        """``(runs,)`` the run numbers held, in order (all of ``0 .. runs - 1`` unless this is a
        shard of an experiment, :func:`monte_carlo`'s ``shard``/``run_range``)."""
        return np.arange(self.runs) if self.run_ids is None else np.asarray(self.run_ids)

    def information_sums(self, kind: str = "filtering") -> InformationSums | None:
        """The runs' information of the ``kind`` bound (``"filtering"`` or ``"smoothed"``) as
        sums (:mod:`.information_sums`), or ``None`` where these runs hold none."""
        sums = self.bound_sums if kind == "filtering" else self.smoothing_sums
        if sums is not None:
            return sums
        info = self.bound_information if kind == "filtering" else self.smoothing_information
        if info is None:
            return None
        failed = set().union(*(set(f) for f in (self.failures or {}).values()))
        return InformationSums.of_runs(info, self.held_runs, failed)

    def save(self, path, overwrite: bool = False):
        """Write this result to ``path`` (``.mc``: NPZ arrays and a JSON header, no pickle;
        a file there the toolkit did not write is refused unless ``overwrite``,
        :mod:`dbnslam.owned`); :meth:`load` reads it back equal, :meth:`merge` joins shards."""
        return save_result(self, path, overwrite)

    @classmethod
    def load(cls, path) -> MonteCarloResult:
        """A result written by :meth:`save` (:class:`CompareError` naming the file otherwise)."""
        return load_result(path, cls)

    @classmethod
    def merge(cls, parts) -> MonteCarloResult:
        """One result from shards of one experiment (results or paths of saved ones), equal bit
        for bit to one call with all their runs (runtimes aside).  Refused, naming the parts:
        different experiments (their fingerprints differ), a run in two parts (unless one of
        them lost it as a whole and the other reran it)."""
        return merge_results(parts, cls)

    def __repr__(self) -> str:
        names = ", ".join(self.nees)
        steps = next(iter(self.nees.values())).shape[1] if self.nees else 0
        total = self.runs_total or self.runs
        share = "" if total == self.runs else f" of {total}"
        return (
            f"MonteCarloResult({self.world!r}, runs={self.runs}{share}, seed={self.seed}, "
            f"steps={steps}, estimators=[{names}], band=[{self.band[0]:.3g}, "
            f"{self.band[1]:.3g}])"
        )

    def _repr_html_(self) -> str:
        """In a notebook: the credibility table (or the average NEES when runs are too few)."""
        try:
            table = self.credibility()
        except DbnslamError:
            table = self.average.groupby("estimator", sort=False)["nees"].mean().to_frame()
        return f"<p>{self!r}</p>" + table.to_html(float_format=lambda v: f"{v:.4g}")

    def failed_runs(self) -> pd.DataFrame:
        """One row per estimator and run that failed: ``estimator``, ``run``, ``seed`` (of
        :func:`dbnslam.datasets.simulate`, to rerun it), that run's average NEES, ``kind`` and
        ``reason``.  A run fails when its batch optimum failed its check (``kind`` ``"reference
        check"``: counted, and its numbers kept in the averages, :meth:`dbnslam.graph.
        SmootherResult.reference_check`), when the estimator raised (``"raised"``;
        ``traceback`` holds where), or when the whole run gave nothing: its worker exited or was
        killed (``"died"``), it ran past the timeout (``"timeout"``) or the executor cancelled
        it (``"cancelled"``).  Those are NaN and left out of every average; all are counted
        in :meth:`credibility` (``failed_runs``, and ``runs_used`` the runs behind its numbers),
        never averaged silently."""
        rows = []
        held = self.held_runs
        for name, ok in (self.reference_ok or {}).items():
            for i in np.flatnonzero(ok == 0):
                anees = float(np.nanmean(self.nees[name][i, 1:]))
                reason = "the batch optimum failed its check"
                run = int(held[i])
                rows.append(
                    {"estimator": name, "run": run, "seed": run_seed(self.seed, run)}
                    | {"anees": anees}
                    | {"kind": "reference check", "reason": reason, "traceback": ""}
                )
        for name, runs in (self.failures or {}).items():
            for i, why in sorted(runs.items()):
                rows.append(
                    {"estimator": name, "run": int(i), "seed": run_seed(self.seed, i)}
                    | {"anees": np.nan}
                    | {"kind": why.get("kind", "raised"), "reason": why["error"]}
                    | {"traceback": why["traceback"]}
                )
        columns = ["estimator", "run", "seed", "anees", "kind", "reason", "traceback"]
        return pd.DataFrame(rows, columns=columns)

    def _failed_count(self, name: str) -> int:
        """How many runs of ``name`` failed (its reference check, or it raised)."""
        count = 0
        if self.reference_ok is not None and name in self.reference_ok:
            count += int(np.sum(self.reference_ok[name] == 0))
        return count + len((self.failures or {}).get(name, {}))

    def per_run(self, skip_first: bool = True) -> pd.DataFrame:
        """One row per estimator and run: ``run``, ``seed``, the run's average pose NEES over
        its steps (``anees``) and the share of its steps whose NEES is outside the one-step
        chi-square band (3 dof) - the distribution behind the average, heavy-tailed when a few
        runs diverge."""
        lo, hi = metrics.chi2_band(3, 1, self.confidence)
        seeds, first = seeds_of(self.seed, self.held_runs), 1 if skip_first else 0
        frames = []
        for name, values in self.nees.items():
            v = values[:, first:]
            covered = np.isfinite(v).sum(axis=1)  # an estimate may cover some steps only
            with np.errstate(invalid="ignore", divide="ignore"):
                outside = ((v < lo) | (v > hi)).sum(axis=1) / covered
            anees = np.full(self.runs, np.nan)  # NaN for a failed run (covers no step)
            anees[covered > 0] = np.nanmean(v[covered > 0], axis=1)
            frames.append(
                pd.DataFrame(
                    {
                        "estimator": name,
                        "run": self.held_runs,
                        "seed": seeds,
                        "anees": anees,
                        "share_outside": outside,
                    }
                )
            )
        return pd.concat(frames, ignore_index=True)

    def run_quantiles(self, worst: int = 3) -> pd.DataFrame:
        """Per estimator: the runs' average NEES at quantiles 0, 0.25, 0.5, 0.75, 0.95, 1 and
        the seeds of the ``worst`` runs (highest average NEES), so a heavy tail is seen."""
        runs = self.per_run()
        rows = []
        for name, g in runs.groupby("estimator", sort=False):
            q = g["anees"].quantile([0.0, 0.25, 0.5, 0.75, 0.95, 1.0]).to_numpy()
            top = g.nlargest(worst, "anees")
            rows.append(
                {
                    "estimator": name,
                    "runs": len(g),
                    "min": q[0],
                    "q25": q[1],
                    "median": q[2],
                    "q75": q[3],
                    "q95": q[4],
                    "max": q[5],
                    "worst_seeds": " ".join(str(s) for s in top["seed"]),
                }
            )
        return pd.DataFrame(rows).set_index("estimator")

    def association_rates(self) -> pd.DataFrame:
        """Per estimator with an association log: the share of all measurements over the runs
        with each outcome (:data:`~dbnslam.compare.association.OUTCOMES`), the association
        error rate (wrong, spurious new, missed over the measurements that are not rejected
        clutter) with its 95 % Wilson interval (binomial: it treats the measurements as
        independent trials), and the runs with at least one error."""
        if self.association is None:
            raise CompareError("this Monte Carlo result holds no association counts")
        rows = []
        for name, counts in self.association.items():
            if not np.all(np.isfinite(counts)):
                continue
            total = counts.sum(axis=0)
            row = {"estimator": name, "runs": self.runs, "measurements": int(total.sum())}
            for k, outcome in enumerate(OUTCOMES):
                row[f"da_{outcome}"] = total[k] / total.sum() if total.sum() else np.nan
            errors = int(sum(total[OUTCOMES.index(e)] for e in ERRORS))
            decided = int(total.sum() - total[OUTCOMES.index("clutter_rejected")])
            row["da_error_rate"] = errors / decided if decided else np.nan
            if decided:
                ci = stats.binomtest(errors, decided).proportion_ci(0.95, method="wilson")
                row["da_error_lo"], row["da_error_hi"] = ci.low, ci.high
            per_run = counts[:, [OUTCOMES.index(e) for e in ERRORS]].sum(axis=1)
            row["runs_with_errors"] = int(np.sum(per_run > 0))
            rows.append(row)
        return pd.DataFrame(rows).set_index("estimator") if rows else pd.DataFrame()

    def verdicts(self) -> pd.DataFrame:
        """Per estimator: ``verdict`` and ``reason`` from the per-step ANEES (every step,
        Bonferroni) and the map block NEES over the runs (:func:`~dbnslam.compare.verdict.
        monte_carlo_verdict`; at most 2 % false alarms for a consistent estimator), and the NCI
        a credible estimator scores for this many runs (``nci_consistent``, its 99 % quantile
        ``nci_consistent_hi``), beside the estimator's own ``nci``."""
        expected, high = nci_under_consistency(self.runs) if self.runs > 3 else (np.nan, np.nan)
        cred = self.credibility() if self.errors is not None and self.runs > 3 else None
        rows = []
        for name, nees in self.nees.items():
            ran = self.ran(name)
            maps = None if self.maps is None else self.maps[name][ran]
            verdict, reason = monte_carlo_verdict(nees[ran], maps)
            rows.append(
                {
                    "estimator": name,
                    "verdict": verdict,
                    "reason": reason,
                    "nci": np.nan if cred is None else cred.loc[name, "nci"],
                    "nci_consistent": expected,
                    "nci_consistent_hi": high,
                }
            )
        return pd.DataFrame(rows).set_index("estimator")

    def map_credibility(self) -> pd.DataFrame:
        """Per estimator, over the runs: the average landmark NEES (2 dof each) and the average
        NEES of the final map block (last pose and every matched landmark, ``dof = 3 + 2L``;
        ``map_dof`` its mean over the runs, which may match different numbers of landmarks),
        each with the two-sided chi-square band of that average over ``runs`` runs (the map
        block's from the runs' total dof).  Landmarks are matched to the truth through the
        measurements they absorbed (:func:`~dbnslam.estimates.correspondence`)."""
        if self.maps is None:
            raise CompareError("this Monte Carlo result holds no map errors (made by hand?)")
        rows = []
        a = 1.0 - self.confidence
        for name, m in self.maps.items():
            finite = m[np.isfinite(m[:, 1]) & np.isfinite(m[:, 2])]
            lm_runs = int(np.isfinite(m[:, 0]).sum())  # the runs behind the landmark average
            lm_lo, lm_hi = (
                metrics.chi2_band(2, lm_runs, self.confidence) if lm_runs else (np.nan, np.nan)
            )
            # the runs' map blocks may differ in size (landmarks matched in each run): the sum
            # of their NEES is chi-square with the sum of their dof under consistency
            dof = float(finite[:, 2].mean()) if len(finite) else 0
            if dof:
                total = finite[:, 2].sum()
                lo, hi = stats.chi2.ppf([a / 2, 1 - a / 2], total) / len(finite)
            else:
                lo = hi = np.nan
            rows.append(
                {
                    "estimator": name,
                    "landmark_anees": float(np.nanmean(m[:, 0])),
                    "landmark_lo": lm_lo,
                    "landmark_hi": lm_hi,
                    "map_anees": float(np.nanmean(m[:, 1])),
                    "map_dof": round(dof, 2),
                    "map_lo": lo,
                    "map_hi": hi,
                }
            )
        return pd.DataFrame(rows).set_index("estimator")

    def efficiency(self, skip_first: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
        """``(per_step, overall)``: each estimator's mean squared position error against the
        unconditional information bound (the inverse of the runs' average information), per
        step and over the run (1 = efficient), and where its claimed covariance lies below the
        bound (:mod:`.efficiency`)."""
        if self.information_sums("filtering") is None:
            raise CompareError(
                f"monte_carlo {self.world}: no information bound for these runs (run "
                "monte_carlo(..., bound=True), the default; the bound exists for "
                "simulated worlds without clutter and with a relative-position or range-bearing "
                "sensor, dbnslam.bound, and is kept for worlds whose information over the run "
                "has at most 4 million entries)"
            )
        return efficiency_table(self, skip_first)

    def credibility(self, skip_first: bool = True) -> pd.DataFrame:
        """Per estimator: the average NEES over steps and runs, the share of steps outside the
        band, and Li & Zhao's non-credibility index and inclination indicator
        (:func:`~dbnslam.compare.metrics.credibility`, per step over the runs, averaged over
        the steps; step 0 skipped by default)."""
        if self.errors is None:
            raise CompareError("this Monte Carlo result holds no errors (made by hand?)")
        outside = self.outside(skip_first)
        rows = []
        for name, nees in self.nees.items():
            first = 1 if skip_first else 0
            ran = self.ran(name)
            e, rho = self.errors[name][ran, first:], nees[ran, first:]  # rho_i: the run's NEES
            values = [
                metrics.credibility(e[:, k], rho=rho[:, k])
                for k in range(e.shape[1])
                if len(e) > 3 and np.all(np.isfinite(e[:, k])) and np.all(np.isfinite(rho[:, k]))
            ]
            nci, inc = np.mean(values, axis=0) if values else (np.nan, np.nan)
            used = int(ran.sum())  # the band is that of the runs behind the average
            lo, hi = self.band_of(name)
            rows.append(
                {
                    "estimator": name,
                    "runs": self.runs,
                    "runs_used": used,
                    "anees": float(np.nanmean(nees[:, first:])),
                    "anees_lo": lo,
                    "anees_hi": hi,
                    "frac_outside": outside[name],
                    "nci": float(nci),
                    "inclination": float(inc),
                    "pos_rmse": float(np.sqrt(np.nanmean(np.sum(e[..., :2] ** 2, axis=-1)))),
                    "heading_rmse": float(np.sqrt(np.nanmean(e[..., 2] ** 2))),
                    "runtime_s": float(np.mean(self.seconds[name]))
                    if self.seconds is not None
                    else np.nan,
                    "failed_runs": self._failed_count(name),
                }
            )
        return pd.DataFrame(rows).set_index("estimator")

    def claimed_mean(self, name: str) -> np.ndarray:
        """``(K + 1, 3, 3)``: estimator ``name``'s claimed pose covariance averaged over the
        runs it ran (NaN at a step some run does not cover): from ``covs`` where every run's is
        kept (``keep_runs=True``), else from its sums (:mod:`.information_sums`)."""
        if self.covs is not None:
            return self.covs[name][self.ran(name)].mean(axis=0)
        units = list(self.cov_sums[name].units())
        total = units[0][0].copy()
        for S, _ in units[1:]:  # in run order, as the sums were made
            total += S
        return total / sum(len(r) for _, r in units)

    def band_of(self, name: str) -> tuple[float, float]:
        """The two-sided band of the average pose NEES (3 dof) over the runs estimator ``name``
        ran in (:meth:`ran`): ``band`` itself when none failed, wider when some gave nothing;
        ``(nan, nan)`` when none ran."""
        used = int(self.ran(name).sum())
        if used == self.runs:
            return self.band
        return metrics.chi2_band(3, used, self.confidence) if used else (np.nan, np.nan)

    def runs_phrase(self) -> str:
        """``"50 runs"``, or ``"50 runs (ekf gave nothing in 2)"`` when some estimators' runs
        failed without a result, for titles and captions: the band drawn is that of all
        ``runs``; those estimators' averages are over fewer (:meth:`band_of`)."""
        short = {n: self.runs - int(self.ran(n).sum()) for n in self.nees}
        short = {n: k for n, k in short.items() if k}
        if not short:
            return f"{self.runs} runs"
        said = ", ".join(f"{n} gave nothing in {k}" for n, k in short.items())
        return f"{self.runs} runs ({said})"

    def ran(self, name: str) -> np.ndarray:
        """``(runs,)`` whether estimator ``name`` ran in each run (did not raise)."""
        failed = np.array(list((self.failures or {}).get(name, {})), dtype=int)
        return ~np.isin(self.held_runs, failed)

    @property
    def average(self) -> pd.DataFrame:
        frames = []
        for name, values in self.nees.items():
            mean = _run_mean(values)
            lo, hi = self.band_of(name)
            frames.append(
                pd.DataFrame(
                    {
                        "estimator": name,
                        "step": np.arange(len(mean)),
                        "nees": mean,
                        "lo": lo,
                        "hi": hi,
                    }
                )
            )
        return pd.concat(frames, ignore_index=True)

    def outside(self, skip_first: bool = True) -> dict[str, float]:
        """Share of steps whose average NEES is outside the band, per estimator (step 0, where
        the prior can be exact, is skipped by default)."""
        out = {}
        for name, values in self.nees.items():
            m = _run_mean(values)[1 if skip_first else 0 :]
            m = m[np.isfinite(m)]
            lo, hi = self.band_of(name)
            out[name] = float(np.mean((m < lo) | (m > hi))) if m.size else np.nan
        return out
