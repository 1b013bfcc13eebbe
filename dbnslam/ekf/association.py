"""Data association, the third stage (Wang 2004, sec. 2.2, fig. 2.10-2.11).

Measurement ``z_i`` and landmark ``m_j`` are *individually compatible* when the squared
Mahalanobis distance of their innovation, ``d2 = nu^T S^-1 nu`` with
``S = H_x P_rr H_x^T + H_x P_rm H_m^T + H_m P_mr H_x^T + H_m P_mm H_m^T + R``, lies below the
chi-square quantile of 2 degrees of freedom at ``gate`` confidence.  Methods:

``"known"``
    the dataset's landmark ids; an id not in the state starts a landmark, a measurement without
    one (clutter, in a dataset that names every other measurement's landmark) is rejected.
``"nn"``
    nearest neighbour: each measurement takes its individually compatible landmark of smallest
    ``d2``, greedily in order of ``d2`` so that no landmark is taken twice.
``"jcbb"``
    joint compatibility branch and bound (Neira & Tardos 2001): the largest set of pairings
    that are *jointly* compatible (joint ``d2`` below the chi-square quantile of ``2 x pairs``
    degrees of freedom), ties broken by the smaller joint ``d2``.

A measurement left unpaired starts a new landmark when its smallest ``d2`` to every landmark
exceeds the quantile at ``new_landmark`` confidence; between the two thresholds it is ambiguous
and rejected (not used).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from enum import Enum

import numpy as np
import pandas as pd
from scipy import linalg, stats

from .. import models
from ..errors import AssociationWarning, EKFError, EKFOptionError, ModelError
from ..numerics import mahalanobis2
from .sightings import measurement_jacobian
from .state import ROBOT, EKFState

__all__ = [
    "ASSOCIATION_METHODS",
    "AssociationOptions",
    "AssociationRecord",
    "Decision",
    "LandmarkIds",
    "associate",
    "individual_compatibility",
    "pair_compatibility",
    "records_frame",
]

ASSOCIATION_METHODS = ("known", "nn", "jcbb")


class Decision(str, Enum):
    """What association decided for one measurement (compares equal to its string value)."""

    KNOWN = "known"  # the dataset's id, of a landmark in the state
    MATCHED = "matched"  # paired with a landmark of the state by gating
    NEW = "new"  # starts a landmark
    REJECTED = "rejected"  # ambiguous: not used

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class AssociationOptions:
    """How measurements are associated (module docstring): ``method`` (``"known"``, ``"nn"``,
    ``"jcbb"``) and the chi-square confidences ``gate`` (individual compatibility) and
    ``new_landmark`` (a measurement farther than this from every landmark starts one), and
    ``max_nodes``, the most joint-compatibility tests of JCBB in one step; validated once,
    here."""

    method: str = "known"
    gate: float = 0.99
    new_landmark: float = 0.9999
    max_nodes: int = 20000

    def __post_init__(self) -> None:
        if self.method not in ASSOCIATION_METHODS:
            raise EKFOptionError(
                f"unknown association {self.method!r}; choose from {ASSOCIATION_METHODS}"
            )
        if (
            isinstance(self.max_nodes, bool)
            or not isinstance(self.max_nodes, int)
            or (self.max_nodes < 1)
        ):
            raise EKFOptionError(f"max_nodes must be a whole number >= 1, got {self.max_nodes!r}")
        if not 0 < self.gate < self.new_landmark < 1:
            raise EKFOptionError(
                f"need 0 < gate < new_landmark < 1, got {self.gate} and {self.new_landmark}"
            )


class LandmarkIds:
    """The one owner of the ids that association gives new landmarks: ``next_id``,
    ``next_id + 1``, ... (for a dataset with ids, start above its largest)."""

    def __init__(self, next_id: int = 0):
        self.next_id = int(next_id)

    @classmethod
    def after(cls, known_ids) -> LandmarkIds:
        """Ids that cannot collide with ``known_ids``."""
        known = np.asarray(known_ids, dtype=int)
        return cls(int(known.max()) + 1 if known.size else 0)

    def new(self) -> int:
        """A fresh id."""
        j = self.next_id
        self.next_id += 1
        return j


@dataclass(frozen=True)
class AssociationRecord:
    """The decision for one measurement (:class:`Decision`: known, matched, new - starting
    landmark ``landmark`` -, rejected); ``d2`` is the squared Mahalanobis distance to the
    chosen (or nearest) landmark, NaN when there is none."""

    step: int
    measurement: int
    landmark: int | None
    d2: float
    decision: Decision

    def __repr__(self) -> str:
        target = "none" if self.landmark is None else f"m{self.landmark}"
        return (
            f"AssociationRecord(step {self.step}, measurement {self.measurement} -> {target}, "
            f"{self.decision.value}, d2 {self.d2:.4g})"
        )


def records_frame(records) -> pd.DataFrame:
    """Association records as a table: one row per measurement, ``step``, ``measurement``,
    ``landmark`` (empty when rejected), ``d2``, ``decision``."""
    frame = pd.DataFrame(
        [(r.step, r.measurement, r.landmark, r.d2, r.decision.value) for r in records],
        columns=["step", "measurement", "landmark", "d2", "decision"],
    )
    frame["landmark"] = frame["landmark"].astype("Int64")
    return frame


def _predicted_blocks(state: EKFState, sensor: models.Sensor, columns: np.ndarray):
    """Predicted measurements ``(c, 2)`` and ``grad h P grad h^T`` ``(c, 2, 2)`` of the
    landmarks in state columns ``columns`` (indices into the landmark order)."""
    x, P = state.mean, state.cov
    x_r = x[ROBOT]
    rows = 3 + 2 * columns[:, None] + np.arange(2)  # (c, 2)
    m = x[rows]
    z_hat = sensor.predict(x_r, m)
    try:
        H_x, H_m = sensor.jacobians(x_r, m)
    except ModelError as exc:
        at_robot = np.flatnonzero(np.all(m == x_r[:2], axis=1))
        names = [state.landmark_ids[columns[i]] for i in at_robot]
        raise EKFError(f"landmarks {names}: {exc}") from None
    P_rm = P[ROBOT][:, rows].transpose(1, 0, 2)  # (c, 3, 2)
    P_mm = P[rows[:, :, None], rows[:, None, :]]  # (c, 2, 2) diagonal blocks
    H_mT = np.swapaxes(H_m, 1, 2)
    cross = H_x @ P_rm @ H_mT
    S0 = H_x @ P[ROBOT, ROBOT] @ np.swapaxes(H_x, 1, 2) + cross + np.swapaxes(cross, 1, 2)
    return z_hat, S0 + H_m @ P_mm @ H_mT


def individual_compatibility(state: EKFState, sensor: models.Sensor, z, R) -> np.ndarray:
    """``(p, L)`` squared Mahalanobis distances of every measurement to every landmark.

    ``z`` is ``(p, 2)``, ``R`` ``(p, 2, 2)``; columns follow the state's landmark order.
    ``O(p L)``: only the robot block, the robot-landmark blocks and the landmark diagonal blocks
    of ``P`` are read.
    """
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    if state.num_landmarks == 0:
        return np.empty((len(z), 0))
    z_hat, S0 = _predicted_blocks(state, sensor, np.arange(state.num_landmarks))
    S = S0[None] + np.asarray(R, dtype=float).reshape(-1, 1, 2, 2)  # (p, L, 2, 2)
    nu = sensor.residual(z[:, None, :], z_hat[None, :, :])  # (p, L, 2)
    return mahalanobis2(nu, S, singular=np.inf)  # a singular S is never compatible


def pair_compatibility(state: EKFState, sensor: models.Sensor, z, R, landmarks) -> np.ndarray:
    """``(p,)`` squared Mahalanobis distance of measurement ``i`` to landmark ``landmarks[i]``."""
    z = np.asarray(z, dtype=float).reshape(-1, 2)
    cols = np.array([state.landmark_column(j) for j in landmarks], dtype=int)
    if cols.size == 0:
        return np.empty(0)
    z_hat, S0 = _predicted_blocks(state, sensor, cols)
    return mahalanobis2(sensor.residual(z, z_hat), S0 + np.asarray(R, dtype=float), np.inf)


def _joint_d2(state, sensor, z, R, pairs) -> float:
    """Joint squared Mahalanobis distance of the pairings ``[(measurement, landmark id)]``."""
    i = [p[0] for p in pairs]
    z_hat, cols, H = measurement_jacobian(state, sensor, [p[1] for p in pairs])
    nu = sensor.residual(z[i], z_hat).ravel()
    P = state.cov
    S = H @ P[np.ix_(cols, cols)] @ H.T + linalg.block_diag(*R[i])
    try:
        c = linalg.cho_factor(S, lower=True)
    except linalg.LinAlgError:
        return np.inf
    return float(nu @ linalg.cho_solve(c, nu))


def _jcbb(
    state, sensor, z, R, d2, gate: float, confidence: float, max_nodes: int, step: int
) -> dict[int, int]:
    """Largest jointly compatible set of pairings, as ``{measurement: landmark column}``; after
    ``max_nodes`` joint tests, the best found so far (with an :class:`AssociationWarning`)."""
    p = len(z)
    nodes = [0]
    ids = state.landmark_ids
    candidates = [
        list(np.flatnonzero(d2[i] < gate)[np.argsort(d2[i][d2[i] < gate])]) for i in range(p)
    ]
    bound = [stats.chi2.ppf(confidence, 2 * k) if k else 0.0 for k in range(p + 1)]
    best: dict = {"pairs": [], "d2": np.inf}

    def search(i: int, pairs: list, used: set, joint: float) -> None:
        if i == p:
            if len(pairs) > len(best["pairs"]) or (
                len(pairs) == len(best["pairs"]) and joint < best["d2"]
            ):
                best["pairs"], best["d2"] = list(pairs), joint
            return
        for j in candidates[i]:
            if j in used:
                continue
            if nodes[0] >= max_nodes:
                return
            nodes[0] += 1
            trial = [(a, ids[b]) for a, b in pairs] + [(i, ids[j])]
            jd2 = _joint_d2(state, sensor, z, R, trial)
            if jd2 < bound[len(trial)]:
                search(i + 1, [*pairs, (i, j)], used | {j}, jd2)
        # the null branch: skip measurement i, if that can still beat the best
        if len(pairs) + (p - i - 1) >= len(best["pairs"]) and (
            len(pairs) + (p - i - 1) > len(best["pairs"]) or joint < best["d2"]
        ):
            search(i + 1, pairs, used, joint)

    search(0, [], set(), 0.0)
    if nodes[0] >= max_nodes:
        warnings.warn(
            f"step {step}: JCBB stopped after {max_nodes} joint compatibility tests "
            f"(jcbb_max_nodes) with the best of the hypotheses tried ({len(best['pairs'])} of "
            f"{p} measurements paired); raise jcbb_max_nodes, or use 'nn'",
            AssociationWarning,
            stacklevel=2,
        )
    return dict(best["pairs"])


def _nearest_neighbour(d2, gate: float) -> dict[int, int]:
    pairs: dict[int, int] = {}
    taken: set[int] = set()
    for flat in np.argsort(d2, axis=None):
        i, j = np.unravel_index(flat, d2.shape)
        if d2[i, j] >= gate:
            break
        if i not in pairs and j not in taken:
            pairs[int(i)] = int(j)
            taken.add(int(j))
    return pairs


def associate(
    state: EKFState,
    sensor: models.Sensor,
    z,
    R,
    landmarks=None,
    *,
    options: AssociationOptions | None = None,
    ids: LandmarkIds | None = None,
    step: int = 0,
    first_measurement: int = 0,
    distances: bool = True,
) -> list[AssociationRecord]:
    """Associate ``p`` measurements ``z`` ``(p, 2)`` with covariances ``R`` ``(p, 2, 2)``.

    ``landmarks`` are the ids for the ``"known"`` method.  ``options`` is an
    :class:`AssociationOptions` (default: known ids, gate 0.99, new landmark 0.9999); new landmarks
    get their ids from ``ids`` (a :class:`LandmarkIds`, default starting at 0).  ``step`` and
    ``first_measurement`` only label the records.  With the ``"known"`` method and
    ``distances=False`` the records carry ``d2 = NaN`` (the runner fills them in from the
    update's innovation covariance, which holds the same blocks).
    """
    if options is None:
        options = AssociationOptions()
    if not isinstance(options, AssociationOptions):
        raise EKFOptionError(
            f"associate: options must be an AssociationOptions, not {type(options).__name__}"
        )
    ids = ids if ids is not None else LandmarkIds()
    d = sensor.dim
    z = np.asarray(z, dtype=float).reshape(-1, d)
    R = np.asarray(R, dtype=float).reshape(-1, d, d)
    if options.method == "known":
        return _known(state, sensor, z, R, landmarks, step, first_measurement, distances)
    if d != 2:
        raise EKFOptionError(f"associate: {options.method!r} needs a 2-D sensor, not {sensor.kind}")
    d2 = individual_compatibility(state, sensor, z, R)
    g = stats.chi2.ppf(options.gate, 2)
    new_threshold = stats.chi2.ppf(options.new_landmark, 2)
    if options.method == "nn":
        pairs = _nearest_neighbour(d2, g)
    else:
        pairs = _jcbb(state, sensor, z, R, d2, g, options.gate, options.max_nodes, step)
    records = []
    for i in range(len(z)):
        m = first_measurement + i
        if i in pairs:
            j = pairs[i]
            lm = state.landmark_ids[j]
            records.append(AssociationRecord(step, m, lm, float(d2[i, j]), Decision.MATCHED))
            continue
        nearest = float(d2[i].min()) if d2.shape[1] else np.inf
        if nearest > new_threshold:
            d = nearest if np.isfinite(nearest) else np.nan
            records.append(AssociationRecord(step, m, ids.new(), d, Decision.NEW))
        else:
            records.append(AssociationRecord(step, m, None, nearest, Decision.REJECTED))
    return records


def _known(state, sensor, z, R, landmarks, step, first_measurement, distances):
    """The dataset's ids: known when the landmark is in the state, else new; a measurement
    without an id (``None`` or ``-1``: clutter, by the dataset's word) is rejected."""
    if landmarks is None:
        raise EKFError(
            f"step {step}: association 'known' needs the measurements' landmark ids; "
            "use 'jcbb' or 'nn'"
        )
    landmarks = [None if lm is None or lm < 0 else int(lm) for lm in landmarks]
    old = [i for i, lm in enumerate(landmarks) if lm is not None and lm in state]
    found = (
        pair_compatibility(state, sensor, z[old], R[old], [landmarks[i] for i in old])
        if distances
        else np.full(len(old), np.nan)
    )
    d2 = dict(zip(old, found, strict=True))
    return [
        AssociationRecord(step, first_measurement + i, None, np.nan, Decision.REJECTED)
        if lm is None
        else AssociationRecord(
            step,
            first_measurement + i,
            lm,
            float(d2.get(i, np.nan)),
            Decision.KNOWN if i in d2 else Decision.NEW,
        )
        for i, lm in enumerate(landmarks)
    ]
