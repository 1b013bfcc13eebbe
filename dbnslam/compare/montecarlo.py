"""Monte Carlo consistency: average NEES per step over independent simulated runs.

Run ``i`` simulates the world with its own seed, spawned from the master seed by
``numpy.random.SeedSequence``, so the numbers depend only on ``seed`` and ``runs``: the same on
local processes, in one process, or on a Dask cluster (``executor=`` a
``dask.distributed.Client``).
"""

from __future__ import annotations

import multiprocessing
import pickle
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from .. import datasets
from ..errors import DbnslamError, ReferenceWarning, RunWarning
from ..parallel import ExecutorError, TaskFailure, describe_executor, iter_tasks
from . import metrics
from .association import ERRORS, OUTCOMES
from .builtins import CompareError, check_options, plan
from .efficiency import efficiency_table
from .estimators import check_names
from .information_sums import InformationSums
from .montecarlo_files import load_result, merge_results, save_result
from .montecarlo_run import BOUND, DISTRIBUTIONS, FAILURES, SMOOTHING, failed_entries, one_run
from .montecarlo_shards import Collected, fingerprint, run_ids_of, run_seed, seeds_of
from .verdict import monte_carlo_verdict, nci_under_consistency

__all__ = ["MAX_RUNS", "MonteCarloResult", "monte_carlo", "run_seeds"]

#: The most runs one Monte Carlo call takes (its per-step arrays are held in memory).
MAX_RUNS = 100_000


