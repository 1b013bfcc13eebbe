"""One Monte Carlo experiment split into shards: which runs a shard holds, the fingerprint that
says which experiment they are of, and the collection of runs as they finish into fixed-size
arrays and sums (no run's result is kept once it is taken in).

Run ``r`` of an experiment is seeded by the ``r``-th child of ``SeedSequence(seed)`` whatever
else runs, so a shard's runs are exactly the whole call's (:func:`run_seed`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from importlib import metadata

import numpy as np

from .association import OUTCOMES
from .builtins import CompareError
from .information_sums import InformationSums
from .montecarlo_run import BOUND, DISTRIBUTIONS, FAILURES, SMOOTHING

__all__ = ["Collected", "fingerprint", "run_ids_of", "run_seed", "seeds_of"]


def run_seed(seed: int, run: int) -> int:
    """The simulation seed of run ``run`` of an experiment with master seed ``seed``: the
    ``run``-th child of ``numpy.random.SeedSequence(seed)`` (what ``spawn`` makes)."""
    return int(np.random.SeedSequence(seed, spawn_key=(int(run),)).generate_state(1)[0])


def seeds_of(seed: int, runs) -> list[int]:
    return [run_seed(seed, r) for r in runs]


def run_ids_of(runs: int, shard=None, run_range=None, where: str = "monte_carlo") -> np.ndarray:
    """The run numbers ``(n,)`` a call holds: all ``runs``, shard ``i`` of ``S`` (``shard=(i,
    S)``, 0-based, split where the information's blocks split when ``S`` is at most their
    number, :mod:`.information_sums`), or ``run_range`` (a ``range`` of run numbers)."""
    if shard is not None and run_range is not None:
        raise CompareError(f"{where}: give shard or run_range, not both")
    if run_range is not None:
        if not isinstance(run_range, range) or run_range.step != 1:
            raise CompareError(f"{where}: run_range must be a range(a, b), got {run_range!r}")
        if not (0 <= run_range.start < run_range.stop <= runs):
            raise CompareError(
                f"{where}: run_range {run_range.start}-{run_range.stop - 1} is not within the "
                f"experiment's runs 0-{runs - 1}"
            )
        return np.arange(run_range.start, run_range.stop)
    if shard is None:
        return np.arange(runs)
    try:
        i, count = (int(v) for v in shard)
        if (i, count) != tuple(shard):
            raise ValueError
    except (TypeError, ValueError):
        raise CompareError(
            f"{where}: shard must be (i, S), two whole numbers, got {shard!r}"
        ) from None
    if not (count >= 1 and 0 <= i < count):
        raise CompareError(f"{where}: shard {shard!r}: need S >= 1 and 0 <= i < S")
    if count > runs:
        raise CompareError(f"{where}: {count} shards of {runs} runs: at most one shard a run")
    block = InformationSums(runs).block_runs
    blocks = -(-runs // block)
    if count <= blocks:  # whole blocks to each shard: no loose runs at the edges
        mine = np.array_split(np.arange(blocks), count)[i]
        return np.arange(mine[0] * block, min((mine[-1] + 1) * block, runs))
    return np.array_split(np.arange(runs), count)[i]


def _version() -> str:
    try:
        return metadata.version("dbnslam")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
        return "0+unknown"


def _jsonable(value):
    return json.loads(json.dumps(value, sort_keys=True, default=repr))


def fingerprint(
    world: str,
    world_options: Mapping,
    estimators: tuple,
    external: Mapping,
    options: Mapping,
    seed: int,
    runs: int,
    confidence: float,
    bound: bool,
    keep_runs: bool,
    engine: str = "auto",
) -> dict:
    """What makes two shards runs of one experiment: every input that changes a run's numbers,
    and the toolkit's version; ``digest`` its SHA-256."""
    parts = {
        "world": world,
        "world_options": _jsonable(dict(world_options)),
        "estimators": list(estimators),
        "external": {
            n: f"{getattr(f, '__module__', '?')}:{getattr(f, '__qualname__', type(f).__name__)}"
            for n, f in external.items()
        },
        "options": {n: repr(o) for n, o in sorted(options.items())},
        "seed": int(seed),
        "runs": int(runs),
        "confidence": float(confidence),
        "bound": bool(bound),
        "keep_runs": bool(keep_runs),
        "engine": engine,
        "dbnslam": _version(),
    }
    text = json.dumps(parts, sort_keys=True)
    return {**parts, "digest": hashlib.sha256(text.encode("utf-8")).hexdigest()}


