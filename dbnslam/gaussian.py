"""A joint Gaussian over ``[x_r, m_1, ..., m_L]`` in global coordinates, shared by both estimators.

The EKF's state at a step and the smoother's joint marginal over the last pose and the
landmarks have the same layout, so :mod:`dbnslam.compare` can put them side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .errors import InvalidArgument

__all__ = ["JointGaussian", "landmark_table", "pose_table", "select_steps"]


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
            raise ValueError(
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


def pose_table(estimator: str, pose_ids, mean, cov) -> pd.DataFrame:
    """One row per step: ``mean`` ``(K + 1, 3)``, standard deviations and correlations of
    ``cov`` ``(K + 1, 3, 3)`` (global frame), for the ``to_frame`` methods of both estimators."""
    mean, P = np.asarray(mean), np.asarray(cov)
    sd = np.sqrt(np.clip(np.diagonal(P, axis1=1, axis2=2), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = {
            f"rho_{a}{b}": P[:, i, j] / (sd[:, i] * sd[:, j])
            for (i, a), (j, b) in (
                ((0, "x"), (1, "y")),
                ((0, "x"), (2, "theta")),
                ((1, "y"), (2, "theta")),
            )
        }
    return pd.DataFrame(
        {
            "estimator": estimator,
            "step": np.arange(len(mean)),
            "pose_id": pose_ids,
            "x": mean[:, 0],
            "y": mean[:, 1],
            "theta": mean[:, 2],
            "sd_x": sd[:, 0],
            "sd_y": sd[:, 1],
            "sd_theta": sd[:, 2],
            **rho,
        }
    )


def landmark_table(estimator: str, landmark_ids, mean, cov) -> pd.DataFrame:
    """One row per landmark: ``mean`` ``(L, 2)`` and the entries of ``cov`` ``(L, 2, 2)``."""
    m, C = np.asarray(mean).reshape(-1, 2), np.asarray(cov).reshape(-1, 2, 2)
    return pd.DataFrame(
        {
            "estimator": estimator,
            "landmark": landmark_ids,
            "x": m[:, 0],
            "y": m[:, 1],
            "cov_xx": C[:, 0, 0],
            "cov_xy": C[:, 0, 1],
            "cov_yy": C[:, 1, 1],
        }
    )


def select_steps(last: int, every: int | None, steps, error=InvalidArgument) -> set[int]:
    """Steps at which to keep a joint: the last one, every ``every``-th, and ``steps``."""
    chosen = {last}
    if every is not None:
        if every < 1:
            raise error(f"joint_every must be a positive number of steps, got {every}")
        chosen |= set(range(0, last + 1, every))
    if steps is not None:
        bad = [s for s in steps if not 0 <= s <= last]
        if bad:
            raise error(f"joint_steps {bad[:5]} outside 0..{last}")
        chosen |= {int(s) for s in steps}
    return chosen
