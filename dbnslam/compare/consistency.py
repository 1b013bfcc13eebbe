"""The consistency lab: Monte Carlo credibility of several estimators, optionally swept over a
noise parameter, as one tidy table, the NEES-over-time figure and the "phase diagram".

>>> import dbnslam as ds
>>> lab = ds.compare.consistency("esde", runs=4, estimators=("ekf", "fej-ekf"),
...                              sensor="range-bearing")  # doctest: +SKIP
>>> lab.table[["estimator", "anees", "frac_outside", "inclination"]]  # doctest: +SKIP

Each grid point is one :func:`~dbnslam.compare.monte_carlo` call (local processes by default, a
Dask ``distributed.Client`` or any executor when given), so a sweep runs unchanged on a cluster.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from .. import datasets, models
from ..datasets.textio import parse_float
from ..ekf import VARIANTS
from ..errors import DbnslamError
from ..plotting import legend_on_axes
from ..text import figure_label
from .builtins import OPTION_TYPES, CompareError, options_from_text
from .figures import estimate_colors, plot_nees_on_axes
from .montecarlo import monte_carlo
from .montecarlo_result import MonteCarloResult, _run_mean

__all__ = ["COLUMNS", "SWEEPS", "ConsistencyResult", "consistency", "parse_sweep"]

#: The columns of :attr:`ConsistencyResult.table` (``consistency.csv``), after the sweep's.
COLUMNS = (
    "estimator",
    "runs",
    "runs_used",
    "anees",
    "anees_lo",
    "anees_hi",
    "frac_outside",
    "nci",
    "inclination",
    "pos_rmse",
    "heading_rmse",
    "runtime_s",
    "failed_runs",
    "nci_consistent",
    "verdict",
    "reason",
)

#: Columns added when estimators associate their measurements (:meth:`MonteCarloResult.
#: association_rates`): the share of measurements associated wrongly, with its 95 % band.
ASSOCIATION_COLUMNS = ("da_error_rate", "da_error_lo", "da_error_hi", "runs_with_errors")

#: Sweepable parameters: name -> (unit, what it sets).
SWEEPS = {
    "heading-sigma": ("deg per step", "the heading component of the odometry noise"),
    "range-sigma": ("m", "the range component of a range-bearing or range sensor's noise"),
}


def parse_sweep(text: str) -> tuple[str, list]:
    """``"heading-sigma=1,2,5"`` as ``("heading-sigma", [1.0, 2.0, 5.0])``; an estimator's
    option, ``"isam2.relinearize_threshold=0.1,0.01"``, as ``("isam2.relinearize_threshold",
    [0.1, 0.01])``, each value read by the option's type (``isam2.converge=false,true``)."""
    name, sep, values = text.partition("=")
    name = name.strip()
    texts = [v.strip() for v in values.split(",") if v.strip()]
    if not sep or (name not in SWEEPS and "." not in name):
        raise CompareError(
            f"sweep {text!r}: expected NAME=V1,V2,... with NAME one of {', '.join(SWEEPS)} or "
            "an estimator's option ESTIMATOR.FIELD (e.g. isam2.relinearize_threshold)"
        )
    if not texts:
        raise CompareError(f"sweep {text!r}: empty grid")
    if len(set(texts)) != len(texts):
        raise CompareError(f"sweep {text!r}: a value is given twice")
    if "." in name:  # an estimator's option: typed and checked by its options object
        grid = [_option_value(name, v, text) for v in texts]
    else:
        grid = [parse_float(v) for v in texts]
        if any(v is None for v in grid):
            raise CompareError(
                f"sweep {text!r}: the values must be numbers (plain decimal or scientific)"
            )
        if any(v <= 0 for v in grid):
            raise CompareError(f"sweep {text!r}: the values must be positive")
    if len(set(map(repr, grid))) != len(grid):  # 1 and 1.0, 2 and 02: one value twice
        raise CompareError(f"sweep {text!r}: a value is given twice")
    return name, grid


