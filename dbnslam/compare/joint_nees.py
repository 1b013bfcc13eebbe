"""The final joint against the truth in one run: its NEES, and its worst direction.

The final joint ``N(x, S)`` over (last pose, landmarks) of a consistent estimator has
``e = x_true (-) x`` distributed ``N(0, S)``, so ``e^T S^-1 e`` is one chi-square draw with
``d = 3 + 2L`` degrees of freedom: a single-run test of the whole joint, where the per-pose and
per-landmark NEES look only at diagonal blocks.  An estimator over-confident along one direction
only (a correlation it lost) hides in a large ``d``; the *worst direction* finds it.  Along the
generalized eigenvectors ``v_i`` of ``(S, S_ref)`` - the directions where the estimate and the
reference smoother of the same DBN disagree most - each ``z_i^2 = (v_i^T e)^2 / (v_i^T S v_i)``
is one chi-square(1) draw for a consistent estimate; their largest is compared with the
Bonferroni bound ``chi2.isf(0.01 / d, 1)`` (at most 1 % of consistent runs exceed it, the
level of the verdict's other tests).  The
variable holding most of that direction is named (``pose`` or ``landmark <id>``).

Landmarks are matched to the truth and to the reference through
:func:`~dbnslam.estimates.correspondence` (each true landmark's primary estimate).
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, stats

from . import metrics

__all__ = ["WORST_FAMILY_RATE", "joint_nees_columns"]

#: The family-wise false-alarm rate of the worst-direction bound (the verdict's level).
WORST_FAMILY_RATE = 0.01


def joint_nees_columns(data, est, match, ref=None, ref_match=None) -> dict:
    """Summary columns ``joint_nees``, ``joint_nees_dof``, ``joint_nees_lo`` / ``_hi`` (the
    95 % band of one chi-square draw), ``joint_worst_z2``, ``joint_worst_bound`` and
    ``joint_worst_at`` of ``est``'s final joint against ``data``'s truth; ``{}`` without truth,
    final joint or matched landmark.  ``ref`` / ``ref_match``: the reference smoother's estimate
    and correspondence, whose final joint gives the directions (else ``S``'s own axes)."""
    truth, final = data.truth, est.final
    if truth is None or final is None or not match.available:
        return {}
    pairs = match.pairs()
    index = {int(j): i for i, j in enumerate(truth.landmark_ids)}
    labels = [lab for lab in pairs if lab in index]
    if ref is not None and ref.final is not None and ref_match is not None and ref is not est:
        theirs = ref_match.pairs()
        labels = [lab for lab in labels if lab in theirs]
        S_ref = ref.final.reordered([theirs[lab] for lab in labels]).cov
    else:
        S_ref = None
    joint = final.reordered([pairs[lab] for lab in labels])
    e = np.concatenate(
        [
            metrics.pose_error(truth.poses[_last_step(data, est)], joint.mean[:3]),
            (
                truth.landmarks[[index[lab] for lab in labels]] - joint.mean[3:].reshape(-1, 2)
            ).ravel(),
        ]
    )
    S = joint.cov
    d = len(e)
    w = np.linalg.eigvalsh(S)
    if w[0] <= 1e-12 * max(w[-1], np.finfo(float).tiny):  # claims certainty: no NEES defined
        return {"joint_problem": "the final joint is singular: no joint NEES"}
    nees = float(metrics.mahalanobis2(e, S))
    lo, hi = stats.chi2.ppf([0.025, 0.975], d)
    try:  # the directions where S and S_ref differ most (S's own axes without a reference)
        _, V = linalg.eigh(S) if S_ref is None else linalg.eigh(S, S_ref)
    except linalg.LinAlgError:  # a singular reference joint
        _, V = linalg.eigh(S)
    z2 = (V.T @ e) ** 2 / np.einsum("ij,ik,kj->j", V, S, V)
    worst = int(np.argmax(z2))
    names = ["pose"] + [f"landmark {int(pairs[lab])}" for lab in labels]
    share = np.concatenate(
        [[np.sum(V[:3, worst] ** 2)], np.sum(V[3:, worst].reshape(-1, 2) ** 2, 1)]
    )
    return {
        "joint_nees": nees,
        "joint_nees_dof": d,
        "joint_nees_lo": float(lo),
        "joint_nees_hi": float(hi),
        "joint_worst_z2": float(z2[worst]),
        "joint_worst_bound": float(stats.chi2.isf(WORST_FAMILY_RATE / d, 1)),
        "joint_worst_at": names[int(np.argmax(share))],
    }


def _last_step(data, est) -> int:
    step_of = {int(p): k for k, p in enumerate(data.pose_ids)}
    return step_of[int(est.pose_ids[-1])]
