"""The checks every reader of a relative-position file shares, written once.

A file of the DBN of Wang (2004) fig. 2.5 is an odometry chain ``x_0 -> x_1 -> ...`` and
sightings of landmarks from its poses.  :class:`ChainBuilder` collects both line by line, raises
the same ``file:line: TAG: ...`` error for the same problem whichever format the line came from
(g2o, Victoria Park, iSAM), and builds the :class:`~dbnslam.datasets.schema.Dataset` only once
the whole file has been read, so nothing is half-loaded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .schema import Dataset
from .textio import LineParser, check_covariances

__all__ = ["ChainBuilder"]


class ChainBuilder:
    """Odometry chain and sightings of one file.

    ``shared_ids``: poses and landmarks share one number space (Victoria Park, g2o's
    ``EDGE_SE2_XY``), so a landmark id that is a pose id is an error; with ``False`` (iSAM's
    ``LANDMARK``, g2o's ``LANDMARK2``) landmark ids are a number space of their own.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.poses: list[int] = []
        self.step_of: dict[int, int] = {}
        self.landmarks_in_pose_space: set[int] = set()
        self.u, self.q, self.u_lines = [], [], []
        self.m_step, self.m_val, self.m_cov, self.m_lm, self.m_lines = [], [], [], [], []
        self.seen: set[tuple[int, int]] = set()

    def start(self, pose_id: int) -> None:
        """Make ``pose_id`` the first pose (step 0) if the chain is still empty."""
        if not self.poses:
            self.poses.append(pose_id)
            self.step_of[pose_id] = 0

    def odometry(self, p: LineParser, i: int, j: int, u, Q: np.ndarray) -> None:
        """Odometry ``u`` ``(3,)`` with covariance ``Q`` ``(3, 3)`` from pose ``i`` to the new
        pose ``j``; it must extend the chain at its last pose."""
        self.start(i)
        last = self.poses[-1]
        if i in self.step_of and j in self.step_of:
            raise p.error(
                f"edge {i} -> {j} joins two poses that exist already: a loop closure; loop "
                "closures between poses are not part of this DBN (odometry and landmark "
                f"sightings only), so the file cannot be compared here (pose id {j} is used "
                "already)"
            )
        if i != last:
            raise p.error(
                f"edge {i} -> {j} starts at pose {i}, but the last pose is {last}: it does not "
                f"extend the odometry chain at pose {last} (loop closures between poses are not "
                "part of this DBN)"
            )
        if j in self.landmarks_in_pose_space:
            raise p.error(f"pose id {j} is used already by a landmark (duplicate id)")
        self.step_of[j] = len(self.poses)
        self.poses.append(j)
        self.u.append(list(u))
        self.q.append(Q)
        self.u_lines.append(p.lineno)

    def sighting(self, p: LineParser, i: int, lm: int, z, R: np.ndarray, shared_ids: bool) -> None:
        """Relative position ``z`` ``(2,)`` of landmark ``lm`` seen from pose ``i`` (which
        must exist), covariance ``R`` ``(2, 2)``."""
        if i not in self.step_of:
            raise p.error(f"sighting from pose {i}, which does not exist")
        if shared_ids and lm in self.step_of:
            raise p.error(f"landmark id {lm} is a pose id (duplicate id)")
        if (i, lm) in self.seen:
            raise p.error(f"landmark {lm} is sighted twice from pose {i} (duplicate)")
        self.seen.add((i, lm))
        if shared_ids:
            self.landmarks_in_pose_space.add(lm)
        self.m_step.append(self.step_of[i])
        self.m_val.append(list(z))
        self.m_cov.append(R)
        self.m_lm.append(lm)
        self.m_lines.append(p.lineno)

    def dataset(
        self, *, tags: tuple[str, str], name, prior_mean, prior_cov, metadata,
        sensor: str = "relative-position",
    ) -> Dataset:  # fmt: skip
        """The :class:`Dataset` of what was collected; ``tags`` (odometry, sighting) name the
        lines in covariance errors; ``sensor`` what the sightings are.  Sightings are ordered
        by step (stable)."""
        q = np.array(self.q).reshape(-1, 3, 3)
        r = np.array(self.m_cov).reshape(-1, 2, 2)
        check_covariances(self.path, q, self.u_lines, tags[0])
        check_covariances(self.path, r, self.m_lines, tags[1])
        order = np.argsort(np.array(self.m_step, dtype=int), kind="stable")
        return Dataset(
            name=name or self.path.stem,
            sensor=sensor,
            prior_mean=np.zeros(3) if prior_mean is None else prior_mean,
            prior_cov=np.zeros((3, 3)) if prior_cov is None else prior_cov,
            odometry=np.array(self.u, dtype=float).reshape(-1, 3),
            odometry_cov=q,
            measurement_step=np.array(self.m_step, dtype=int)[order],
            measurement_value=np.array(self.m_val, dtype=float).reshape(-1, 2)[order],
            measurement_cov=r[order],
            measurement_landmark=np.array(self.m_lm, dtype=int)[order],
            pose_ids=np.array(self.poses),
            metadata=metadata,
        )
