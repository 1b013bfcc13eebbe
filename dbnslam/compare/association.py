"""Data association scored against the dataset's own labels (Wang 2004, stage 3, figs.
2.10-2.11): what each measurement's association did, given where it truly came from.

The labels are :meth:`~dbnslam.datasets.Dataset.association_labels` (the truth's association
in simulation, a file's ids hidden by ``without_association``, ``-1`` for clutter); estimated
landmarks are matched to them by :func:`~dbnslam.estimates.correspondence`.  Each measurement
``i`` with label ``t``, given landmark ``e`` by the estimator (``-1``: not used), whose match
is ``c``:

``correct``
    ``e`` is matched to ``t`` (a re-sighting of the right landmark, or the first sighting of a
    landmark not yet in the map starting it);
``wrong``
    ``e`` is an existing landmark other than ``t``'s (clutter included: ``t = -1``), or a new
    landmark whose measurements are mostly another's;
``spurious_new``
    clutter (``t = -1``) started a landmark;
``missed``
    a re-sighting declared new: ``e`` starts a landmark although the map already held one
    matched to ``t``;
``rejected``
    a real measurement (``t >= 0``) left unused;
``clutter_rejected``
    clutter left unused (what should happen to it).

With known ids every measurement is ``correct`` by construction.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..datasets import UNKNOWN

__all__ = [
    "ERRORS",
    "OUTCOMES",
    "association_outcomes",
    "association_summary",
    "outcome_counts",
]

OUTCOMES = ("correct", "wrong", "spurious_new", "missed", "rejected", "clutter_rejected")
#: The outcomes that are association errors.
ERRORS = ("wrong", "spurious_new", "missed")
_SCORED_BASES = ("truth", "dataset ids", "reference ids")


def association_outcomes(estimate, data, match) -> np.ndarray | None:
    """``(M,)`` index into :data:`OUTCOMES` of every measurement of ``data``, or ``None`` when
    ``estimate`` has no association log or ``data`` no labels to score it against.
    ``match`` is the estimate's :class:`~dbnslam.estimates.Correspondence`."""
    labels, basis = data.association_labels()
    if labels is None or basis not in _SCORED_BASES:
        return None
    log = estimate.association
    if log is None:
        if not data.known_association:
            return None
        log = data.measurement_landmark  # the dataset's ids, used as given
    match_of = dict(zip(match.ids.tolist(), match.labels.tolist(), strict=True))
    ids, first = np.unique(log, return_index=True)
    start = dict(zip(ids.tolist(), first.tolist(), strict=True))
    mapped_at: dict[int, int] = {}  # label -> first measurement starting a landmark matched to it
    for j, i in start.items():
        lab = match_of.get(j, UNKNOWN)
        if j != UNKNOWN and lab != UNKNOWN:
            mapped_at[lab] = min(i, mapped_at.get(lab, i))
    out = np.empty(len(log), dtype=np.int8)
    code = {name: k for k, name in enumerate(OUTCOMES)}
    for i, (e, t) in enumerate(zip(log.tolist(), labels.tolist(), strict=True)):
        if e == UNKNOWN:
            out[i] = code["clutter_rejected" if t == UNKNOWN else "rejected"]
        elif start[e] == i:  # the measurement that started landmark e
            if t == UNKNOWN:
                out[i] = code["spurious_new"]
            elif mapped_at.get(t, i) < i:
                out[i] = code["missed"]
            else:
                out[i] = code["correct" if match_of.get(e) == t else "wrong"]
        else:
            out[i] = code["correct" if t != UNKNOWN and match_of.get(e) == t else "wrong"]
    return out


def outcome_counts(outcomes: np.ndarray, steps: np.ndarray, num_poses: int) -> pd.DataFrame:
    """``(num_poses, 6)`` per-step counts of each outcome (columns ``da_<outcome>``), the
    measurements of step ``k`` in row ``k``."""
    counts = np.zeros((num_poses, len(OUTCOMES)), dtype=int)
    np.add.at(counts, (steps, outcomes.astype(int)), 1)
    return pd.DataFrame(counts, columns=[f"da_{name}" for name in OUTCOMES])


def association_summary(outcomes: np.ndarray, match) -> dict:
    """Totals of each outcome, ``da_error_rate`` (the errors, :data:`ERRORS`, over the
    measurements that are not rejected clutter), and ``landmarks_split`` / ``landmarks_merged``
    from the correspondence ``match``."""
    totals = np.bincount(outcomes.astype(int), minlength=len(OUTCOMES))
    row = {f"da_{name}": int(n) for name, n in zip(OUTCOMES, totals, strict=True)}
    errors = sum(row[f"da_{name}"] for name in ERRORS)
    decided = len(outcomes) - row["da_clutter_rejected"]
    row["da_error_rate"] = errors / decided if decided else np.nan
    row["landmarks_split"] = match.split
    row["landmarks_merged"] = len(match.merged)
    return row
