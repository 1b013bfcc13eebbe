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
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from ..datasets import Dataset, check_dataset, read_csv_dataset, write_csv_dataset
from ..errors import ReferenceWarning
from ..estimates import Estimate, align, correspondence, read_estimate_npz, write_estimate_npz
from ..outputs import MANIFEST, write_folder
from ..progress import progress_bar
from . import metrics
from .association import association_outcomes, association_summary, outcome_counts
from .builtins import ESTIMATORS, CompareError, check_options, plan, run_builtins
from .estimators import check_names, external_estimate, reference_names
from .figures import FIGURES, comparison_figures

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

    @property
    def notes(self) -> dict[str, str]:
        """``{estimator: note}`` for estimates whose landmark and joint columns are empty
        because their landmarks could not be matched to the dataset's, and why."""
        return {
            name: f"landmark and joint columns empty: {c.reason}"
            for name, c in self.correspondences.items()
            if not c.available and len(c.ids)
        }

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
                "seconds": {k: (None if np.isnan(v) else v) for k, v in self.seconds.items()},
            }
            (tmp / "comparison.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")

        return write_folder(path, fill, "comparison")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Comparison:
        """A comparison kept by :meth:`save`, with the same tables (``results`` is empty)."""
        folder = Path(path)
        try:
            manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
            meta = json.loads((folder / "comparison.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise CompareError(f"{folder}: not a saved comparison ({exc})") from None
        if manifest.get("kind") != "comparison":
            raise CompareError(f"{folder}: a dbnslam {manifest.get('kind')}, not a comparison")
        data = read_csv_dataset(folder / "dataset.csv")
        estimates = {
            name: read_estimate_npz(folder / file, name=name, strict=False)
            for name, file in meta["estimates"].items()
        }
        association = None if meta["association"] is None else np.array(meta["association"])
        seconds = {k: (np.nan if v is None else v) for k, v in meta["seconds"].items()}
        return _tabulate(data, estimates, meta["references"], association, {}, seconds)

    @property
    def reference_problems(self) -> dict[str, str]:
        """``{estimator: why}`` for every built-in batch estimate whose optimum failed its check
        (:meth:`dbnslam.graph.SmootherResult.reference_check`); empty when all passed.  The
        summary's ``reference_ok`` column holds the same verdict."""
        out = {}
        for name, est in self.estimates.items():
            check = est.metadata.get("reference_check")
            if check is not None and not check["ok"]:
                out[name] = f"the batch optimum failed its check: {check['reason']}"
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
        Progress bars on stderr; default: only on a terminal.
    reference_gap_steps
        When iSAM2 is the per-step reference (``prefix-batch`` not asked for), also solve the
        data up to about this many evenly spaced steps exactly and report how far iSAM2's
        estimate is from that optimum (summary columns ``error_gap_mean`` / ``_max`` and
        ``exact_mahalanobis_max``); 0 leaves it out.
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
    check_dataset(data, "compare")
    estimators, external = check_names(estimators, external, "compare")
    check_options(plan(estimators, data, "compare"), options, "compare")  # before any run
    estimates: dict[str, Estimate] = {}
    for name, spec in external.items():  # outside estimates first: fail before a long run
        est = external_estimate(name, spec, data)
        align(est, data)
        estimates[name] = est
    runs = run_builtins(
        estimators, data, options, progress, gap_steps=reference_gap_steps, where="compare"
    )
    seconds = dict(runs.seconds)
    estimates = {**runs.estimates, **estimates}
    for name, est in estimates.items():
        seconds.setdefault(name, est.runtime_s)
    refs = reference_names(estimates, set(runs.estimates))
    cmp = _tabulate(data, estimates, refs, runs.association, runs.results, seconds)
    for name, reason in cmp.reference_problems.items():
        warnings.warn(f"compare: {name}: {reason}", ReferenceWarning, stacklevel=2)
    return cmp


def _misplaced(keywords: dict, where: str) -> str:
    """The error for the keyword options of earlier versions (``ekf_options=`` ...)."""
    old = {"ekf_options", "smoother_options"} & set(keywords)
    if old:
        return (
            f"{where}: {sorted(old)} are gone; give one options object per estimator, "
            f"{where}(..., options={{'ekf': ekf.EKFOptions(...), 'isam2': graph.ISAM2Params(...)}})"
        )
    return f"{where}: unexpected keywords {sorted(keywords)}"


def _share_outside(values: np.ndarray, lo: float, hi: float) -> float:
    finite = values[np.isfinite(values)]
    return float(np.mean((finite < lo) | (finite > hi))) if finite.size else np.nan


def _tabulate(data, estimates, refs, association, results, seconds) -> Comparison:
    """The comparison's tables from its estimates: the same code for a fresh comparison and
    for one read back by :meth:`Comparison.load`."""
    steps = {name: align(est, data) for name, est in estimates.items()}
    if data.truth is not None:
        reference = "truth"
    elif refs["smoothed"] is not None:
        reference = f"{refs['smoothed']} smoother"
    else:
        reference = "none"
    ref_poses = _reference_poses(data, estimates, refs)
    matches = {name: correspondence(est, data, association) for name, est in estimates.items()}
    scores = {
        name: association_outcomes(est, data, matches[name]) for name, est in estimates.items()
    }
    per_step = _per_step(data, estimates, steps, ref_poses, scores)
    landmarks = _landmarks(data, estimates, matches)
    summary = _summary(
        data, estimates, steps, per_step, landmarks, seconds, reference, refs, matches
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


# ------------------------------------------------------------------------------ tables


def _reference_poses(data: Dataset, estimates, refs) -> np.ndarray | None:
    """``(K + 1, 3)`` poses errors are measured against: the truth, else the batch smoother."""
    if data.truth is not None:
        return data.truth.poses
    if refs["smoothed"] is not None:
        return estimates[refs["smoothed"]].pose_mean
    return None


def _per_step(data: Dataset, estimates, steps, ref_poses, scores) -> pd.DataFrame:
    frames = []
    for name, est in estimates.items():
        frame = est.to_frame()
        frame["step"] = steps[name]
        if "nis" not in frame:
            frame["nis"], frame["nis_dof"] = np.nan, 0
        e = np.full((est.num_poses, 3), np.nan)
        if ref_poses is not None:
            e = metrics.pose_error(ref_poses[steps[name]], est.pose_mean)
        frame["err_x"], frame["err_y"], frame["err_theta"] = e[:, 0], e[:, 1], e[:, 2]
        frame["pos_err"] = np.hypot(e[:, 0], e[:, 1])
        frame["nees"] = metrics.mahalanobis2(e, est.pose_cov) if data.truth is not None else np.nan
        if (outcomes := scores[name]) is not None:  # association outcomes at each step
            counts = outcome_counts(outcomes, data.measurement_step, data.num_poses)
            for column in counts:
                frame[column] = counts[column].to_numpy()[steps[name]]
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def _true_landmarks(data: Dataset, match) -> np.ndarray:
    """``(n, 2)`` true position of each landmark of an estimate through its correspondence
    ``match`` (NaN where there is no truth or no match)."""
    out = np.full((len(match.ids), 2), np.nan)
    truth = data.truth
    if truth is None or match.basis not in ("truth", "dataset ids"):
        return out
    index = {int(j): i for i, j in enumerate(truth.landmark_ids)}
    for row, j in enumerate(match.labels.tolist()):
        if j in index:
            out[row] = truth.landmarks[index[j]]
    return out


def _landmarks(data: Dataset, estimates, matches) -> pd.DataFrame:
    frames = []
    for name, est in estimates.items():
        frame = est.landmarks_frame()
        match = matches[name]
        frame["matched"] = match.frame()["matched"].to_numpy()
        true = _true_landmarks(data, match)
        frame["true_x"], frame["true_y"] = true[:, 0], true[:, 1]
        e = true - est.landmark_mean
        frame["err"] = np.hypot(e[:, 0], e[:, 1])
        frame["nees"] = metrics.mahalanobis2(e, est.landmark_cov)
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def _finite_mean(values) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.mean(values)) if values.size else float("nan")


def _summary(data, estimates, steps, per_step, landmarks, seconds, reference, refs, matches):
    rows = []
    for name, est in estimates.items():
        ps = per_step[per_step["estimator"] == name]
        lms = landmarks[landmarks["estimator"] == name]
        row = {
            "estimator": name,
            "distribution": est.distribution,
            "reference": reference,
            "poses": est.num_poses,
            "runtime_s": seconds.get(name, np.nan),
        }
        if reference != "none":
            row["ate_rmse"] = float(np.sqrt(np.mean(ps["pos_err"] ** 2)))
            row["ate_max"] = float(ps["pos_err"].max())
        match = matches[name]
        row["landmarks"] = len(est.landmark_ids)
        if match.available:
            row["landmarks_unmatched"] = int(np.sum(match.labels < 0))
        if data.truth is not None:
            err = lms["err"].to_numpy()
            row["landmark_rmse"] = float(np.sqrt(_finite_mean(err**2)))
            nees = ps["nees"].to_numpy()[ps["step"].to_numpy() >= 1]
            if not nees.size:
                nees = ps["nees"].to_numpy()
            # one run: the band of a single step's NEES (chi-square, 3 dof), and the share of
            # steps outside it - 5 % expected of a consistent estimator however correlated its
            # steps are (an expectation of indicators); the steps' mean has no such band
            row["pose_nees"] = _finite_mean(nees)
            lo, hi = metrics.chi2_band(3, 1)
            row["pose_nees_lo"], row["pose_nees_hi"] = lo, hi
            row["pose_nees_outside"] = _share_outside(nees, lo, hi)
            lm_nees = lms["nees"].to_numpy()
            row["landmark_nees"] = _finite_mean(lm_nees)
            lo, hi = metrics.chi2_band(2, 1)
            row["landmark_nees_lo"], row["landmark_nees_hi"] = lo, hi
            row["landmark_nees_outside"] = _share_outside(lm_nees, lo, hi)
        if est.nis is not None and est.nis_dof.sum() > 0:
            dof = int(est.nis_dof.sum())
            row["nis_mean"] = float(np.sum(est.nis[est.nis_dof > 0]) / dof)
            lo, hi = stats.chi2.ppf([0.025, 0.975], dof) / dof
            row["nis_lo"], row["nis_hi"] = float(lo), float(hi)
            if int(np.sum(est.nis_dof > 0)) > 6:  # whiteness of the innovations, lag 1
                white = metrics.nis_whiteness(est.nis, est.nis_dof, lags=1)
                row["nis_autocorr"] = float(white["autocorrelation"][0])
                row["nis_autocorr_band"] = white["band"]
        if (check := est.metadata.get("reference_check")) is not None:
            row["reference_ok"] = bool(check["ok"])
        row.update(_against_reference(est, steps, estimates, refs, matches))
        rows.append(row)
    return pd.DataFrame(rows).set_index("estimator")


def _against_reference(est: Estimate, steps, estimates, refs, matches) -> dict:
    """Mahalanobis distance of the estimate's poses under the reference smoother's per-step
    marginal of the same distribution, and the KL divergence / covariance-ratio eigenvalues of
    its final joint against the reference smoother's."""
    out = {}
    ref_name = refs.get(est.distribution)
    if ref_name is not None and ref_name != est.name:
        ref = estimates[ref_name]
        rows = np.full(max(steps[ref_name].max(), steps[est.name].max()) + 1, -1)
        rows[steps[ref_name]] = np.arange(ref.num_poses)
        mine = np.flatnonzero(rows[steps[est.name]] >= 0)
        theirs = rows[steps[est.name][mine]]
        d2 = metrics.mahalanobis2(
            metrics.pose_error(est.pose_mean[mine], ref.pose_mean[theirs]), ref.pose_cov[theirs]
        )
        d = np.sqrt(d2[np.isfinite(d2)])
        out["per_step_reference"] = ref_name
        if d.size:
            out["mahalanobis_mean"], out["mahalanobis_max"] = float(d.mean()), float(d.max())
        mine_errors, ref_errors = est.metadata.get("step_error"), ref.metadata.get("step_error")
        if mine_errors and ref_errors and (shared := sorted(set(mine_errors) & set(ref_errors))):
            gap = np.array([mine_errors[k] - ref_errors[k] for k in shared])
            out["error_gap_mean"], out["error_gap_max"] = float(gap.mean()), float(gap.max())
    if sampled := est.metadata.get("reference_gap"):  # iSAM2 against the exact, sampled
        gap = np.array([g["error_gap"] for g in sampled.values()])
        d = np.array([g["mahalanobis"] for g in sampled.values()])
        out["error_gap_mean"], out["error_gap_max"] = float(gap.mean()), float(gap.max())
        out["exact_mahalanobis_max"] = float(np.nanmax(d)) if np.any(np.isfinite(d)) else np.nan
    joint_name = refs.get("joint")
    mine, theirs = est.final, None if joint_name is None else estimates[joint_name].final
    same_pose = (
        joint_name is not None
        and steps[est.name][-1] == steps[joint_name][-1]
        and joint_name != est.name
    )
    matched = same_pose and matches[est.name].available and matches[joint_name].available
    if mine is not None and theirs is not None and matched:
        # the same landmarks, matched through the measurements (never by raw id)
        ours, refs_of = matches[est.name].pairs(), matches[joint_name].pairs()
        common = [lab for lab in ours if lab in refs_of]
        e = mine.reordered([ours[lab] for lab in common])
        s = theirs.reordered([refs_of[lab] for lab in common])
        out["joint_reference"] = joint_name
        out["joint_landmarks"] = len(common)
        out["joint_kl"] = metrics.gaussian_kl(e.mean, e.cov, s.mean, s.cov, angles=(2,))
        w = metrics.covariance_ratio_eigenvalues(s.cov, e.cov)
        out["cov_ratio_min"], out["cov_ratio_max"] = float(w[0]), float(w[-1])
    return out