def _option_value(path: str, value: str, whole: str):
    """``value`` as the option ``path`` (``ESTIMATOR.FIELD``) reads it."""
    estimator, _, field = path.rpartition(".")
    options = options_from_text([f"{path}={value}"], where=f"sweep {whole!r}")
    return getattr(options[estimator], field)


def options_with(options: Mapping | None, path: str, value) -> dict:
    """``options`` with the option ``path`` (``ESTIMATOR.FIELD``) set to ``value``: the
    estimator's given options object (else its default) with that field replaced."""
    estimator, _, field = path.rpartition(".")
    out = dict(options or {})
    base = out.get(estimator)
    if base is None:
        base = VARIANTS[estimator] if estimator in VARIANTS else OPTION_TYPES[estimator]()
    try:
        out[estimator] = replace(base, **{field: value})
    except DbnslamError as exc:
        raise CompareError(f"sweep {path}={value!r}: {exc}") from None
    return out


def _options_at(world: str, options: dict, name: str, value: float) -> dict:
    """The simulation options with sweep parameter ``name`` set to ``value``."""
    base = datasets.simulate(world, noise=False, **options).metadata["parameters"]
    if name == "heading-sigma":
        sigma = list(base["odometry_sigma"])
        sigma[2] = math.radians(value)
        return {**options, "odometry_sigma": tuple(sigma)}
    sensor = models.sensor_model(base["sensor"])
    if (at := sensor.component("range")) is None:
        raise CompareError(
            f"sweep range-sigma: world {world!r} with the {sensor.kind} sensor has no range"
        )
    sigma = list(base["measurement_sigma"])
    sigma[at] = value  # [bearing, range] or [range]
    return {**options, "measurement_sigma": tuple(sigma)}


