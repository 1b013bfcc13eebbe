"""A Monte Carlo result on disk, and shards of one experiment merged into one result.

A ``.mc`` file is an NPZ archive (NumPy arrays, read with ``allow_pickle=False``: nothing in it
can run code) with a JSON header ``meta``: the format and version, the experiment's
fingerprint (:func:`~.montecarlo_shards.fingerprint`), the estimators, the runs held, the
failures with their reasons.  It is written under the toolkit's output rules
(:mod:`dbnslam.owned`: a user's file is never replaced).

:func:`merge_results` joins shards of one experiment: per-run arrays put in run order, the
information's sums joined (:mod:`.information_sums`), so the merged result equals one call with
the same runs bit for bit (each run's runtime aside, measured where it ran).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from ..outputs import read_regular
from ..owned import write_unit
from . import metrics
from .builtins import CompareError
from .information_sums import InformationSums

__all__ = ["FORMAT", "MAX_FILE_BYTES", "load_result", "merge_results", "save_result"]

#: The header's format name and version.
FORMAT, VERSION = "dbnslam-monte-carlo", 1
#: The largest ``.mc`` file read (a shard's sums and per-run numbers are far smaller).
MAX_FILE_BYTES = 8 << 30
_PER_RUN = ("nees", "errors", "covs", "seconds", "maps", "reference_ok", "association")
_INFO = (("bound_information", "bound_sums"), ("smoothing_information", "smoothing_sums"))


def save_result(mc, path, overwrite: bool = False) -> Path:
    """Write ``mc`` to ``path`` (module docstring); returns the path."""
    path = Path(path)
    names = list(mc.nees)
    arrays: dict[str, np.ndarray] = {"run_ids": mc.held_runs.astype(np.int64)}
    for field in _PER_RUN:
        values = getattr(mc, field)
        if values is None:
            continue
        for i, name in enumerate(names):
            arrays[f"{field}_{i}"] = np.asarray(values[name])
    for runs_field, sums_field in _INFO:
        if getattr(mc, runs_field) is not None:
            arrays[runs_field] = getattr(mc, runs_field)
        if getattr(mc, sums_field) is not None:
            arrays.update(getattr(mc, sums_field).to_arrays(sums_field))
    for i, name in enumerate(names if mc.cov_sums is not None else ()):
        arrays.update(mc.cov_sums[name].to_arrays(f"cov_sums_{i}"))
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "written_by": "dbnslam",
        "world": mc.world,
        "runs": int(mc.runs),
        "runs_total": int(mc.runs_total or mc.runs),
        "seed": int(mc.seed),
        "confidence": float(mc.confidence),
        "band": [float(v) for v in mc.band],
        "estimators": names,
        "fields": [f for f in _PER_RUN if getattr(mc, f) is not None],
        "known_association": mc.known_association,
        "failures": {
            name: {str(r): why for r, why in runs.items()}
            for name, runs in (mc.failures or {}).items()
        },
        "distributions": mc.distributions,
        "fingerprint": mc.fingerprint,
        "lost_runs": sorted(int(r) for r in mc.lost_runs),
    }
    arrays["meta"] = np.array(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    (written,) = write_unit([(path, buffer.getvalue(), "montecarlo")], CompareError, overwrite)
    return written


def load_result(path: str | os.PathLike, result_class):
    """The :class:`~.montecarlo.MonteCarloResult` (``result_class``) written to ``path`` by
    :func:`save_result`."""
    path = Path(path)
    try:
        data = read_regular(path, MAX_FILE_BYTES)
    except FileNotFoundError:
        raise CompareError(f"{path}: no such file") from None
    except OSError as exc:
        raise CompareError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (ValueError, KeyError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise CompareError(
            f"{path}: not a Monte Carlo result written by dbnslam (MonteCarloResult.save): {exc}"
        ) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CompareError(f"{path}: not a Monte Carlo result written by dbnslam (no header)")
    if meta.get("version") != VERSION:
        raise CompareError(
            f"{path}: format version {meta.get('version')!r}; this dbnslam reads version "
            f"{VERSION} (write it again with this version)"
        )
    try:
        names, runs = meta["estimators"], int(meta["runs"])
        run_ids = arrays["run_ids"]
        per_run = {
            field: {name: arrays[f"{field}_{i}"] for i, name in enumerate(names)}
            for field in meta["fields"]
        }
        for field, values in per_run.items():
            for name, v in values.items():
                if len(v) != runs:
                    raise ValueError(f"{field} of {name} holds {len(v)} runs, not {runs}")
        if len(run_ids) != runs:
            raise ValueError(f"{len(run_ids)} run numbers for {runs} runs")
        info = {f: arrays.get(f) for f, _ in _INFO} | {
            s: InformationSums.from_arrays(arrays, s) for _, s in _INFO if f"{s}_meta" in arrays
        }
        failures = {
            name: {int(r): why for r, why in by_run.items()}
            for name, by_run in meta["failures"].items()
        }
        total = int(meta["runs_total"])
        full = runs == total and np.array_equal(run_ids, np.arange(total))
        return result_class(
            meta["world"],
            runs,
            int(meta["seed"]),
            float(meta["confidence"]),
            per_run["nees"],
            tuple(meta["band"]),
            per_run.get("errors"),
            per_run.get("covs"),
            per_run.get("seconds"),
            per_run.get("maps"),
            per_run.get("reference_ok"),
            per_run.get("association"),
            meta["known_association"],
            info["bound_information"],
            failures,
            meta["distributions"],
            info["smoothing_information"],
            run_ids=None if full else run_ids,
            runs_total=total,
            bound_sums=info.get("bound_sums"),
            smoothing_sums=info.get("smoothing_sums"),
            fingerprint=meta["fingerprint"],
            lost_runs=frozenset(int(r) for r in meta["lost_runs"]),
            cov_sums={
                name: InformationSums.from_arrays(arrays, f"cov_sums_{i}")
                for i, name in enumerate(names)
            }
            if "cov_sums_0_meta" in arrays
            else None,
        )
    except (KeyError, ValueError, TypeError) as exc:
        raise CompareError(f"{path}: a damaged Monte Carlo result ({exc})") from None


def _label(part, i: int) -> str:
    return str(part) if isinstance(part, str | os.PathLike) else f"part {i + 1}"


def merge_results(parts, result_class):
    """One :class:`~.montecarlo.MonteCarloResult` (``result_class``) from shards of one
    experiment (module docstring): results, or paths of saved ones."""
    parts = list(parts)
    if not parts:
        raise CompareError("merge: no parts given")
    labels = [_label(p, i) for i, p in enumerate(parts)]
    results = [p if isinstance(p, result_class) else load_result(p, result_class) for p in parts]
    first = results[0]
    for label, mc in zip(labels, results, strict=True):
        if mc.fingerprint is None:
            raise CompareError(f"merge: {label} carries no fingerprint (made by hand?)")
        if mc.fingerprint["digest"] != first.fingerprint["digest"]:
            differ = sorted(
                k for k in set(first.fingerprint) | set(mc.fingerprint)
                if k != "digest" and first.fingerprint.get(k) != mc.fingerprint.get(k)
            )  # fmt: skip
            raise CompareError(
                f"merge: {label} is of another experiment than {labels[0]} (they differ in "
                f"{', '.join(differ)}); shards merge only when world, noise, estimators, "
                "options, seed and runs are the same"
            )
    # which part gives each run: a run in two parts is refused, unless one lost it as a whole
    # (its worker died, it timed out) and the other ran it
    source: dict[int, tuple[int, int]] = {}
    for p, mc in enumerate(results):
        for i, r in enumerate(mc.held_runs.tolist()):
            if r in source:
                q, _ = source[r]
                if r in results[q].lost_runs and r not in mc.lost_runs:
                    source[r] = (p, i)
                    continue
                if r in mc.lost_runs:
                    continue
                raise CompareError(
                    f"merge: run {r} is in both {labels[q]} and {labels[p]}; shards must hold "
                    "different runs (a run lost in one shard may be rerun and merged)"
                )
            source[r] = (p, i)
    order = sorted(source)
    names = list(first.nees)
    picks = [source[r] for r in order]

    def gathered(field):
        if any(getattr(mc, field) is None for mc in results):
            return None
        return {
            name: np.stack([getattr(results[p], field)[name][i] for p, i in picks])
            for name in names
        }

    per_run = {f: gathered(f) for f in _PER_RUN}
    failures: dict = {}
    for r, (p, _) in zip(order, picks, strict=True):
        for name, runs in (results[p].failures or {}).items():
            if r in runs:
                failures.setdefault(name, {})[r] = runs[r]
    distributions: dict = {}
    for mc in results:
        distributions.update(mc.distributions or {})
    info = {}
    for runs_field, sums_field in _INFO:
        kept = [getattr(mc, runs_field) for mc in results]
        info[runs_field] = (
            None if any(k is None for k in kept) else np.stack([kept[p][i] for p, i in picks])
        )
        sums = [getattr(mc, sums_field) for mc in results]
        info[sums_field] = _merged_sums(sums, order, picks, results)
    cov_sums = None
    if all(mc.cov_sums is not None for mc in results):
        # a lost run holds no covariance: the part that reran it gives it
        cov_sums = {n: InformationSums.merged([mc.cov_sums[n] for mc in results]) for n in names}
    total, held = int(first.runs_total or first.runs), len(order)
    full = held == total and order == list(range(total))
    lost = {r for r, (p, _) in zip(order, picks, strict=True) if r in results[p].lost_runs}
    return result_class(
        first.world,
        held,
        first.seed,
        first.confidence,
        per_run["nees"],
        metrics.chi2_band(3, held, first.confidence),
        per_run["errors"],
        per_run["covs"],
        per_run["seconds"],
        per_run["maps"],
        per_run["reference_ok"],
        per_run["association"],
        first.known_association,
        info["bound_information"],
        {n: f for n, f in failures.items() if f},
        distributions,
        info["smoothing_information"],
        run_ids=None if full else np.array(order),
        runs_total=total,
        bound_sums=info["bound_sums"],
        smoothing_sums=info["smoothing_sums"],
        fingerprint=first.fingerprint,
        lost_runs=frozenset(lost),
        cov_sums=cov_sums,
    )


def _merged_sums(sums, order, picks, results) -> InformationSums | None:
    """The parts' information sums joined: ``None`` when any part holds none (the bound does not
    exist in some of its runs) unless that part's runs were all lost."""
    present = [
        s for s, mc in zip(sums, results, strict=True)
        if s is not None or not set(mc.held_runs.tolist()) <= set(mc.lost_runs)
    ]  # fmt: skip
    if not present or any(s is None for s in present):
        return None
    return InformationSums.merged(present)
