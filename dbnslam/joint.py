"""A joint Gaussian over ``[x_r, m_1, ..., m_L]`` in global coordinates, shared by both estimators,
and the choice of the steps at which one is kept.

The EKF's state at a step and the smoother's joint marginal over the last pose and the
landmarks have the same layout, so :mod:`dbnslam.compare` can put them side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InvalidArgument

__all__ = ["JointGaussian", "information_sparsity", "select_steps"]


@dataclass(frozen=True, eq=False)
class JointGaussian:
    """``mean`` ``(3 + 2L,)`` and ``cov`` ``(3 + 2L, 3 + 2L)`` over the pose at ``step`` and the
    landmarks ``landmark_ids`` (in that order), global frame (DESIGN.md)."""

    step: int
    mean: np.ndarray
    cov: np.ndarray
    landmark_ids: np.ndarray

    def __post_init__(self) -> None:
        n = 3 + 2 * len(self.landmark_ids)
        if self.mean.shape != (n,) or self.cov.shape != (n, n):
            raise InvalidArgument(
                f"joint over {len(self.landmark_ids)} landmarks needs shapes ({n},) "
                f"and ({n}, {n}), got {self.mean.shape} and {self.cov.shape}"
            )

    @property
    def pose_mean(self) -> np.ndarray:
        return self.mean[:3]

    @property
    def pose_cov(self) -> np.ndarray:
        return self.cov[:3, :3]

    def index(self, landmark_id: int) -> slice:
        """Rows of one landmark."""
        hit = np.flatnonzero(self.landmark_ids == landmark_id)
        if hit.size == 0:
            raise KeyError(f"landmark {landmark_id} is not in this joint")
        return slice(3 + 2 * int(hit[0]), 5 + 2 * int(hit[0]))

    def reordered(self, landmark_ids) -> JointGaussian:
        """The same Gaussian with the landmarks in the order ``landmark_ids`` (or a subset)."""
        ids = np.asarray(landmark_ids, dtype=int)
        rows = np.concatenate(
            [np.arange(3)] + [np.arange(self.index(j).start, self.index(j).stop) for j in ids]
        )
        return JointGaussian(self.step, self.mean[rows], self.cov[np.ix_(rows, rows)], ids)


def select_steps(last: int, every: int | None, steps) -> set[int]:
    """Steps at which to keep a joint: the last one, every ``every``-th, and ``steps``.

    Raises :class:`~dbnslam.errors.InvalidArgument` for ``every < 1`` or a step outside
    ``0..last``; the estimators re-raise it as their own option error."""
    chosen = {last}
    if every is not None:
        if every < 1:
            raise InvalidArgument(f"joint_every must be a positive number of steps, got {every}")
        chosen |= set(range(0, last + 1, every))
    if steps is not None:
        bad = [s for s in steps if not 0 <= s <= last]
        if bad:
            raise InvalidArgument(f"joint_steps {bad[:5]} outside 0..{last}")
        chosen |= {int(s) for s in steps}
    return chosen


def information_sparsity(information: np.ndarray, threshold: float = 1e-3) -> float:
    """Share of entries of the normalized information ``|L_ij| / sqrt(L_ii L_jj)`` below
    ``threshold`` (the sparse extended information filter's observation)."""
    d = np.sqrt(np.abs(np.diag(information)))
    normalized = np.abs(information) / np.outer(d, d)
    return float(np.mean(normalized < threshold))
