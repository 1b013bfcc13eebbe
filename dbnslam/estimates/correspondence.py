"""Which of a dataset's landmarks each estimated landmark is: matched through the measurements
it absorbed, never by raw id.

An estimator that associates its own measurements names its landmarks as it likes (1000, 1001,
... or ids that happen to be the dataset's, for other landmarks).  Its association log
(:attr:`Estimate.association`: the landmark each measurement was given, ``-1`` none) says which
measurements each landmark absorbed; the dataset says where each measurement came from
(:meth:`~dbnslam.datasets.Dataset.association_labels`: the truth's association, the dataset's
own ids, a reference association, or - given here - a reference estimator's log).  An estimated
landmark is the label most of its labelled measurements carry.  What cannot be decided is
reported, never guessed:

* **tie** - two labels share the majority: the landmark is left unmatched;
* **spurious** - it absorbed only clutter (label ``-1``): unmatched;
* **split** - several estimated landmarks carry the same label: the one with the most votes is
  that label's *primary* (the one-to-one matching joint comparisons use); the others still have
  the label (their map error against the truth is that landmark's) and are counted;
* **merged** - it absorbed measurements of two labels or more (still matched by majority).

Without a log, an estimate's landmark ids are the dataset's only when the dataset names every
measurement's landmark (known association); otherwise there is no correspondence and every
landmark is unmatched (:attr:`Correspondence.reason` says why).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..datasets import UNKNOWN
from ..errors import EstimateError

__all__ = ["Correspondence", "check_association", "correspondence"]


@dataclass(frozen=True, eq=False)
class Correspondence:
    """The matching of one estimate's landmarks to the dataset's labels (module docstring).

    ``ids`` ``(n,)`` the estimate's landmark ids (its order); ``labels`` ``(n,)`` the label each
    is matched to (``-1``: unmatched); ``votes`` ``(n,)`` its measurements carrying that label;
    ``absorbed`` ``(n,)`` the measurements it absorbed; ``primary`` ``(n,)`` whether it is its
    label's primary landmark; ``ties`` / ``spurious`` / ``merged`` the estimated ids so
    reported; ``basis`` where the labels come from (``"truth"``, ``"dataset ids"``,
    ``"reference ids"``, ``"reference estimate"`` or ``"none"``); ``reason`` why there is no
    matching (``""`` when there is one)."""

    ids: np.ndarray
    labels: np.ndarray
    votes: np.ndarray
    absorbed: np.ndarray
    primary: np.ndarray
    ties: tuple[int, ...]
    spurious: tuple[int, ...]
    merged: tuple[int, ...]
    basis: str
    reason: str = ""

    @property
    def available(self) -> bool:
        """Whether landmarks could be matched at all."""
        return not self.reason

    @property
    def split(self) -> int:
        """Estimated landmarks beyond the first that carry an already-matched label."""
        matched = self.labels[self.labels >= 0]
        return int(len(matched) - len(np.unique(matched)))

    def pairs(self) -> dict[int, int]:
        """``{label: estimated id}`` of the primary landmarks: a one-to-one matching."""
        keep = self.primary & (self.labels >= 0)
        return dict(zip(self.labels[keep].tolist(), self.ids[keep].tolist(), strict=True))

    def frame(self) -> pd.DataFrame:
        """One row per estimated landmark: ``landmark``, ``matched`` (``<NA>`` unmatched),
        ``votes``, ``absorbed``, ``primary``."""
        return pd.DataFrame(
            {
                "landmark": self.ids,
                "matched": pd.array(
                    [int(j) if j >= 0 else None for j in self.labels.tolist()], dtype="Int64"
                ),
                "votes": self.votes,
                "absorbed": self.absorbed,
                "primary": self.primary,
            }
        )


def check_association(estimate, data) -> None:
    """Refuse an association log that does not fit: one entry per measurement of ``data``, ids
    ``>= -1`` (checked by :class:`Estimate`), each one of the estimate's landmarks, and every
    landmark of the estimate absorbing a measurement.  :class:`EstimateError` names the key and
    entry."""
    log = estimate.association
    if log is None:
        return
    if len(log) != data.num_measurements:
        raise EstimateError(
            f"{estimate.where('association')} has {len(log)} entries for "
            f"{data.num_measurements} measurements of dataset {data.name!r}"
        )
    own = estimate.landmark_ids
    used = log != UNKNOWN
    stray = used & ~np.isin(log, own)
    if np.any(stray):
        i = int(np.argmax(stray))
        raise EstimateError(
            f"{estimate.where('association', i)} is {int(log[i])}, which is not one of the "
            "estimate's landmark_ids"
        )
    unused = ~np.isin(own, log[used])
    if np.any(unused):
        i = int(np.argmax(unused))
        raise EstimateError(
            f"{estimate.where('landmark_ids', i, 'landmark_ids')} = {int(own[i])} absorbed no "
            "measurement of the association log"
        )


def _unmatched(ids: np.ndarray, basis: str, reason: str, absorbed=None) -> Correspondence:
    n = len(ids)
    return Correspondence(
        ids,
        np.full(n, UNKNOWN),
        np.zeros(n, int),
        np.zeros(n, int) if absorbed is None else absorbed,
        np.zeros(n, bool),
        (),
        (),
        (),
        basis,
        reason,
    )


def correspondence(estimate, data, reference=None) -> Correspondence:
    """Match ``estimate``'s landmarks to ``data``'s labels (module docstring).

    ``reference`` ``(M,)`` is a reference estimator's association log (e.g. the one the
    smoothers replayed), used as the labels only where the dataset has none of its own.
    Raises :class:`EstimateError` for a log that does not fit (:func:`check_association`).
    """
    ids = estimate.landmark_ids
    labels, basis = data.association_labels()
    if labels is None and reference is not None:
        labels, basis = np.asarray(reference, dtype=int), "reference estimate"
    log = estimate.association
    if log is None:
        if data.known_association:  # the dataset's own ids: the same landmarks by definition
            absorbed = _counts_of(ids, data.measurement_landmark)
            n = len(ids)
            return Correspondence(
                ids, ids.copy(), absorbed, absorbed, np.ones(n, bool), (), (), (), "dataset ids"
            )
        return _unmatched(
            ids,
            basis,
            "no association log: its landmark ids cannot be matched to the dataset's "
            "(give Estimate.association, the landmark id of every measurement)",
        )
    check_association(estimate, data)
    used = log != UNKNOWN
    absorbed = _counts_of(ids, log[used])
    if labels is None:
        return _unmatched(
            ids, basis, "the dataset says nothing of where its measurements come from", absorbed
        )
    labelled = used & (labels >= 0)
    columns, counts = _cross_counts(ids, log[labelled], labels[labelled])
    n = len(ids)
    matched, votes = np.full(n, UNKNOWN), np.zeros(n, int)
    ties, spurious, merged = [], [], []
    for a in range(n):
        row = counts[a] if counts.size else np.zeros(0, int)
        top = row.max() if row.size else 0
        if top == 0:
            spurious.append(int(ids[a]))
            continue
        winners = np.flatnonzero(row == top)
        if np.count_nonzero(row) > 1:
            merged.append(int(ids[a]))
        if len(winners) > 1:
            ties.append(int(ids[a]))
            continue
        matched[a], votes[a] = int(columns[winners[0]]), int(top)
    primary = np.zeros(n, bool)
    for label in np.unique(matched[matched >= 0]):
        rows = np.flatnonzero(matched == label)
        primary[rows[np.argmax(votes[rows])]] = True  # the first of equal votes: the earliest
    return Correspondence(
        ids, matched, votes, absorbed, primary, tuple(ties), tuple(spurious), tuple(merged), basis
    )


def _rows_of(ids: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(row, found)``: for each of ``values``, its position in ``ids`` (unique ids) and
    whether it is there at all."""
    ids, values = np.asarray(ids), np.asarray(values)
    if not len(ids):
        return np.zeros(len(values), int), np.zeros(len(values), bool)
    order = np.argsort(ids, kind="stable")
    ordered = ids[order]
    at = np.minimum(np.searchsorted(ordered, values), len(ids) - 1)
    return order[at], ordered[at] == values


def _counts_of(ids: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``(len(ids),)``: how often each id occurs in ``values`` (0 where it does not)."""
    row, found = _rows_of(ids, values)
    return np.bincount(row[found], minlength=len(ids)).astype(np.int64)


def _cross_counts(ids: np.ndarray, log: np.ndarray, labels: np.ndarray) -> tuple:
    """``(columns, counts)``: the dataset's labels met (sorted) and ``counts[a, c]``, how many
    measurements landmark ``ids[a]`` of the log absorbed with label ``columns[c]`` (a
    contingency table of log and labels, its rows the estimate's landmarks)."""
    columns = np.unique(labels)
    counts = np.zeros((len(ids), len(columns)), dtype=np.int64)
    row, found = _rows_of(ids, log)
    np.add.at(counts, (row[found], np.searchsorted(columns, labels[found])), 1)
    return columns, counts
