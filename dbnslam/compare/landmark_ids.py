"""An estimate without an association log is matched to the dataset by its landmark ids; this
module checks that those ids mean the dataset's landmarks before any number rests on them.

A filter that numbers its landmarks 0, 1, 2, ... in the order it met them, run on a dataset
whose landmarks have ids of their own, writes ids that *collide* with the dataset's but name
other landmarks.  Matched by id, its map error reads 18 m and its NEES 1e5 while its verdict,
resting on the poses, says "consistent".  So the positions are tested against the landmarks of
the same ids: the truth's where there is one, else the batch smoother's estimate, each landmark
``d^2 = e^T (P + P_ref)^-1 e`` (chi-square with 2 degrees of freedom when the ids mean the same
landmarks, whatever the correlations between landmarks).  The ids are refused when, for more
than half of the landmarks, ``d^2`` exceeds the chi-square quantile at ``1 -`` :data:`LEVEL`
(36.8) *and* the nearest landmark of the reference has another id: ids that name other
landmarks put nearly all of them metres away and next to other landmarks, while a filter that
is merely wrong (over-confident, its map off by decimetres) keeps each landmark nearest its
own.  Refused, the estimate's landmarks are left unmatched with the reason ("landmark ids do
not match the dataset's: give an association log").
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from ..estimates import Correspondence, Estimate
from ..numerics import mahalanobis2

__all__ = ["LEVEL", "checked_ids"]

#: The tail of the chi-square(2) quantile the median landmark's ``d^2`` must exceed.
LEVEL = 1e-8


def checked_ids(
    estimate: Estimate, match: Correspondence, truth, reference: Estimate | None
) -> Correspondence:
    """``match`` when ``estimate``'s landmark ids (matched as the dataset's own, without an
    association log) place its landmarks where the dataset's of the same ids are (module
    docstring); otherwise an unmatched correspondence saying why.  ``truth``: the dataset's
    ground truth or ``None``; ``reference``: the batch smoother's estimate (used without
    truth)."""
    if match.basis != "dataset ids" or estimate.association is not None or not len(match.ids):
        return match
    if truth is not None:
        where = {int(j): i for i, j in enumerate(truth.landmark_ids)}
        rows = [a for a, j in enumerate(match.ids.tolist()) if j in where]
        ref_mean = np.array([truth.landmarks[where[int(match.ids[a])]] for a in rows])
        ref_cov = np.zeros((len(rows), 2, 2))
        basis = "the truth"
    elif reference is not None:
        where = {int(j): i for i, j in enumerate(reference.landmark_ids)}
        rows = [a for a, j in enumerate(match.ids.tolist()) if j in where]
        idx = [where[int(match.ids[a])] for a in rows]
        ref_mean, ref_cov = reference.landmark_mean[idx], reference.landmark_cov[idx]
        basis = "the batch smoother's landmarks"
    else:
        return match
    if not rows:
        return match
    ref_mean = ref_mean.reshape(-1, 2)
    mine = estimate.landmark_mean[rows]
    e = mine - ref_mean
    d2 = mahalanobis2(e, estimate.landmark_cov[rows] + ref_cov, singular=np.inf)
    bound = float(stats.chi2.isf(LEVEL, 2))
    # where each landmark's nearest reference landmark is another id: the ids name others
    gaps = np.linalg.norm(mine[:, None, :] - ref_mean[None, :, :], axis=2)
    elsewhere = np.argmin(gaps, axis=1) != np.arange(len(rows))
    far = np.flatnonzero((d2 > bound) & elsewhere)
    if not 2 * far.size > len(rows):
        return match
    worst = int(far[np.argmax(d2[far])])
    reason = (
        f"landmark ids do not match the dataset's: {far.size} of {len(rows)} landmarks lie far "
        f"from {basis} of the same id (landmark {int(match.ids[rows[worst]])} at "
        f"{float(np.linalg.norm(e[worst])):.3g} m, d2 {float(d2[worst]):.3g} above "
        f"{bound:.3g}); give an association log (Estimate.association)"
    )
    n = len(match.ids)
    return Correspondence(
        match.ids,
        np.full(n, -1),
        np.zeros(n, int),
        match.absorbed,
        np.zeros(n, bool),
        (),
        (),
        (),
        match.basis,
        reason,
    )