@dataclass(frozen=True, eq=False)
class ConsistencyResult:
    """``table``: one row per estimator (and sweep value), :data:`COLUMNS`; ``results``: the
    :class:`MonteCarloResult` of each grid point (``{value: result}``, key ``None`` without a
    sweep); ``sweep``: the parameter's name or ``None``; ``errors``: ``{value: why}`` for the
    grid points that failed as a whole (their rows carry the ``error`` column and nothing
    else; the other points are complete)."""

    world: str
    table: pd.DataFrame
    results: dict
    sweep: str | None
    errors: dict = field(default_factory=dict)
    # where the runs came from, when not from one call (said in the report)
    origin: str = ""

    @classmethod
    def of_monte_carlo(cls, mc: MonteCarloResult, origin: str = "") -> ConsistencyResult:
        """The lab of one Monte Carlo result (no sweep): a merged set of shards
        (:meth:`MonteCarloResult.merge`) written as a consistency report; ``origin`` says
        where its runs came from (``"merged from 20 shards"``)."""
        table = _ordered([point_table(mc)], None, {})
        return cls(mc.world, table, {None: mc}, None, origin=origin)

    @property
    def map_table(self) -> pd.DataFrame:
        """Per estimator (and sweep value): average landmark NEES and map-block NEES with
        their bands (:meth:`MonteCarloResult.map_credibility`)."""
        return self._per_point(MonteCarloResult.map_credibility)

    @property
    def run_table(self) -> pd.DataFrame:
        """Per estimator (and sweep value): the distribution of the runs' average NEES
        (quantiles, and the seeds of the worst runs; :meth:`MonteCarloResult.run_quantiles`)."""
        return self._per_point(MonteCarloResult.run_quantiles)

    def _per_point(self, table) -> pd.DataFrame:
        """``table(mc)`` of every grid point, stacked, with the swept value as first column."""
        frames = []
        for value, mc in self.results.items():
            frame = table(mc).reset_index()
            if self.sweep is not None:
                frame.insert(0, self.sweep, value)
            frames.append(frame)
        return pd.concat(frames, ignore_index=True)

    def phase_diagram(self, resamples: int = 200, seed: int = 0) -> pd.DataFrame:
        """Per estimator and sweep value: the share of steps outside the band, with its Monte
        Carlo error (the standard deviation over ``resamples`` bootstrap resamples of the
        runs)."""
        rng = np.random.default_rng(seed)
        rows = []
        for value, mc in self.results.items():
            for name, nees in mc.nees.items():
                shares, ran = [], np.flatnonzero(mc.ran(name))
                lo, hi = mc.band_of(name)
                for _ in range(resamples if len(ran) else 0):
                    pick = ran[rng.integers(0, len(ran), len(ran))]  # the runs it ran in
                    m = _run_mean(nees[pick, 1:])
                    shares.append(np.mean((m < lo) | (m > hi)))
                rows.append(
                    {
                        "estimator": name,
                        self.sweep or "value": value,
                        "frac_outside": mc.outside()[name],
                        "frac_outside_se": float(np.std(shares)) if shares else np.nan,
                    }
                )
        return pd.DataFrame(rows)

    def figures(self) -> dict:
        """``{"nees": ..., "phase_diagram": ...}`` (the second only with a sweep)."""
        first = next(iter(self.results))
        mc: MonteCarloResult = self.results[first]
        fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
        avg = {n: _run_mean(v) for n, v in mc.nees.items()}
        plot_nees_on_axes(ax, np.arange(mc.nees[next(iter(mc.nees))].shape[1]), avg, runs=mc.runs)
        unit = SWEEPS[self.sweep][0] if self.sweep in SWEEPS else ""
        at = "" if self.sweep is None else f", {self.sweep} = {first} {unit}".rstrip()
        ax.set_title(
            f"{figure_label(self.world)}: average pose NEES over "
            f"{figure_label(mc.runs_phrase(), 80)}{at}",
            fontsize="small",
        )
        figs = {"nees": fig}
        if self.sweep is not None:
            phase = self.phase_diagram()
            fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
            colors = estimate_colors(dict.fromkeys(phase["estimator"]))
            numeric = all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in self.results
            )
            where = {v: i for i, v in enumerate(self.results)}  # categories: in grid order
            for name, rows in phase.groupby("estimator", sort=False):
                x = rows[self.sweep] if numeric else rows[self.sweep].map(where)
                ax.errorbar(
                    x,
                    rows["frac_outside"],
                    yerr=rows["frac_outside_se"],
                    marker="o",
                    capsize=3,
                    color=colors[name],
                    label=figure_label(name),
                )
            if numeric and all(v > 0 for v in self.results):
                ax.set_xscale("log")
            if not numeric:
                ax.set_xticks(range(len(where)), [str(v) for v in where])
            ax.set_xlabel(f"{self.sweep} [{unit}]" if unit else self.sweep)
            ax.set_ylabel("share of steps outside the band")
            ax.set_ylim(-0.03, 1.03)
            ax.set_title(
                f"{figure_label(self.world)}: consistency against {self.sweep} "
                f"({mc.runs} runs per point, {len(self.results)} points)",
                fontsize="small",
            )
            legend_on_axes(ax, fontsize="small")
            figs["phase_diagram"] = fig
        return figs