class Collected:
    """The runs of one call taken in as they finish (in any order): per-run arrays of the
    estimators' numbers (small: ``(n, K + 1)`` and the like), the information reduced to sums
    (``keep_runs``: also kept per run), the failures by run number."""

    def __init__(self, names, run_ids, num_poses, runs_total, bound, keep_runs):
        n, steps = len(run_ids), num_poses
        self.names, self.run_ids = tuple(names), np.asarray(run_ids)
        self.position = {int(r): i for i, r in enumerate(self.run_ids)}
        nan = np.nan
        self.nees = {k: np.full((n, steps), nan) for k in names}
        self.errors = {k: np.full((n, steps, 3), nan) for k in names}
        # the claimed covariances per run only when kept; else their sums (what is averaged)
        self.covs = {k: np.full((n, steps, 3, 3), nan) for k in names} if keep_runs else None
        self.cov_sums = {k: InformationSums(runs_total) for k in names}
        self.seconds = {k: np.full(n, nan) for k in names}
        self.maps = {k: np.full((n, 3), nan) for k in names}
        self.ok = {k: np.full(n, nan) for k in names}
        self.assoc = {k: np.full((n, len(OUTCOMES)), nan) for k in names}
        self.failures: dict = {k: {} for k in names}
        self.distributions: dict = {}
        self.lost: set[int] = set()
        self.bound, self.keep_runs = bound, keep_runs
        self.sums = {BOUND: InformationSums(runs_total), SMOOTHING: InformationSums(runs_total)}
        self.absent = {BOUND: not bound, SMOOTHING: not bound}  # a completed run had none
        self.seen = {BOUND: False, SMOOTHING: False}
        self.kept: dict = {BOUND: None, SMOOTHING: None}

    def take(self, index: int, result: dict, lost: bool) -> None:
        """Take in the result of the call's ``index``-th run (``lost``: it gave nothing)."""
        run = int(self.run_ids[index])
        for name in self.names:
            nees, errors, covs, seconds, maps, ok, assoc = result[name]
            self.nees[name][index], self.errors[name][index] = nees, errors
            self.seconds[name][index], self.maps[name][index] = seconds, maps
            self.ok[name][index], self.assoc[name][index] = ok, assoc
            if self.covs is not None:
                self.covs[name][index] = covs
            if name not in result[FAILURES]:  # the runs it failed are left out of its mean
                self.cov_sums[name].add(run, covs)
        for name, why in result[FAILURES].items():
            self.failures[name][run] = why
        self.distributions.update(result[DISTRIBUTIONS])
        if lost:
            self.lost.add(run)
            return
        for key in (BOUND, SMOOTHING):
            info = result[key]
            if info is None:
                self.absent[key] = True
                continue
            self.seen[key] = True
            if self.absent[key]:
                continue
            self.sums[key].add(run, info, bool(result[FAILURES]))
            if self.keep_runs:
                if self.kept[key] is None:
                    self.kept[key] = np.full((len(self.run_ids), *info.shape), np.nan)
                self.kept[key][index] = info

    def information(self, key: str):
        """``(per-run information or None, sums or None)`` under ``key``: ``None`` where the
        bound does not exist (a completed run had none, or no run had one)."""
        if self.absent[key] or not self.seen[key]:
            return None, None
        if self.keep_runs:
            return self.kept[key], None
        return None, self.sums[key]
