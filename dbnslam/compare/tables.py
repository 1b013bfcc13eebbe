"""The tables of a comparison, computed from its estimates only: per step, per landmark, and
the one-row-per-estimate summary (columns defined in the README).  Landmarks go through each
estimate's correspondence (:func:`~dbnslam.estimates.correspondence`), never by raw id."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from ..datasets import Dataset
from ..estimates import Estimate
from ..tables import with_columns
from . import metrics
from .association import outcome_counts
from .joint_nees import joint_nees_columns
from .verdict import single_run_verdict

__all__ = [
    "against_reference",
    "landmark_table",
    "per_step_table",
    "reference_poses",
    "summary_table",
]


def _share_outside(values: np.ndarray, lo: float, hi: float) -> float:
    finite = values[np.isfinite(values)]
    return float(np.mean((finite < lo) | (finite > hi))) if finite.size else np.nan


def reference_poses(data: Dataset, estimates, refs) -> np.ndarray | None:
    """``(K + 1, 3)`` poses errors are measured against: the truth, else the batch smoother."""
    if data.truth is not None:
        return data.truth.poses
    if refs["smoothed"] is not None:
        return estimates[refs["smoothed"]].pose_mean
    return None


def _definite(S: np.ndarray) -> np.ndarray:
    """``(n,)`` whether each of ``(n, 3, 3)`` is positive definite (relative to its scale)."""
    w = np.linalg.eigvalsh(S)
    return w[:, 0] > 1e-12 * np.maximum(w[:, -1], np.finfo(float).tiny)


def step_reference_columns(est: Estimate, steps, estimates, refs) -> dict[str, np.ndarray]:
    """Per row of ``est``: its pose Gaussian against its per-step reference's (the smoother's
    marginal of the same distribution, :data:`~dbnslam.compare.estimators.REFERENCES`) at the
    same step - ``ref_cov_ratio_min`` / ``_max``, the extreme eigenvalues of
    ``P_ref^-1 P``, and ``ref_kl``, ``KL(N(x, P) || N(x_ref, P_ref))`` (heading wrapped) - NaN
    where the reference does not cover the step or a covariance is missing.  No truth needed."""
    n = est.num_poses
    out = {key: np.full(n, np.nan) for key in ("ref_cov_ratio_min", "ref_cov_ratio_max", "ref_kl")}
    ref_name = refs.get(est.distribution)
    if ref_name is None or ref_name == est.name:
        return out
    ref = estimates[ref_name]
    rows = np.full(max(steps[ref_name].max(), steps[est.name].max()) + 1, -1)
    rows[steps[ref_name]] = np.arange(ref.num_poses)
    mine = np.flatnonzero(rows[steps[est.name]] >= 0)
    theirs = rows[steps[est.name][mine]]
    P, P_ref = est.pose_cov[mine], ref.pose_cov[theirs]
    ok = np.all(np.isfinite(P), axis=(1, 2)) & np.all(np.isfinite(P_ref), axis=(1, 2))
    ok[ok] = _definite(P[ok]) & _definite(P_ref[ok])  # a singular one (an exact prior): no ratio
    mine, theirs, P, P_ref = mine[ok], theirs[ok], P[ok], P_ref[ok]
    if not len(mine):
        return out
    L = np.linalg.cholesky(P_ref)  # P_ref = L L^T: eig(P_ref^-1 P) = eig(L^-1 P L^-T)
    A = np.linalg.solve(L, P)
    w = np.linalg.eigvalsh(np.linalg.solve(L, np.swapaxes(A, 1, 2)))
    d = metrics.pose_error(ref.pose_mean[theirs], est.pose_mean[mine])  # x_ref - x, wrapped
    y = np.linalg.solve(L, d[..., None])[..., 0]
    _, logdet_ref = np.linalg.slogdet(P_ref)
    _, logdet = np.linalg.slogdet(P)
    kl = 0.5 * (w.sum(axis=1) + np.sum(y**2, axis=1) - 3 + logdet_ref - logdet)
    kl = np.maximum(kl, 0.0)  # KL >= 0: a negative value is round-off of an equal pair
    out["ref_cov_ratio_min"][mine], out["ref_cov_ratio_max"][mine] = w[:, 0], w[:, -1]
    out["ref_kl"][mine] = kl
    return out


def per_step_table(data: Dataset, estimates, steps, ref_poses, scores, refs) -> pd.DataFrame:
    frames = []
    for name, est in estimates.items():
        frame = est.to_frame()
        n = est.num_poses
        more = {"step": steps[name]}  # the columns added, in their order, then joined at once
        if "nis" not in frame:
            more["nis"], more["nis_dof"] = np.full(n, np.nan), np.zeros(n, dtype=np.int64)
        e = np.full((n, 3), np.nan)
        if ref_poses is not None:
            e = metrics.pose_error(ref_poses[steps[name]], est.pose_mean)
        more["err_x"], more["err_y"], more["err_theta"] = e[:, 0], e[:, 1], e[:, 2]
        more["pos_err"] = np.hypot(e[:, 0], e[:, 1])
        truth = data.truth is not None
        more["nees"] = metrics.mahalanobis2(e, est.pose_cov) if truth else np.full(n, np.nan)
        more.update(step_reference_columns(est, steps, estimates, refs))
        if (outcomes := scores[name]) is not None:  # association outcomes at each step
            counts = outcome_counts(outcomes, data.measurement_step, data.num_poses)
            for column in counts:
                more[column] = counts[column].to_numpy()[steps[name]]
        frames.append(with_columns(frame, more))  # "step" replaces the estimate's own index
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


def landmark_table(data: Dataset, estimates, matches) -> pd.DataFrame:
    frames = []
    for name, est in estimates.items():
        frame = est.landmarks_frame()
        match = matches[name]
        true = _true_landmarks(data, match)
        e = true - est.landmark_mean
        more = {
            "matched": match.frame()["matched"].to_numpy(),
            "true_x": true[:, 0],
            "true_y": true[:, 1],
            "err": np.hypot(e[:, 0], e[:, 1]),
            "nees": metrics.mahalanobis2(e, est.landmark_cov),
        }
        frames.append(with_columns(frame, more))
    return pd.concat(frames, ignore_index=True)


def _finite_mean(values) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.mean(values)) if values.size else float("nan")


def summary_table(
    data, estimates, steps, per_step, landmarks, seconds, reference, refs, matches, ref_poses
):
    rows = []
    for name, est in estimates.items():
        ps = per_step[per_step["estimator"] == name]
        lms = landmarks[landmarks["estimator"] == name]
        row = {
            "estimator": name,
            "distribution": est.distribution,
            "reference": reference,
            "poses": est.num_poses,
            "dataset_poses": data.num_poses,  # the verdict says when it judges fewer
            "runtime_s": seconds.get(name, np.nan),
        }
        if reference != "none":
            row["ate_rmse"] = float(np.sqrt(np.mean(ps["pos_err"] ** 2)))
            row["ate_max"] = float(ps["pos_err"].max())
            target = ref_poses[steps[name]]
            if est.num_poses >= 2:  # SE(2) alignment, as evo's -a (Umeyama without scale)
                row["ate_rmse_aligned"] = metrics.ate(target, est.pose_mean, align=True)["rmse"]
            row["heading_rmse"] = float(np.sqrt(np.mean(ps["err_theta"] ** 2)))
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
            judged = lm_nees[np.isfinite(lm_nees)]
            if judged.size:  # the verdict's landmark test where there is no final joint
                row["landmark_nees_max"] = float(judged.max())
                row["landmarks_judged"] = int(judged.size)
            lo, hi = metrics.chi2_band(2, 1)
            row["landmark_nees_lo"], row["landmark_nees_hi"] = lo, hi
            row["landmark_nees_outside"] = _share_outside(lm_nees, lo, hi)
        if est.nis is not None and est.nis_dof.sum() > 0:
            dof = int(est.nis_dof.sum())
            row["nis_mean"] = float(np.sum(est.nis[est.nis_dof > 0]) / dof)
            row["nis_dof_total"] = dof
            row["nis_steps"] = int(np.sum(est.nis_dof > 0))
            lo, hi = stats.chi2.ppf([0.025, 0.975], dof) / dof
            row["nis_lo"], row["nis_hi"] = float(lo), float(hi)
            if int(np.sum(est.nis_dof > 0)) > 6:  # whiteness of the innovations, lag 1
                white = metrics.nis_whiteness(est.nis, est.nis_dof, lags=1)
                row["nis_autocorr"] = float(white["autocorrelation"][0])
                row["nis_autocorr_band"] = white["band"]
        if (check := est.metadata.get("reference_check")) is not None:
            row["reference_ok"] = bool(check["ok"])
        if np.any(np.isfinite(ratio_lo := ps["ref_cov_ratio_min"].to_numpy())):
            ratio_hi, kl = ps["ref_cov_ratio_max"].to_numpy(), ps["ref_kl"].to_numpy()
            row["step_cov_ratio_min"] = float(np.nanmin(ratio_lo))
            row["step_cov_ratio_max"] = float(np.nanmax(ratio_hi))
            row["step_cov_ratio_median_lo"] = float(np.nanmedian(ratio_lo))
            row["step_cov_ratio_median_hi"] = float(np.nanmedian(ratio_hi))
            row["step_kl_median"] = float(np.nanmedian(kl))
            row["step_kl_max"] = float(np.nanmax(kl))
        row.update(against_reference(est, steps, estimates, refs, matches))
        joint_ref = refs.get("joint")
        row.update(
            joint_nees_columns(data, est, match, estimates.get(joint_ref), matches.get(joint_ref))
        )
        if (whole := est.metadata.get("trajectory_nees")) is not None:  # batch, from A
            lo, hi = stats.chi2.ppf([0.025, 0.975], whole["dof"])
            row["trajectory_nees"], row["trajectory_nees_dof"] = whole["nees"], whole["dof"]
            row["trajectory_nees_lo"], row["trajectory_nees_hi"] = float(lo), float(hi)
        row["verdict"], row["verdict_reason"] = single_run_verdict(row)
        rows.append(row)
    return pd.DataFrame(rows).set_index("estimator")


def reference_gap_columns(sampled: dict) -> dict:
    """The summary's columns of the per-step reference checked against the exact filtering
    marginal at the sampled steps (:mod:`.reference_gap`): ``error_gap_mean`` / ``_max``,
    ``exact_mahalanobis_max``, ``reference_cov_ratio_min`` / ``_max``, ``reference_kl_max``."""

    def column(key, reduce):
        values = np.array([g.get(key, np.nan) for g in sampled.values()], dtype=float)
        return float(reduce(values)) if np.any(np.isfinite(values)) else np.nan

    return {
        "error_gap_mean": column("error_gap", np.nanmean),
        "error_gap_max": column("error_gap", np.nanmax),
        "exact_mahalanobis_max": column("mahalanobis", np.nanmax),
        "reference_cov_ratio_min": column("cov_ratio_min", np.nanmin),
        "reference_cov_ratio_max": column("cov_ratio_max", np.nanmax),
        "reference_kl_max": column("kl", np.nanmax),
        "reference_steps_checked": len(sampled),
    }


def against_reference(est: Estimate, steps, estimates, refs, matches) -> dict:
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
        out.update(reference_gap_columns(sampled))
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
        if not (_definite(e.cov[None]) & _definite(s.cov[None]))[0]:
            out["joint_problem"] = "a final joint is singular: no KL or covariance ratio"
            return out
        out["joint_kl"] = metrics.gaussian_kl(e.mean, e.cov, s.mean, s.cov, angles=(2,))
        # the covariance's part alone (means set equal): the joint's shape, which the verdict
        # judges; the means of a filter and a smoother differ by their linearizations
        zero = np.zeros(len(e.mean))
        out["joint_shape_kl"] = metrics.gaussian_kl(zero, e.cov, zero, s.cov)
        w = metrics.covariance_ratio_eigenvalues(s.cov, e.cov)
        out["cov_ratio_min"], out["cov_ratio_max"] = float(w[0]), float(w[-1])
    return out
