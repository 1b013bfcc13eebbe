"""Both estimators on one dataset, side by side, as tidy DataFrames.

``compare(data)`` runs the EKF, iSAM2 and batch smoothing of the same DBN: the smoothers replay
the EKF's association when the dataset has no landmark ids, and batch Levenberg-Marquardt starts
from the EKF's estimate.  The reference is the ground truth when there is one; otherwise the
batch smoother (and the tables say which).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .. import ekf as ekf_
from .. import graph
from ..datasets import Dataset
from ..errors import DbnslamError
from . import metrics

__all__ = ["ESTIMATORS", "Comparison", "CompareError", "compare"]

ESTIMATORS = ("ekf", "isam2", "batch", "fixed-lag")


class CompareError(DbnslamError, ValueError):
    """Bad options to :func:`compare` or :func:`monte_carlo`."""


@dataclass(frozen=True, eq=False)
class Comparison:
    """The estimators' results on one dataset and the tables that put them side by side.

    ``per_step``: one row per estimator and step (``distribution`` says filtering or smoothed);
    ``landmarks``: one row per estimator and landmark; ``summary``: one row per estimator.
    ``results`` holds the :class:`~dbnslam.ekf.EKFResult` / :class:`~dbnslam.graph.SmootherResult`
    objects; ``reference`` is ``"truth"`` or ``"batch smoother"``.
    """

    data: Dataset
    results: dict
    per_step: pd.DataFrame
    landmarks: pd.DataFrame
    summary: pd.DataFrame
    reference: str
    seconds: dict = field(default_factory=dict)

    def figures(self, names=None) -> dict:
        """The report's figures, ``{name: matplotlib Figure}`` (see :mod:`.figures`); ``names``
        picks some of ``trajectories``, ``nees``, ``covariances``, ``information``, ``fill_in``."""
        from .figures import comparison_figures

        return comparison_figures(self, names)


def _landmark_guess(result) -> dict[int, np.ndarray]:
    return dict(zip(result.landmark_ids.tolist(), result.landmark_mean, strict=True))


def compare(
    data: Dataset,
    estimators: Sequence[str] = ("ekf", "isam2", "batch"),
    *,
    ekf_options: dict | None = None,
    smoother_options: dict | None = None,
    progress: bool | None = None,
) -> Comparison:
    """Run ``estimators`` on ``data`` and tabulate them against the reference.

    ``ekf_options`` go to :func:`dbnslam.ekf.run`, ``smoother_options`` to
    :func:`dbnslam.graph.smooth`.  The EKF also runs (and is not reported) when the dataset
    has no landmark ids and only smoothers were asked for: its association is replayed.
    """
    estimators = tuple(estimators)
    unknown = [e for e in estimators if e not in ESTIMATORS]
    if unknown or not estimators:
        raise CompareError(f"unknown estimators {unknown}; choose from {ESTIMATORS}")
    ekf_options, smoother_options = dict(ekf_options or {}), dict(smoother_options or {})
    results, seconds = {}, {}
    filt = None
    if "ekf" in estimators or not data.known_association:
        t0 = time.perf_counter()
        filt = ekf_.run(data, progress=progress, **ekf_options)
        seconds["ekf"] = time.perf_counter() - t0
        if "ekf" in estimators:
            results["ekf"] = filt
    association = None if data.known_association else filt.association
    for method in ("isam2", "fixed-lag", "batch"):
        if method not in estimators:
            continue
        options = dict(smoother_options)
        if method == "batch" and filt is not None and "initial" not in options:
            options["initial"] = (filt.pose_mean, _landmark_guess(filt))
        if method != "batch":
            options.setdefault("progress", progress)
        t0 = time.perf_counter()
        results[method] = graph.smooth(data, method, association=association, **options)
        seconds[method] = time.perf_counter() - t0
    reference = "truth" if data.truth is not None else "batch smoother"
    if reference != "truth" and "batch" not in results:
        reference = "none"
    per_step = _per_step(data, results)
    landmarks = _landmarks(data, results, filt)
    summary = _summary(data, results, per_step, landmarks, seconds, reference)
    return Comparison(data, results, per_step, landmarks, summary, reference, seconds)


# ------------------------------------------------------------------------------ tables


def _reference_poses(data, results) -> np.ndarray | None:
    if data.truth is not None:
        return data.truth.poses
    if "batch" in results:
        return results["batch"].pose_mean
    return None


def _per_step(data: Dataset, results: dict) -> pd.DataFrame:
    ref = _reference_poses(data, results)
    frames = []
    for name, r in results.items():
        if name == "ekf":
            frame, mean, cov, dist = r.to_frame(), r.pose_mean, r.pose_cov, "filtering"
        elif r.filter_mean is not None:
            frame = r.to_frame(filtered=True)
            mean, cov, dist = r.filter_mean, r.filter_cov, "filtering"
        else:
            frame, mean, cov, dist = r.to_frame(), r.pose_mean, r.pose_cov, "smoothed"
        frame.insert(1, "distribution", dist)
        if ref is not None:
            e = metrics.pose_error(ref, mean)
            frame["err_x"], frame["err_y"], frame["err_theta"] = e[:, 0], e[:, 1], e[:, 2]
            frame["pos_err"] = np.hypot(e[:, 0], e[:, 1])
            frame["nees"] = metrics.mahalanobis2(e, cov) if data.truth is not None else np.nan
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def _landmarks(data: Dataset, results: dict, filt) -> pd.DataFrame:
    frames = []
    for name, r in results.items():
        frame = r.landmarks_frame()
        frame["estimator"] = name
        if data.truth is not None:
            if name == "ekf" or data.known_association:
                true = np.array([data.truth.landmark(j) for j in frame["landmark"]]).reshape(-1, 2)
            else:  # ids created by association: match each to its first measurement's truth
                true = _associated_truth(data, filt, frame["landmark"])
            e = true - frame[["x", "y"]].to_numpy()
            frame["err"] = np.hypot(e[:, 0], e[:, 1])
            cov = np.stack(
                [frame[["cov_xx", "cov_xy"]].to_numpy(), frame[["cov_xy", "cov_yy"]].to_numpy()],
                axis=1,
            )
            frame["nees"] = metrics.nees(true, frame[["x", "y"]].to_numpy(), cov, angles=())
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def _associated_truth(data, filt, ids) -> np.ndarray:
    """True position of landmarks whose ids the EKF's association created: the true landmark
    of the measurement that started each one."""
    first = {r.landmark: r.measurement for r in filt.association if r.decision == "new"}
    assoc = data.truth.association
    return np.array([data.truth.landmark(int(assoc[first[int(j)]])) for j in ids]).reshape(-1, 2)


def _summary(data, results, per_step, landmarks, seconds, reference) -> pd.DataFrame:
    rows = []
    K = data.num_steps
    for name in results:
        steps = per_step[per_step["estimator"] == name]
        lms = landmarks[landmarks["estimator"] == name]
        row = {
            "estimator": name,
            "distribution": steps["distribution"].iloc[0],
            "reference": reference,
            "runtime_s": seconds.get(name, np.nan),
        }
        if reference != "none" and "pos_err" in steps:
            row["ate_rmse"] = float(np.sqrt(np.mean(steps["pos_err"] ** 2)))
            row["ate_max"] = float(steps["pos_err"].max())
        if data.truth is not None:
            row["landmark_rmse"] = float(np.sqrt(np.mean(lms["err"] ** 2)))
            valid = steps["nees"].to_numpy()[1:] if K else steps["nees"].to_numpy()
            row["pose_nees"] = float(np.mean(valid))
            row["pose_nees_lo"], row["pose_nees_hi"] = metrics.chi2_band(3, len(valid))
            row["landmark_nees"] = float(lms["nees"].mean())
            row["landmark_nees_lo"], row["landmark_nees_hi"] = metrics.chi2_band(2, len(lms))
        rows.append(row)
    frame = pd.DataFrame(rows)
    if "ekf" in results:
        frame = _ekf_against_smoother(frame, results)
    return frame.set_index("estimator")


def _ekf_against_smoother(frame: pd.DataFrame, results: dict) -> pd.DataFrame:
    """Mahalanobis distance of the EKF's poses under the smoother's per-step marginals, and the
    KL divergence / covariance-ratio eigenvalues of the two final joints."""
    filt = results["ekf"]
    per_step_ref = results.get("isam2") or results.get("fixed-lag")
    final_ref_name = "batch" if "batch" in results else ("isam2" if "isam2" in results else None)
    extra = {}
    if per_step_ref is not None:
        d = np.sqrt(
            metrics.mahalanobis2(
                metrics.pose_error(filt.pose_mean, per_step_ref.filter_mean),
                per_step_ref.filter_cov,
            )
        )
        extra["mahalanobis_mean"], extra["mahalanobis_max"] = float(d.mean()), float(d.max())
    if final_ref_name is not None:
        ref = results[final_ref_name].final
        common = [j for j in filt.landmark_ids if j in set(ref.landmark_ids.tolist())]
        e, s = filt.final.reordered(common), ref.reordered(common)
        extra["reference_joint"] = final_ref_name
        extra["kl_ekf_smoother"] = metrics.gaussian_kl(e.mean, e.cov, s.mean, s.cov, angles=(2,))
        w = metrics.covariance_ratio_eigenvalues(s.cov, e.cov)
        extra["cov_ratio_min"], extra["cov_ratio_max"] = float(w[0]), float(w[-1])
    for key, value in extra.items():
        frame.loc[frame["estimator"] == "ekf", key] = value
    return frame