def run_seeds(seed: int, runs: int) -> list[int]:
    """The per-run simulation seeds spawned from ``seed`` (run ``r``'s is
    :func:`~.montecarlo_shards.run_seed`, whatever shard it is run in)."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(runs)]


@dataclass(frozen=True)
class _Run:
    """One run's work, the same for every run but its seed: ``fn(seed)`` is
    :func:`~.montecarlo_run.one_run` of the world with that seed.  The local workers inherit it
    (the user's factories need not pickle there); another executor pickles it with each task."""

    world: str
    estimators: tuple
    world_options: dict
    external: dict
    options: dict
    bound: bool

    def __call__(self, seed: int) -> dict:
        return one_run(
            self.world, seed, self.estimators, self.world_options, self.external, self.options,
            self.bound,
        )  # fmt: skip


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


def monte_carlo(
    world: str = "esde",
    runs: int = 50,
    seed: int = 0,
    estimators: Sequence[str] = ("ekf", "isam2"),
    executor=None,
    confidence: float = 0.95,
    *,
    external: Mapping[str, Callable] | None = None,
    options: Mapping | None = None,
    progress: bool | None = None,
    description: str | None = None,
    bound: bool = True,
    timeout: float | None = None,
    shard: tuple[int, int] | None = None,
    run_range: range | None = None,
    keep_runs: bool = False,
    workers: int | None = None,
    **world_options,
) -> MonteCarloResult:
    """Average pose NEES per step over ``runs`` simulations of ``world``.

    ``estimators`` are built-in names (:data:`~dbnslam.compare.ESTIMATORS`; the smoothers'
    per-step filtering distributions, the one a filter claims to track; ``batch``'s smoothed
    one).  ``external`` maps names to factories: callables that take the simulated
    :class:`~dbnslam.datasets.Dataset` and return an :class:`~dbnslam.estimates.Estimate`,
    called once per run, so the user's own filter gets the same band.  ``options`` are the
    built-in estimators' options objects, ``{name: EKFOptions | ISAM2Params | ...}``, as in
    :func:`~dbnslam.compare.compare`; every run runs the estimators exactly as ``compare`` does
    (batch from the EKF's estimate, the smoothers replaying the EKF's association when the
    world has no landmark ids).  ``executor`` is ``None`` (local processes, which inherit the
    factories: they need not pickle), ``"serial"``, or any executor
    (:func:`dbnslam.parallel.describe_executor`: a ``concurrent.futures.Executor``, a Dask
    ``distributed.Client``, a submitit executor, anything with ``submit``), to which the
    factories are sent pickled (define them at module level).  ``world_options`` go
    to :func:`dbnslam.datasets.simulate`.  ``progress``: one bar over the runs on stderr,
    counting each as it finishes (default: as the output can show it, :mod:`dbnslam.progress`);
    ``description`` its label.
    ``bound``: also compute each run's information bound (:mod:`dbnslam.bound`, about a third
    of an EKF run), which :meth:`MonteCarloResult.efficiency` needs.  ``timeout``: seconds a run
    may take on local processes (beyond it its worker is ended), or without any run finishing
    on another executor; ``None`` (the default) waits as long as it takes.  A run whose worker
    dies (``sys.exit``, ``os._exit``, a kill), that times out, or in which an estimator raises is
    a failed run (:meth:`MonteCarloResult.failed_runs`, with its seed and the reason); the other
    runs finish.  Interrupted (Ctrl-C, SIGTERM), it stops every worker at once and re-raises.
    ``workers``: how many local processes (default: one per core; local processes only).

    **One experiment in shards.**  ``shard=(i, S)`` runs only the ``i``-th of ``S`` shares of
    the ``runs`` (0-based), ``run_range=range(a, b)`` only those runs (a failed run rerun alone:
    ``range(47, 48)``); each run is seeded as in the whole call, so
    :meth:`MonteCarloResult.merge` of the shards (saved with :meth:`~MonteCarloResult.save`)
    equals one call with every run, bit for bit.  **Memory.**  Each run's result is taken in as
    it finishes and dropped: the per-step numbers are kept per run (about 6 kB per estimator and
    run on esde), the bound's information reduced to at most
    :data:`~.information_sums.MAX_BLOCKS` sums (:mod:`.information_sums`: 3.5 MB a run on esde
    is not kept) unless ``keep_runs=True`` (``bound_information`` then holds every run's).
    """
    estimators, external = check_names(estimators, external, "monte_carlo")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise CompareError(f"monte_carlo: seed must be a whole number >= 0, got {seed!r}")
    if not isinstance(runs, int | np.integer) or isinstance(runs, bool) or runs < 1:
        raise CompareError(f"monte_carlo: runs must be an integer >= 1, got {runs!r}")
    if runs > MAX_RUNS:
        raise CompareError(
            f"monte_carlo: {runs} runs is more than {MAX_RUNS}; split the work into several calls"
        )
    if not (isinstance(confidence, float | int) and 0.0 < confidence < 1.0):
        raise CompareError(f"monte_carlo: confidence must be in (0, 1), got {confidence!r}")
    run_ids = run_ids_of(int(runs), shard, run_range)
    for name, factory in external.items():
        if not callable(factory):
            raise CompareError(
                f"monte_carlo: external {name!r} must be a callable Dataset -> Estimate "
                f"(called once per simulated run), not {type(factory).__name__}"
            )
    sample = datasets.simulate(world, noise=False, **world_options)  # fail fast on bad options
    options = check_options(plan(estimators, sample, "monte_carlo"), options, "monte_carlo")
    work = _Run(world, estimators, world_options, external, options, bound)
    print_ = fingerprint(
        world, world_options, estimators, external, options, seed, runs, confidence, bound,
        keep_runs,
    )  # fmt: skip
    tasks = seeds_of(seed, run_ids)
    try:
        kind = describe_executor(executor)
    except ExecutorError as exc:
        raise CompareError(f"monte_carlo: {exc}") from None
    if kind not in ("serial", "local") or multiprocessing.get_start_method() != "fork":
        _check_picklable(external)  # sent to the workers, not inherited by them
    held = len(run_ids)
    share = "" if held == runs else f" (runs {run_ids[0]}-{run_ids[-1]} of {runs})"
    label = description or (
        f"monte_carlo {world}: {held} runs{share} of {len(estimators) + len(external)} estimators"
    )
    # interrupted (Ctrl-C, SIGTERM), the runs stop at once and no worker is left behind; a run
    # whose worker died or ran past the timeout fails for every estimator.  Each run is taken in
    # as it finishes and dropped (memory that does not grow with the runs' information)
    names = (*estimators, *external)
    got = Collected(names, run_ids, sample.num_poses, int(runs), bound, keep_runs)
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise CompareError(f"monte_carlo: workers must be a whole number >= 1, got {workers!r}")
    for i, r in iter_tasks(work, tasks, executor, progress, label, timeout, workers):
        lost = isinstance(r, TaskFailure)
        got.take(i, _failed_run(r, names, sample.num_poses) if lost else r, lost)
    mc = _result(world, runs, seed, confidence, got, sample.known_association, print_)
    _warn_failures(mc)
    return mc


def _result(world, runs, seed, confidence, got: Collected, known, print_) -> MonteCarloResult:
    """The result of the runs ``got`` took in."""
    bound_runs, bound_sums = got.information(BOUND)
    smooth_runs, smooth_sums = got.information(SMOOTHING)
    held = len(got.run_ids)
    full = held == runs and bool(np.all(got.run_ids == np.arange(runs)))
    return MonteCarloResult(
        world,
        held,
        seed,
        confidence,
        got.nees,
        metrics.chi2_band(3, held, confidence),
        got.errors,
        got.covs,
        got.seconds,
        got.maps,
        got.ok,
        got.assoc,
        known,
        bound_runs,
        {name: runs for name, runs in got.failures.items() if runs},
        got.distributions,
        smooth_runs,
        run_ids=None if full else got.run_ids,
        runs_total=int(runs),
        bound_sums=bound_sums,
        smoothing_sums=smooth_sums,
        fingerprint=print_,
        lost_runs=frozenset(got.lost),
        cov_sums=None if got.covs is not None else got.cov_sums,
    )


def _warn_failures(mc: MonteCarloResult) -> None:
    """One warning per estimator whose batch optimum failed its check, and one per estimator
    that failed runs (its first failure's reason and traceback)."""
    failed, runs = mc.failed_runs(), mc.runs
    checked = failed[failed["kind"] == "reference check"]
    for name, g in checked.groupby("estimator", sort=False):
        warnings.warn(
            f"monte_carlo: {name}: the batch optimum failed its check in {len(g)} of {runs} "
            f"runs (seeds {', '.join(map(str, g['seed']))}); counted in failed_runs, and its "
            "averages include them",
            ReferenceWarning,
            stacklevel=3,
        )
    for name, g in failed[failed["kind"] != "reference check"].groupby("estimator", sort=False):
        first = g.iloc[0]
        message = (
            f"monte_carlo: {name} failed in {len(g)} of {runs} runs, first in run "
            f"{first['run']} (seed {first['seed']}): {first['reason']}; those runs are counted "
            "in failed_runs and left out of its averages"
        )
        warnings.warn(RunWarning(message, first["traceback"]), stacklevel=3)


def _failed_run(failure: TaskFailure, names, num_poses: int) -> dict:
    """The result of a run that gave none (its worker died, it timed out, or the run itself
    raised outside any estimator): every estimator failed it, for that reason."""
    why = {"error": failure.reason, "traceback": failure.traceback, "kind": failure.kind}
    out = {name: failed_entries(num_poses) for name in names}
    out[BOUND] = out[SMOOTHING] = None
    out[FAILURES] = dict.fromkeys(names, why)
    out[DISTRIBUTIONS] = {}
    return out


def _check_picklable(external: dict) -> None:
    for name, factory in external.items():
        try:
            pickle.dumps(factory)
        except Exception as exc:  # noqa: BLE001 - any pickling failure means the same thing
            raise CompareError(
                f"monte_carlo: external {name!r} cannot be sent to worker processes ({exc}); "
                "define it at module level, or pass executor='serial' or a Dask Client"
            ) from None
