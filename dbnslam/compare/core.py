"""Estimates of one dataset side by side, as tidy DataFrames.

``compare(data)`` runs the EKF, iSAM2 and batch smoothing of the same DBN (the smoothers replay
the EKF's association when the dataset has no landmark ids; batch Levenberg-Marquardt starts
from the EKF's estimate) and adds the user's own estimates (``external=``).  Every table, metric
and figure is computed from :class:`~dbnslam.estimates.Estimate` objects only, the same way
for every estimator.  Errors are measured against the ground truth when there is one, else
against the batch smoother (and the tables say which); each estimate is also measured against
the reference smoother of its kind (see :data:`~dbnslam.compare.estimators.REFERENCES`).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .. import graph
from ..blas import one_thread
from ..datasets import Dataset, check_dataset, read_csv_dataset, write_csv_dataset
from ..errors import AssociationWarning, DbnslamError, ReferenceWarning
from ..estimates import Estimate, align, correspondence, read_estimate_npz, write_estimate_npz
from ..outputs import MANIFEST, write_folder
from ..progress import progress_bar
from .association import association_outcomes, association_summary
from .builtins import ESTIMATORS, CompareError, check_options, plan, run_builtins
from .estimators import check_names, external_estimate, reference_names
from .figures import FIGURES, comparison_figures
from .landmark_ids import checked_ids
from .reference_gap import covariance_problem, exact_reference
from .tables import landmark_table, per_step_table, reference_poses, summary_table

__all__ = ["ESTIMATORS", "Comparison", "CompareError", "compare"]


@dataclass(frozen=True, eq=False)
class Comparison:
    """The estimates of one dataset and the tables that put them side by side.

    Attributes
    ----------
    data
        The :class:`~dbnslam.datasets.Dataset`.
    estimates
        ``{name: Estimate}`` in table order: the built-in estimators, then the external ones.
    per_step
        One row per estimate and pose it covers (``distribution`` says filtering or smoothed).
    landmarks
        One row per estimate and landmark.
    summary
        One row per estimate; the columns are defined in the README ("Summary columns").
    reference
        What errors are measured against: ``"truth"``, ``"batch smoother"`` or ``"none"``.
    references
        ``{"filtering" | "smoothed" | "joint": name or None}``: the smoother each kind of
        estimate is checked against.
    association
        ``(M,)`` the landmark of each measurement the smoothers used (the EKF's association
        when the dataset has no landmark ids), or ``None`` when the dataset names them.
    results
        The built-in estimators' own results (:class:`~dbnslam.ekf.EKFResult`,
        :class:`~dbnslam.graph.SmootherResult`), for their extras (stage timings, GTSAM objects).
    seconds
        Wall time of each estimate (external files: what they report, else NaN).
    correspondences
        ``{name: Correspondence}``: which of the dataset's landmarks each estimated landmark is
        (:func:`~dbnslam.estimates.correspondence`); every landmark number goes through it.
    """

    data: Dataset
    estimates: dict
    per_step: pd.DataFrame
    landmarks: pd.DataFrame
    summary: pd.DataFrame
    reference: str
    references: dict = field(default_factory=dict)
    association: np.ndarray | None = None
    results: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    correspondences: dict = field(default_factory=dict)
    # the built-in estimators that ran in a process of their own, beside the others (jobs),
    # and the seconds this process waited for them once its own work was done
    beside: tuple = ()
    beside_wait_s: float = 0.0

    @property
    def notes(self) -> dict[str, str]:
        """``{estimator: note}`` for estimates whose landmark and joint columns are empty
        because their landmarks could not be matched to the dataset's, and why; and for
        estimates whose per-step rows cover only some of the poses (``filter_every``,
        ``prefix-batch``'s ``every``), how many."""
        out = {
            name: f"landmark and joint columns empty: {c.reason}"
            for name, c in self.correspondences.items()
            if not c.available and len(c.ids)
        }
        for name, est in self.estimates.items():
            if est.num_poses < self.data.num_poses:
                covered = f"per-step rows cover {est.num_poses} of {self.data.num_poses} poses"
                out[name] = f"{out[name]}; {covered}" if name in out else covered
        for name, est in self.estimates.items():
            if (note := est.metadata.get("comparison_note")) is not None:
                out[name] = f"{out[name]}; {note}" if name in out else note
        if "joint_problem" in self.summary:
            for name, why in self.summary["joint_problem"].dropna().items():
                out[name] = f"{out[name]}; {why}" if name in out else why
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Keep this comparison in the folder ``path`` (written like a report: atomically,
        never over a folder the toolkit did not write): the dataset in the CSV dataset format,
        each estimate as NPZ, the tables as CSV and ``comparison.json``.  The native result
        objects (``results``) are not kept; :meth:`load` rebuilds everything else."""

        def fill(tmp: Path) -> None:
            write_csv_dataset(self.data, tmp / "dataset.csv")
            files = {}
            for i, (name, est) in enumerate(self.estimates.items()):
                files[name] = f"estimate_{i:02d}.npz"
                write_estimate_npz(est, tmp / files[name])
            self.summary.to_csv(tmp / "summary.csv")
            self.per_step.to_csv(tmp / "per_step.csv", index=False)
            self.landmarks.to_csv(tmp / "landmarks.csv", index=False)
            meta = {
                "estimates": files,
                "references": self.references,
                "association": None if self.association is None else self.association.tolist(),
                # the labels of a dataset whose ids were hidden (the CSV format has no column)
                "reference_association": None
                if self.data.reference_association is None
                else self.data.reference_association.tolist(),
                "seconds": {k: (None if np.isnan(v) else v) for k, v in self.seconds.items()},
            }
            (tmp / "comparison.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")

        return write_folder(path, fill, "comparison")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Comparison:
        """A comparison kept by :meth:`save`, with the same tables (``results`` is empty).
        Reads only the files inside ``path`` that its manifest lists, checks
        ``comparison.json`` against its schema, and validates every estimate it reads;
        anything else is a :class:`CompareError` naming the folder and the problem."""
        folder = Path(path)
        try:
            manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
            meta = json.loads((folder / "comparison.json").read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError) as exc:
            raise CompareError(f"{folder}: not a saved comparison ({exc})") from None
        if not isinstance(manifest, dict) or manifest.get("kind") != "comparison":
            kind = manifest.get("kind") if isinstance(manifest, dict) else None
            raise CompareError(f"{folder}: a dbnslam {kind}, not a comparison")
        meta = _checked_meta(folder, meta, manifest)
        data = read_csv_dataset(folder / "dataset.csv")
        if (labels := meta.get("reference_association")) is not None:
            data = replace(data, reference_association=np.array(labels, dtype=int))
        estimates = {
            name: read_estimate_npz(folder / file, name=name, strict=False)
            for name, file in meta["estimates"].items()
        }
        association = None if meta["association"] is None else np.array(meta["association"])
        seconds = {k: (np.nan if v is None else float(v)) for k, v in meta["seconds"].items()}
        return _tabulate(data, estimates, meta["references"], association, {}, seconds)

    @property
    def reference_problems(self) -> dict[str, str]:
        """``{estimator: why}`` for every built-in batch estimate whose optimum failed its check
        (:meth:`dbnslam.graph.SmootherResult.reference_check`; the summary's ``reference_ok``
        column holds the same verdict), and for iSAM2 when its per-step covariance differs from
        the exact filtering marginal at a sampled step (:mod:`.reference_gap`; then
        ``prefix-batch`` is the per-step reference, see :attr:`notes`); empty when all
        passed."""
        out = {}
        for name, est in self.estimates.items():
            check = est.metadata.get("reference_check")
            if check is not None and not check["ok"]:
                out[name] = f"the batch optimum failed its check: {check['reason']}"
            if (why := covariance_problem(est)) is not None:
                out[name] = f"{out[name]}; {why}" if name in out else why
        return out

    def figures(self, names=None, progress: bool | None = None) -> dict:
        """The report's figures, ``{name: matplotlib Figure}`` (see :mod:`.figures`); ``names``
        picks some of ``trajectories``, ``nees``, ``covariances``, ``information``, ``fill_in``,
        ``bayes_tree``.  ``progress``: a bar over the figures as each is drawn (default: only
        on a terminal; the structure figures of a long run take seconds each)."""
        if names is not None:
            names = [names] if isinstance(names, str) else list(names)
            if unknown := [n for n in names if n not in FIGURES]:
                raise CompareError(f"figures: unknown names {unknown}; choose from {FIGURES}")
        wanted = FIGURES if names is None else [n for n in FIGURES if n in names]
        out = {}
        with progress_bar(len(wanted), f"figures of {self.data.name}", progress, "figure") as bar:
            for name in wanted:
                bar.set_postfix_str(name)
                out.update(comparison_figures(self, [name]))
                bar.update()
        return out


def compare(
    data: Dataset,
    estimators: Sequence[str] = ("ekf", "isam2", "batch"),
    *,
    external: Mapping | None = None,
    options: Mapping | None = None,
    progress: bool | None = None,
    reference_gap_steps: int = 4,
    jobs: int | None = None,
    **unknown,
) -> Comparison:
    """Run the built-in ``estimators`` on ``data``, add the ``external`` estimates, and
    tabulate every one against the reference.

    Parameters
    ----------
    estimators
        Any of :data:`ESTIMATORS` (the EKF and its variants, ``"isam2"``, ``"fixed-lag"``,
        ``"batch"``); may be empty when ``external`` is given.  They run as
        :func:`~dbnslam.compare.builtins.run_builtins` runs them: the EKF also runs (and is not
        reported) when the dataset has no landmark ids and smoothers were asked for (its
        association is replayed), and when batch runs without it (batch starts from the EKF's
        estimate).
    external
        ``{name: spec}``, each ``spec`` an :class:`~dbnslam.estimates.Estimate`, a path to an
        NPZ/CSV estimate file (:func:`~dbnslam.estimates.load_estimate`), or a callable that
        takes ``data`` and returns an Estimate.  Each is checked against ``data`` (pose ids,
        landmark ids) before anything is computed.
    options
        ``{estimator: options object}``: an :class:`~dbnslam.ekf.EKFOptions` for the EKF and
        its variants (merged with the variant's own fields), :class:`~dbnslam.graph.ISAM2Params`,
        :class:`~dbnslam.graph.FixedLagParams` or :class:`~dbnslam.graph.BatchParams` for the
        smoothers; an estimator that does not run, or options of the wrong type, are an error.
    progress
        Progress bars on stderr; default: as the output can show it (dbnslam.progress).
    reference_gap_steps
        When iSAM2 is the per-step reference (``prefix-batch`` not asked for), also solve the
        data up to about this many evenly spaced steps exactly and report how far iSAM2's
        estimate is from that optimum (summary columns ``error_gap_mean`` / ``_max`` and
        ``exact_mahalanobis_max``); 0 leaves it out.
    jobs
        Processes for the built-in estimators: up to ``jobs - 1`` slow smoothers that need
        nothing from the EKF (iSAM2, fixed-lag, ... with known association) run each in a
        process of its own beside the rest (:func:`~dbnslam.compare.builtins.run_builtins`),
        with the same numbers bit for bit; ``Comparison.beside`` names them.  With ``jobs > 1``
        the exact prefix solves that replace iSAM2 as the per-step reference when it fails its
        check also run half in a process beside this one (the same numbers).  Default: 2 on a
        machine with 2 cores or more where processes fork (Linux), else 1 (everything here, one
        after another: a spawned process would import the caller's script again, which a script
        without an ``if __name__ == "__main__":`` guard cannot stand).
    """
    if unknown:
        raise CompareError(_misplaced(unknown, "compare"))
    if (
        isinstance(reference_gap_steps, bool)
        or not isinstance(reference_gap_steps, int)
        or reference_gap_steps < 0
    ):
        raise CompareError(
            f"compare: reference_gap_steps must be a whole number >= 0, got {reference_gap_steps!r}"
        )
    if jobs is None:  # a forked worker inherits everything; a spawned one re-imports a script
        forks = multiprocessing.get_start_method() == "fork"
        jobs = 2 if forks and (os.cpu_count() or 1) >= 2 else 1
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise CompareError(f"compare: jobs must be a whole number >= 1, got {jobs!r}")
    check_dataset(data, "compare")
    estimators, external = check_names(estimators, external, "compare")
    check_options(plan(estimators, data, "compare"), options, "compare", data)  # before any run
    estimates: dict[str, Estimate] = {}
    for name, spec in external.items():  # outside estimates first: fail before a long run
        est = external_estimate(name, spec, data)
        align(est, data)
        estimates[name] = est
    runs = run_builtins(
        estimators, data, options, progress, gap_steps=reference_gap_steps, where="compare",
        jobs=jobs,
    )  # fmt: skip
    seconds = dict(runs.seconds)
    with one_thread():  # mid-size LAPACK from here on (dbnslam.blas)
        return _after_the_runs(data, runs, estimates, options, progress, seconds, jobs)


def _after_the_runs(data, runs, estimates, options, progress, seconds, jobs=1) -> Comparison:
    """The references, the tables and the checks of a comparison once its estimators ran."""
    builtin = {
        name: _with_trajectory_nees(data, est, runs.results.get(name), runs.association)
        for name, est in runs.estimates.items()
    }
    if "isam2" in builtin and "prefix-batch" not in builtin:  # the reference rule
        if (why := covariance_problem(builtin["isam2"])) is not None:
            t0 = time.perf_counter()
            builtin["prefix-batch"] = exact_reference(
                data, builtin["isam2"], runs.association, builtin.get("batch"), why, jobs
            )
            seconds["prefix-batch"] = time.perf_counter() - t0
    needs_joint = any(e.final_cov is not None for e in [*builtin.values(), *estimates.values()])
    if "batch" not in builtin and needs_joint:  # the verdicts' reference, fixed by rule
        t0 = time.perf_counter()
        added = _verdict_reference(data, options, progress)
        if added is not None:
            builtin["batch"] = added
            seconds["batch"] = time.perf_counter() - t0
    estimates = {**builtin, **estimates}
    for name, est in estimates.items():
        seconds.setdefault(name, est.runtime_s)
    refs = reference_names(estimates, set(builtin))
    cmp = _tabulate(data, estimates, refs, runs.association, runs.results, seconds)
    cmp = replace(cmp, beside=runs.beside, beside_wait_s=runs.waited)
    for name, reason in cmp.reference_problems.items():
        warnings.warn(f"compare: {name}: {reason}", ReferenceWarning, stacklevel=3)
    for name, match in cmp.correspondences.items():
        if match.reason.startswith("landmark ids do not match"):
            warnings.warn(f"compare: {name}: {match.reason}", AssociationWarning, stacklevel=3)
    return cmp


def _verdict_reference(data, options, progress) -> Estimate | None:
    """The batch smoother's estimate, added to a comparison that did not ask for it: every
    final joint is judged against batch's (:mod:`.verdict`), whatever else runs, so that a
    verdict means the same beside any other estimators.  Its metadata ``comparison_note`` says
    why the row is there; ``None`` when batch cannot run on the data (the verdicts then say
    that the relative test was not made)."""
    kept = {k: v for k, v in (options or {}).items() if k in ("ekf", "batch")}
    try:
        runs = run_builtins(["batch"], data, kept, progress, where="compare")
    except DbnslamError:
        return None
    est = runs.estimates["batch"]
    note = "added as the reference of the verdicts (every final joint is judged against batch's)"
    return replace(est, metadata={**est.metadata, "comparison_note": note})


def _checked_meta(folder: Path, meta, manifest: dict) -> dict:
    """``comparison.json`` checked against its schema: estimates named by files that the
    manifest lists (inside the folder: no absolute path, no ``..``), references, association
    and seconds of the right types."""

    def bad(why: str):
        raise CompareError(f"{folder}/comparison.json: {why}")

    if not isinstance(meta, dict):
        bad("not a JSON object")
    for key in ("estimates", "references", "association", "seconds"):
        if key not in meta:
            bad(f"has no {key!r}")
    listed = manifest.get("files") if isinstance(manifest.get("files"), dict) else {}
    if not isinstance(meta["estimates"], dict) or not meta["estimates"]:
        bad("'estimates' must map names to files")
    for name, file in meta["estimates"].items():
        if not isinstance(file, str) or file not in listed or Path(file).name != file:
            bad(f"estimate {name!r} names {file!r}, not a file of this folder")
    refs = meta["references"]
    if not isinstance(refs, dict) or any(
        v is not None and v not in meta["estimates"] for v in refs.values()
    ):
        bad("'references' must name estimates of this comparison")
    assoc = meta["association"]
    if assoc is not None and not (
        isinstance(assoc, list) and all(isinstance(j, int) and j >= -1 for j in assoc)
    ):
        bad("'association' must be null or a list of ids >= -1")
    seconds = meta["seconds"]
    if not isinstance(seconds, dict) or not all(
        v is None or (isinstance(v, int | float) and not isinstance(v, bool))
        for v in seconds.values()
    ):
        bad("'seconds' must map names to numbers or null")
    labels = meta.get("reference_association")
    if labels is not None and not (
        isinstance(labels, list) and all(isinstance(j, int) and j >= -1 for j in labels)
    ):
        bad("'reference_association' must be null or a list of ids >= -1")
    return meta


def _misplaced(keywords: dict, where: str) -> str:
    """The error for the keyword options of earlier versions (``ekf_options=`` ...)."""
    old = {"ekf_options", "smoother_options"} & set(keywords)
    if old:
        return (
            f"{where}: {sorted(old)} are gone; give one options object per estimator, "
            f"{where}(..., options={{'ekf': ekf.EKFOptions(...), 'isam2': graph.ISAM2Params(...)}})"
        )
    return f"{where}: unexpected keywords {sorted(keywords)}"


def _with_trajectory_nees(data, est: Estimate, result, association) -> Estimate:
    """A built-in batch estimate with its whole-trajectory NEES against the truth in its
    metadata (``trajectory_nees``: value and dof), from its whitened Jacobian
    (:func:`dbnslam.graph.trajectory_nees`); unchanged for other results, without truth, or
    when a landmark has no true match."""
    if data.truth is None or getattr(result, "method", None) != "batch":
        return est
    match = correspondence(est, data, association)
    if "graph" not in result.gtsam or not match.available or np.any(match.labels < 0):
        return est
    index = {int(j): i for i, j in enumerate(data.truth.landmark_ids)}
    if any(int(lab) not in index for lab in match.labels):  # a landmark the truth lacks
        return est
    true = {
        int(j): data.truth.landmarks[index[int(lab)]]
        for j, lab in zip(match.ids, match.labels, strict=True)
    }
    nees, dof = graph.trajectory_nees(result, data.truth.poses, true)
    return replace(est, metadata={**est.metadata, "trajectory_nees": {"nees": nees, "dof": dof}})


def _tabulate(data, estimates, refs, association, results, seconds) -> Comparison:
    """The comparison's tables from its estimates: the same code for a fresh comparison and
    for one read back by :meth:`Comparison.load`; its LAPACK calls on one BLAS thread
    (:mod:`dbnslam.blas`)."""
    with one_thread():
        return _tables(data, estimates, refs, association, results, seconds)


def _tables(data, estimates, refs, association, results, seconds) -> Comparison:
    steps = {name: align(est, data) for name, est in estimates.items()}
    if data.truth is not None:
        reference = "truth"
    elif refs["smoothed"] is not None:
        reference = f"{refs['smoothed']} smoother"
    else:
        reference = "none"
    ref_poses = reference_poses(data, estimates, refs)
    batch = estimates.get(refs["smoothed"]) if refs.get("smoothed") else None
    matches = {
        name: checked_ids(est, correspondence(est, data, association), data.truth, batch)
        for name, est in estimates.items()
    }
    scores = {
        name: association_outcomes(est, data, matches[name]) for name, est in estimates.items()
    }
    per_step = per_step_table(data, estimates, steps, ref_poses, scores, refs)
    landmarks = landmark_table(data, estimates, matches)
    summary = summary_table(
        data, estimates, steps, per_step, landmarks, seconds, reference, refs, matches, ref_poses
    )
    for name, outcomes in scores.items():
        if outcomes is not None:
            for key, value in association_summary(outcomes, matches[name]).items():
                summary.loc[name, key] = value
    return Comparison(
        data,
        estimates,
        per_step,
        landmarks,
        summary,
        reference,
        refs,
        association,
        results,
        seconds,
        matches,
    )
