"""Monte Carlo consistency: average NEES per step over independent simulated runs.

Run ``i`` simulates the world with its own seed, spawned from the master seed by
``numpy.random.SeedSequence``, so the numbers depend only on ``seed`` and ``runs``: the same on
local processes, in one process, or on a Dask cluster (``executor=`` a
``dask.distributed.Client``).  The result and its tables: :mod:`.montecarlo_result`.
"""

from __future__ import annotations

import multiprocessing
import pickle
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .. import datasets, ekf
from ..errors import ReferenceWarning, RunWarning
from ..parallel import ExecutorError, TaskFailure, describe_executor, iter_tasks
from . import metrics
from .builtins import CompareError, check_options, plan
from .estimators import check_names
from .montecarlo_result import MonteCarloResult
from .montecarlo_run import BOUND, DISTRIBUTIONS, FAILURES, SMOOTHING, failed_entries, one_run
from .montecarlo_shards import Collected, fingerprint, run_ids_of, seeds_of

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
    engine: str = "auto"

    def __call__(self, seed: int) -> dict:
        return one_run(
            self.world, seed, self.estimators, self.world_options, self.external, self.options,
            self.bound, self.engine,
        )  # fmt: skip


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
    engine: str = "auto",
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
    ``engine``: the EKF variants' (:func:`dbnslam.ekf.run`): ``"auto"`` (default) runs them
    on the compiled kernels where their options have them (equal to the readable stages to
    1e-10, several times faster; compiled once per machine, before the first run), else on the
    readable stages; ``"readable"`` always on the readable stages.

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
    options = check_options(plan(estimators, sample, "monte_carlo"), options, "monte_carlo", sample)
    if engine not in ("auto", "readable"):
        raise CompareError(f"monte_carlo: engine must be 'auto' or 'readable', got {engine!r}")
    if engine == "auto" and any(n in ekf.VARIANTS for n in estimators):
        ekf.warm_up(progress)  # compiled here once, read from the cache by every worker
    work = _Run(world, estimators, world_options, external, options, bound, engine)
    print_ = fingerprint(
        world, world_options, estimators, external, options, seed, runs, confidence, bound,
        keep_runs, engine,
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