def consistency(
    world: str = "esde",
    runs: int = 50,
    seed: int = 0,
    estimators: Sequence[str] = ("ekf", "isam2"),
    executor=None,
    sweep: tuple[str, Sequence] | str | None = None,
    *,
    options: Mapping | None = None,
    external: Mapping | None = None,
    progress: bool | None = None,
    timeout: float | None = None,
    engine: str = "auto",
    **world_options,
) -> ConsistencyResult:
    """Monte Carlo credibility of ``estimators`` on ``world``, at each value of ``sweep`` when
    given; the same seeds at every grid point.

    ``world_options`` go to :func:`dbnslam.datasets.simulate`; ``options`` are the built-in
    estimators' options objects and ``external`` the user's own factories (``Dataset ->
    Estimate``), as in :func:`~dbnslam.compare.monte_carlo`.  ``sweep`` is ``(name, values)``
    or ``"name=v1,v2"``: a noise of the world (:data:`SWEEPS`) or one estimator's option,
    ``"ESTIMATOR.FIELD"`` (``"isam2.relinearize_threshold=0.1,0.01,0.001"``,
    ``"iekf.iterations=2,5"``), whose values replace that field of the estimator's options.
    The table's ``runtime_s`` is each estimator's mean time per run at each grid point.
    ``progress``: a bar over the runs of each grid point, labelled with the point (default:
    as the output can show it, :mod:`dbnslam.progress`).  ``timeout``: seconds one run may
    take on local processes (its worker is then ended and the run failed,
    :meth:`MonteCarloResult.failed_runs`), or without any run finishing on another executor;
    ``None`` (the default here; the command line's ``--timeout`` is 600 s) waits as long as
    it takes.  A run whose worker exits or is killed fails with its reason, whatever the
    timeout.  ``engine``: the EKF variants' (:func:`~dbnslam.compare.monte_carlo`'s: ``"auto"``,
    the compiled kernels where the options have them, or ``"readable"``)."""
    if isinstance(sweep, str):
        sweep = parse_sweep(sweep)
    if sweep is not None:
        name, values = sweep
        values = list(values)
        if not values:
            raise CompareError("consistency: empty sweep grid")
        if "." in name:
            estimator = name.rpartition(".")[0]
            if estimator not in estimators:
                raise CompareError(
                    f"consistency: sweep over {name!r}, but {estimator!r} is not among the "
                    f"estimators {list(estimators)}"
                )
            grid = [(v, world_options, options_with(options, name, v)) for v in values]
        elif name in SWEEPS:
            grid = [(v, _options_at(world, world_options, name, float(v)), options) for v in values]
        else:
            raise CompareError(
                f"consistency: unknown sweep {name!r}; choose from {list(SWEEPS)} or an "
                "estimator's option ESTIMATOR.FIELD"
            )
    else:
        name, grid = None, [(None, world_options, options)]
    results, frames, errors = {}, [], {}
    for i, (value, opts, estimator_options) in enumerate(grid):
        point = "" if name is None else f", {name}={value} ({i + 1}/{len(grid)})"
        try:
            mc = monte_carlo(
                world,
                runs,
                seed,
                estimators,
                executor,
                options=estimator_options,
                external=external,
                progress=progress,
                description=f"consistency {world}{point}",
                bound=False,  # the lab's tables do not use it; a third of an EKF run each
                timeout=timeout,
                engine=engine,
                **opts,
            )
        except DbnslamError as exc:  # this grid point fails; the others still run
            if name is None:
                raise
            errors[value] = f"{type(exc).__name__}: {exc}"
            frame = pd.DataFrame({"estimator": [*estimators, *(external or {})]})
            frame["error"] = errors[value]
            frame.insert(0, name, value)
            frames.append(frame)
            continue
        results[value] = mc
        frame = point_table(mc)
        if name is not None:
            frame.insert(0, name, value)
        frames.append(frame)
    if not results:
        raise CompareError(
            "consistency: every grid point failed: "
            + "; ".join(f"{name}={v}: {why}" for v, why in errors.items())
        )
    return ConsistencyResult(world, _ordered(frames, name, errors), results, name, errors)


def _ordered(frames, name, errors) -> pd.DataFrame:
    table = pd.concat(frames, ignore_index=True)
    extra = [c for c in ASSOCIATION_COLUMNS if c in table]
    order = ([name] if name else []) + list(COLUMNS) + extra + (["error"] if errors else [])
    return table.reindex(columns=order)


def point_table(mc: MonteCarloResult) -> pd.DataFrame:
    """One grid point's rows of the lab's table: the credibility, the verdicts and their
    reasons, and where the estimators associate, their error rates."""
    frame = mc.credibility().reset_index()
    verdicts = mc.verdicts()[["verdict", "reason", "nci_consistent"]].reset_index()
    frame = frame.merge(verdicts, on="estimator", how="left")
    rates = mc.association_rates()
    if len(rates) and not mc.known_association:  # who associates: error rate and band
        frame = frame.merge(
            rates[list(ASSOCIATION_COLUMNS)].reset_index(), on="estimator", how="left"
        )
    return frame
