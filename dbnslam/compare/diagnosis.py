"""What a probe's result says: the filter's numbers against the exact ones, and, where they
differ, which classic mistake explains the difference.

Each probe (:mod:`.probes`) has an exact answer, the smoother's on the same noise-free world.
:func:`diagnose` compares the filter's estimate with it (:data:`TOLERANCE`, as the same-DBN
check) and, when it differs, tries the probe's *signatures*: what a filter with one known mistake
would have computed from the filter's own earlier numbers (its previous covariance, its pose
covariance when the landmark was placed) with the DBN's densities (:mod:`dbnslam.models`).  A
signature that reproduces the filter's numbers to :data:`SIGNATURE_TOLERANCE` names the mistake
in words; when none does, the finding says which block differs and by how much.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import ekf, models
from ..estimates import Estimate, align, correspondence
from ..numerics import wrapped_difference
from . import metrics
from .probes import Probe

__all__ = ["SIGNATURE_TOLERANCE", "TOLERANCE", "ProbeResult", "diagnose"]

#: Largest deviation (Mahalanobis distance, KL, |eigenvalue - 1|) of the same model on a
#: noise-free probe (exact arithmetic reaches about 1e-12).
TOLERANCE = 1e-4
#: How closely a mistake's signature must reproduce the filter's numbers to name it
#: (relative, in the covariance's own scale).
SIGNATURE_TOLERANCE = 1e-6
#: The ``update mean`` and ``wrapping`` probes: how far the filter's move of the mean may differ
#: from the smoother's (relative to the smoother's move, in its covariance's metric); the two
#: differ at second order in the offset.
MEAN_TOLERANCE = 0.05


@dataclass(frozen=True)
class ProbeResult:
    """One probe's outcome: ``passed``, the largest deviation ``statistic`` against its
    ``threshold``, ``where`` it is (step, block), ``finding`` in words (``None`` when it passed)
    and ``evidence`` with the numbers."""

    probe: str
    stage: str
    passed: bool
    statistic: float
    threshold: float
    where: str
    finding: str | None = None
    evidence: str = ""


def _ratio_deviation(P: np.ndarray, P_ref: np.ndarray) -> tuple[float, float, float]:
    """``(max |eig - 1|, eig min, eig max)`` of ``P_ref^-1 P`` (definite ``P_ref``)."""
    w = metrics.covariance_ratio_eigenvalues(P_ref, P)
    return float(np.max(np.abs(w - 1))), float(w[0]), float(w[-1])


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    """``|a - b|`` relative to ``b``'s scale (and ``a``'s, where ``b`` is zero)."""
    scale = max(float(np.abs(b).max()), float(np.abs(a).max()), 1e-300)
    return float(np.abs(a - b).max() / scale)


def _best(candidates: dict[str, np.ndarray], observed: np.ndarray) -> tuple[str, float]:
    """The candidate closest to ``observed`` and its relative distance."""
    scores = {name: _relative(observed, value) for name, value in candidates.items()}
    name = min(scores, key=scores.get)
    return name, scores[name]


# ---------------------------------------------------------------------- the probes' checks


def diagnose(probe: Probe, estimate: Estimate, isam2: Estimate, batch: Estimate) -> ProbeResult:
    """``estimate`` (the filter's, on ``probe.data``) against the exact answer (``isam2``'s
    per-step filtering marginals and ``batch``'s final joint on the same probe)."""
    if probe.offset is not None:
        return _mean_probe(probe, estimate, batch)
    data = probe.data
    steps = align(estimate, data)
    ref_rows = {int(s): i for i, s in enumerate(align(isam2, data))}
    worst, where, detail = 0.0, "", ""
    for row, k in enumerate(steps.tolist()):
        if k not in ref_rows or k == 0:
            continue
        x, P = estimate.pose_mean[row], estimate.pose_cov[row]
        x_ref, P_ref = isam2.pose_mean[ref_rows[k]], isam2.pose_cov[ref_rows[k]]
        d = float(np.sqrt(metrics.mahalanobis2(wrapped_difference(x, x_ref), P_ref)))
        dev, lo, hi = _ratio_deviation(P, P_ref)
        score = max(d, dev)
        if score > worst:
            worst, where = score, f"step {k}, pose"
            detail = f"Mahalanobis {d:.3g}, eig(P_ref^-1 P) in [{lo:.6g}, {hi:.6g}]"
    joint = _joint_deviation(estimate, batch, data)
    if joint is not None and joint[0] > worst:
        worst, where, detail = joint
    passed = worst < TOLERANCE
    result = ProbeResult(probe.name, probe.stage, passed, worst, TOLERANCE, where)
    if passed:
        return result
    finding, evidence = _SIGNATURES[probe.name](probe, estimate, steps)
    evidence = (
        f"{evidence}; largest difference at {where}: {detail}"
        if evidence
        else (f"largest difference at {where}: {detail}")
    )
    return ProbeResult(probe.name, probe.stage, False, worst, TOLERANCE, where, finding, evidence)


def _joint_deviation(estimate: Estimate, batch: Estimate, data) -> tuple | None:
    """``(score, where, detail)`` of the final joint against batch's, the landmarks matched
    through the measurements they absorbed; ``None`` without a final joint."""
    if estimate.final is None or batch.final is None or not len(estimate.landmark_ids):
        return None
    mine, theirs = correspondence(estimate, data).pairs(), correspondence(batch, data).pairs()
    common = [lab for lab in theirs if lab in mine]
    if not common:
        return None
    e = estimate.final.reordered([mine[c] for c in common])
    s = batch.final.reordered([theirs[c] for c in common])
    d = float(np.sqrt(metrics.mahalanobis2(wrapped_difference(e.mean, s.mean, (2,)), s.cov)))
    Ls = np.linalg.cholesky(s.cov)
    A = np.linalg.solve(Ls, np.linalg.solve(Ls, e.cov).T)
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    dev = float(np.max(np.abs(w - 1)))
    worst = int(np.argmax(np.abs(w - 1)))
    direction = np.linalg.solve(Ls.T, V[:, worst])  # the worst direction, in the state
    share = np.concatenate(
        [[np.sum(direction[:3] ** 2)], np.sum(direction[3:].reshape(-1, 2) ** 2, 1)]
    )
    names = ["pose"] + [f"landmark {c}" for c in common]
    block = names[int(np.argmax(share))]
    cross = _cross_deviation(e.cov, s.cov, len(common))
    if cross is not None and cross[0] > 0.5 * dev:
        block = cross[1]
    score = max(d, dev)
    detail = f"Mahalanobis {d:.3g}, eig(P_ref^-1 P) in [{w[0]:.6g}, {w[-1]:.6g}]"
    return score, f"final joint, {block}", detail


def _cross_deviation(P: np.ndarray, P_ref: np.ndarray, n: int) -> tuple[float, str] | None:
    """The off-diagonal block that differs most, relative to the scale of its two diagonal
    blocks: ``(deviation, "cross-covariance ...")``."""
    names = ["pose"] + [f"landmark {i + 1}" for i in range(n)]
    cuts = [0, 3] + [3 + 2 * (i + 1) for i in range(n)]
    best = None
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            rows, cols = slice(cuts[a], cuts[a + 1]), slice(cuts[b], cuts[b + 1])
            scale = np.sqrt(np.abs(np.diag(P_ref)[rows]).max() * np.abs(np.diag(P_ref)[cols]).max())
            dev = float(np.abs(P[rows, cols] - P_ref[rows, cols]).max() / max(scale, 1e-300))
            if best is None or dev > best[0]:
                best = (dev, f"cross-covariance {names[a]} - {names[b]}")
    return best


def _mean_probe(probe: Probe, estimate: Estimate, batch: Estimate) -> ProbeResult:
    """The ``update mean`` / ``wrapping`` probes: the move of the final pose's mean away from
    the truth, the filter's against the smoother's (the exact MAP of the same data)."""
    data = probe.data
    K = data.num_steps
    steps = align(estimate, data)
    if steps[-1] != K:
        return ProbeResult(
            probe.name, probe.stage, False, np.inf, MEAN_TOLERANCE, f"step {K}",
            "the estimate has no pose at the probe's last step", "",
        )  # fmt: skip
    truth = data.truth.poses[K]
    mine = wrapped_difference(estimate.pose_mean[-1], truth)
    exact = wrapped_difference(batch.pose_mean[-1], truth)
    cov = batch.pose_cov[-1]
    move = float(np.sqrt(metrics.mahalanobis2(exact, cov)))
    miss = float(np.sqrt(metrics.mahalanobis2(mine - exact, cov)))
    statistic = miss / max(move, 1e-300)
    where = f"step {K}, pose mean"
    passed = statistic < MEAN_TOLERANCE
    if passed:
        return ProbeResult(probe.name, probe.stage, True, statistic, MEAN_TOLERANCE, where)
    along = float(mine @ np.linalg.solve(cov, exact)) / max(move**2, 1e-300)
    evidence = (
        f"the offset sighting moves the pose by {np.round(mine, 5).tolist()} where the DBN "
        f"moves it by {np.round(exact, 5).tolist()} ({along:.3g} of the DBN's move along it; "
        f"Mahalanobis {miss:.3g} from it, {statistic:.3g} of the move)"
    )
    if probe.name == "wrapping" and miss > 10 * move:
        finding = (
            "the bearing innovation is not wrapped to (-pi, pi]: a bearing measured just past "
            "+pi against one predicted just under it moves the estimate by about 2 pi worth"
        )
    elif along < -0.5:
        finding = (
            "the innovation has the wrong sign (predicted - measured, as eq. 2.23 is misprinted): "
            "the update moves the mean away from the measurement"
        )
    elif abs(along) < 0.05:
        finding = "the update does not move the mean (the gain or the innovation is zero)"
    else:
        finding = (
            f"the update moves the mean by {along:.3g} of what the DBN's update does (the gain "
            "K = P H^T S^-1 differs, eqs. 2.25-2.27)"
        )
    return ProbeResult(
        probe.name, probe.stage, False, statistic, MEAN_TOLERANCE, where, finding, evidence
    )


# ---------------------------------------------------------------------- signatures


def _prediction(probe: Probe, estimate: Estimate, steps) -> tuple[str, str]:
    """The process noise the filter added at each step, given its own previous covariance
    and the DBN's motion Jacobian: ``P_k - F P_k-1 F^T``, against the candidates."""
    data = probe.data
    truth = data.truth.poses
    rows = {int(s): i for i, s in enumerate(steps)}
    observed, candidates = [], {}
    for k in range(1, data.num_poses):
        if k not in rows or k - 1 not in rows:
            continue
        u, Q = data.odometry[k - 1], data.odometry_cov[k - 1]
        F, G = models.motion_jacobians(truth[k - 1], u)
        P_prev = estimate.pose_cov[rows[k - 1]]
        observed.append(estimate.pose_cov[rows[k]])
        for name, value in {
            "right": F @ P_prev @ F.T + G @ Q @ G.T,
            "unrotated": F @ P_prev @ F.T + Q,
            "no noise": F @ P_prev @ F.T,
            "identity F": P_prev + G @ Q @ G.T,
            "predicted F": _at_predicted(truth[k], u, P_prev, Q),
            "twice": F @ P_prev @ F.T + 2 * G @ Q @ G.T,
        }.items():
            candidates.setdefault(name, []).append(value)
    if not observed:
        return "the estimate does not cover two consecutive steps of the probe", ""
    observed = np.array(observed)
    name, score = _best({n: np.array(v) for n, v in candidates.items()}, observed)
    words = {
        "unrotated": "the odometry noise is added in the robot's frame, not rotated into the "
        "world frame (the process noise term is Q, not G Q G^T, eq. 2.22)",
        "no noise": "the prediction adds no process noise (P = F P F^T, without G Q G^T, eq. 2.22)",
        "identity F": "the motion Jacobian ignores the heading (F = I: the position's "
        "uncertainty does not grow with the heading's, eq. 2.22)",
        "twice": "the process noise is added twice (2 G Q G^T, eq. 2.22)",
        "predicted F": "the motion Jacobians are evaluated at the predicted pose, not the "
        "previous one (grad(+) at x_k instead of x_k-1, eq. 2.22)",
        "right": "the prediction's covariance differs from F P F^T + G Q G^T (eq. 2.22), though "
        "each step's growth is the DBN's: the mean or the Jacobian's linearization point differs",
    }
    if score < SIGNATURE_TOLERANCE:
        return words[name], f"reproduced by that mistake to {score:.1g} at every step"
    return (
        "the prediction's covariance differs from the DBN's motion model (F P F^T + G Q G^T, "
        "eqs. 2.20-2.22) in a way none of the known mistakes reproduces",
        f"closest: {name} (off by {score:.2g})",
    )


def _at_predicted(x, u, P, Q) -> np.ndarray:
    """``F P F^T + G Q G^T`` with both Jacobians evaluated at ``x`` (the predicted pose)."""
    F, G = models.motion_jacobians(x, u)
    return F @ P @ F.T + G @ Q @ G.T


def _placement(probe: Probe, estimate: Estimate, steps) -> tuple[str, str]:
    """The new landmarks' blocks against ``G_x P G_x^T + G_z R G_z^T`` and ``G_x P`` (eqs.
    2.17-2.19), with the filter's own pose covariance when it placed them."""
    data = probe.data
    if estimate.final is None:
        return "the new landmark's covariance differs (no final joint to say which block)", ""
    sensor = models.sensor_model(data.sensor)
    K = data.num_steps
    x = data.truth.poses[K]
    match = correspondence(estimate, data).pairs()
    labels = [int(j) for j in data.measurement_landmark]
    if any(j not in match for j in labels):
        return "the probe's landmarks are not all in the estimate (or not matched)", ""
    joint = estimate.final.reordered([match[j] for j in labels])
    P = joint.cov
    Pxx = P[:3, :3]
    found = []
    for a, i in enumerate(range(data.num_measurements)):
        Gx, Gz = sensor.inverse_jacobians(x, data.measurement_value[i])
        R = data.measurement_cov[i]
        rows = slice(3 + 2 * a, 5 + 2 * a)
        Pmm, Pmx = P[rows, rows], P[rows, :3]
        if np.any(np.linalg.eigvalsh(Pmm) <= 1e-12 * max(np.abs(Pmm).max(), 1e-300)):
            found.append("the initial landmark covariance is singular")
            continue
        body = sensor_rotation(x).T @ Gz  # G_z as if the robot's rotation were left out
        blocks = {
            "right": Gx @ Pxx @ Gx.T + Gz @ R @ Gz.T,
            "no sensor term": Gx @ Pxx @ Gx.T,
            "no pose term": Gz @ R @ Gz.T,
            "unrotated R": Gx @ Pxx @ Gx.T + body @ R @ body.T,
        }
        name, score = _best(blocks, Pmm)
        if name != "right" and score < SIGNATURE_TOLERANCE:
            found.append(
                {
                    "no sensor term": "the new landmark's covariance lacks the sensor term "
                    "G_z R G_z^T (eq. 2.19)",
                    "no pose term": "the new landmark's covariance lacks the pose term "
                    "G_x P_xx G_x^T (eq. 2.19)",
                    "unrotated R": "the measurement noise is not rotated into the world frame "
                    "when the landmark is placed (G_z without the robot's rotation, eq. 2.19)",
                }[name]
            )
        if _relative(Pmx, Gx @ Pxx) > SIGNATURE_TOLERANCE:
            if np.abs(Pmx).max() <= 1e-12 * np.abs(Gx @ Pxx).max():
                found.append(
                    "the new landmark's cross-covariance with the robot is dropped (eq. 2.19 "
                    "gives G_x P_xx)"
                )
            else:
                found.append(
                    "the new landmark's cross-covariance with the robot differs from G_x P_xx "
                    "(eq. 2.19)"
                )
    if data.num_measurements == 2:
        G1, _ = sensor.inverse_jacobians(x, data.measurement_value[0])
        G2, _ = sensor.inverse_jacobians(x, data.measurement_value[1])
        cross, want = P[3:5, 5:7], G1 @ Pxx @ G2.T
        if _relative(cross, want) > SIGNATURE_TOLERANCE:
            if np.abs(cross).max() <= 1e-12 * np.abs(want).max():
                found.append(
                    "landmarks first seen in the same step get no cross-covariance (eq. 2.19 as "
                    "printed; it is G_x1 P_xx G_x2^T, zero only when the pose is known exactly)"
                )
            else:
                found.append(
                    "landmarks first seen in the same step get a cross-covariance other than "
                    "G_x1 P_xx G_x2^T (eq. 2.19)"
                )
    if not found:
        return (
            "the new landmark's mean or covariance differs from the inverse model's (eqs. "
            "2.17-2.19) in a way none of the known mistakes reproduces",
            "",
        )
    return "; ".join(dict.fromkeys(found)), ""


def sensor_rotation(x) -> np.ndarray:
    """``R(theta)``, the robot's rotation into the world frame."""
    c, s = np.cos(x[2]), np.sin(x[2])
    return np.array([[c, -s], [s, c]])


def _update(probe: Probe, estimate: Estimate, steps) -> tuple[str, str]:
    """The update of the last step against the DBN's, applied to the exact state before it,
    and against the known mistakes."""
    data = probe.data
    if estimate.final is None:
        return "the update's covariance differs (no final joint to say which block)", ""
    sensor = models.sensor_model(data.sensor)
    K, truth = data.num_steps, data.truth.poses
    before, m = _before_last_update(data)
    match = correspondence(estimate, data).pairs()
    j = int(data.measurement_landmark[-1])
    if j not in match:
        return "the probe's landmark is not in the estimate (or not matched)", ""
    P_obs = estimate.final.reordered([match[j]]).cov
    R = data.measurement_cov[-1]

    def updated(x_lin, R_used):
        Hx, Hm = sensor.jacobians(x_lin, m)
        H = np.hstack([Hx, Hm])
        S = H @ before @ H.T + R_used
        gain = before @ H.T @ np.linalg.pinv(S)
        return before - gain @ H @ before

    candidates = {
        "right": updated(truth[K], R),
        "stale pose": updated(truth[K - 1], R),
        "no R": updated(truth[K], np.zeros_like(R)),
    }
    if models.sensor_model(data.sensor).angle_components and len(R) == 2:  # rad and m
        candidates["swapped R"] = updated(truth[K], R[::-1, ::-1])
    name, score = _best(candidates, P_obs)
    words = {
        "stale pose": "the update's Jacobian is evaluated at a stale pose (the previous step's, "
        "not the predicted one, eq. 2.24)",
        "no R": "the innovation covariance lacks the measurement noise (S = H P H^T without R, "
        "eq. 2.25)",
        "swapped R": "the measurement noise's components are swapped (range and bearing in the "
        "other order, eq. 2.25)",
    }
    if name != "right" and score < SIGNATURE_TOLERANCE:
        return words[name], f"reproduced by that mistake to {score:.1g}"
    return (
        "the update's covariance differs from the DBN's (eqs. 2.23-2.29) in a way none of the "
        "known mistakes reproduces",
        f"closest: {name} (off by {score:.2g})",
    )


def _before_last_update(data):
    """The exact joint over (pose, the landmark) right before the last step's update, and the
    landmark's position: the readable EKF's, which on this noise-free probe is the DBN's."""
    f = ekf.Filter(data)
    K = data.num_steps
    for k in range(K):
        for _ in f.step(k):
            pass
    for stage, _ in f.step(K):
        if stage.name == "PREDICTION":
            break
    j = int(data.measurement_landmark[-1])
    start = f.state.landmark_start(j)
    rows = np.r_[0:3, start, start + 1]
    return f.state.cov[np.ix_(rows, rows)].copy(), f.state.mean[start : start + 2].copy()


_SIGNATURES = {
    "prediction": _prediction,
    "initialization": _placement,
    "same-step landmarks": _placement,
    "update": _update,
}
