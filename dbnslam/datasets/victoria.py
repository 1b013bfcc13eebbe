"""The Victoria Park text format (as shipped with gtsam in ``Data/victoria_park.txt``).

Two kinds of line::

    ODOMETRY i j dx dy dtheta  c_xx c_xy c_xtheta c_yy c_ytheta c_thetatheta
    LANDMARK i l x y  c_xx c_xy c_yy

``ODOMETRY`` moves pose ``i`` to the new pose ``j``; ``[dx, dy, dtheta]`` is in the frame of
``i`` and the six numbers are the upper triangle of its covariance.  ``LANDMARK`` is a sighting
of landmark ``l`` from pose ``i``: its position ``[x, y]`` in the robot frame (the dissertation's
relative-position sensor) and the upper triangle of its covariance.  Pose and landmark ids share
one number space (pose 4 is followed by pose 6 because 5 is a landmark); the file's ids are
kept as the dataset's ids.

The file carries no prior: by default the first pose defines the map frame
(``prior_mean = 0``, ``prior_cov = 0``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from .schema import Dataset
from .textio import (
    LineParser,
    atomic_write_text,
    check_covariances,
    format_floats,
    matrix_to_upper_triangle,
    records,
    upper_triangle_to_matrix,
)

__all__ = ["read_victoria_park", "write_victoria_park"]

_ODOMETRY = {
    "i": "int",
    "j": "int",
    "dx": "float",
    "dy": "float",
    "dtheta": "float",
    **{f"c{n}": "float" for n in ("xx", "xy", "xt", "yy", "yt", "tt")},
}
_LANDMARK = {
    "i": "int",
    "l": "int",
    "x": "float",
    "y": "float",
    **{f"c{n}": "float" for n in ("xx", "xy", "yy")},
}


def read_victoria_park(
    path: str | os.PathLike,
    name: str | None = None,
    prior_mean=None,
    prior_cov=None,
    metadata: dict | None = None,
) -> Dataset:
    """Read a Victoria Park text file into a :class:`Dataset` (relative-position sensor).

    Raises :class:`~dbnslam.errors.DatasetError` naming the file and line of the first
    malformed line; nothing is returned half-loaded.
    """
    path = Path(path)
    poses: list[int] = []
    pose_step: dict[int, int] = {}
    landmark_ids: set[int] = set()
    u, q, u_lines = [], [], []
    m_step, m_val, m_cov, m_lm, m_lines = [], [], [], [], []
    seen: set[tuple[int, int]] = set()

    def start_chain(pose_id: int) -> None:
        if not poses:
            poses.append(pose_id)
            pose_step[pose_id] = 0

    for lineno, fields in records(path):
        tag = fields[0]
        if tag == "ODOMETRY":
            p = LineParser(path, lineno, fields, _ODOMETRY)
            i, j, *rest = p.values()
            start_chain(i)
            if i != poses[-1]:
                raise p.error(
                    f"starts at pose {i}, but the last pose is {poses[-1]} "
                    "(odometry must extend the chain)"
                )
            if j in pose_step or j in landmark_ids:
                raise p.error(f"pose id {j} is used already (duplicate id)")
            pose_step[j] = len(poses)
            poses.append(j)
            u.append(rest[:3])
            q.append(upper_triangle_to_matrix(rest[3:], 3))
            u_lines.append(lineno)
        elif tag == "LANDMARK":
            p = LineParser(path, lineno, fields, _LANDMARK)
            i, lm, *rest = p.values()
            start_chain(i)
            if i not in pose_step:
                raise p.error(f"sighting from pose {i}, which does not exist")
            if lm in pose_step:
                raise p.error(f"landmark id {lm} is a pose id (duplicate id)")
            if (i, lm) in seen:
                raise p.error(f"landmark {lm} is sighted twice from pose {i} (duplicate)")
            seen.add((i, lm))
            landmark_ids.add(lm)
            m_step.append(pose_step[i])
            m_val.append(rest[:2])
            m_cov.append(upper_triangle_to_matrix(rest[2:], 2))
            m_lm.append(lm)
            m_lines.append(lineno)
        else:
            raise DatasetError(
                f"{path}:{lineno}: unknown tag {tag!r}, expected ODOMETRY or LANDMARK"
            )
    if not poses:
        raise DatasetError(f"{path}: no ODOMETRY or LANDMARK lines")
    q_arr = np.array(q).reshape(-1, 3, 3)
    r_arr = np.array(m_cov).reshape(-1, 2, 2)
    check_covariances(path, q_arr, u_lines, "ODOMETRY")
    check_covariances(path, r_arr, m_lines, "LANDMARK")
    order = np.argsort(np.array(m_step, dtype=int), kind="stable")
    return Dataset(
        name=name or path.stem,
        sensor="relative-position",
        prior_mean=np.zeros(3) if prior_mean is None else prior_mean,
        prior_cov=np.zeros((3, 3)) if prior_cov is None else prior_cov,
        odometry=np.array(u).reshape(-1, 3),
        odometry_cov=q_arr,
        measurement_step=np.array(m_step, dtype=int)[order],
        measurement_value=np.array(m_val).reshape(-1, 2)[order],
        measurement_cov=r_arr[order],
        measurement_landmark=np.array(m_lm, dtype=int)[order],
        pose_ids=np.array(poses),
        metadata={"source": str(path), "format": "victoria-park", **(metadata or {})},
    )


def write_victoria_park(data: Dataset, path: str | os.PathLike) -> Path:
    """Write ``data`` in the Victoria Park text format (atomically).

    Needs a relative-position dataset with known association whose landmark ids do not
    collide with its pose ids (the format has one number space).
    """
    if data.sensor != "relative-position":
        raise DatasetError(
            f"{path}: the Victoria Park format holds relative-position sightings, not {data.sensor}"
        )
    if not data.known_association:
        raise DatasetError(
            f"{path}: the Victoria Park format needs landmark ids for every sighting"
        )
    if clash := sorted(set(data.landmark_ids.tolist()) & set(data.pose_ids.tolist())):
        raise DatasetError(
            f"{path}: landmark ids {clash[:5]} are also pose ids; the format shares "
            "one number space (relabel the landmarks first)"
        )
    lines = []
    ids = data.pose_ids
    for k in range(data.num_poses):
        if k:
            cov = matrix_to_upper_triangle(data.odometry_cov[k - 1])
            lines.append(
                f"ODOMETRY {ids[k - 1]} {ids[k]} "
                f"{format_floats(data.odometry[k - 1])} {format_floats(cov)}"
            )
        for i in range(*data.measurement_slice(k).indices(data.num_measurements)):
            lm = data.measurement_landmark[i]
            cov = matrix_to_upper_triangle(data.measurement_cov[i])
            lines.append(
                f"LANDMARK {ids[k]} {lm} "
                f"{format_floats(data.measurement_value[i])} {format_floats(cov)}"
            )
    return atomic_write_text(path, "\n".join(lines) + "\n")
