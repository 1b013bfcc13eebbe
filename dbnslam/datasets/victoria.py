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

from ..errors import DatasetError
from ..models import RelativePositionSensor, sensor_model
from .chain import ChainBuilder
from .schema import Dataset
from .textio import (
    LineParser,
    atomic_write_text,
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
    chain = ChainBuilder(path)
    for lineno, fields in records(path):
        tag = fields[0]
        if tag == "ODOMETRY":
            p = LineParser(path, lineno, fields, _ODOMETRY)
            i, j, *rest = p.values()
            chain.odometry(p, i, j, rest[:3], upper_triangle_to_matrix(rest[3:], 3))
        elif tag == "LANDMARK":
            p = LineParser(path, lineno, fields, _LANDMARK)
            i, lm, *rest = p.values()
            chain.start(i)
            chain.sighting(p, i, lm, rest[:2], upper_triangle_to_matrix(rest[2:], 2), True)
        else:
            raise DatasetError(
                f"{path}:{lineno}: unknown tag {tag!r}, expected ODOMETRY or LANDMARK"
            )
    if not chain.poses:
        raise DatasetError(f"{path}: no ODOMETRY or LANDMARK lines")
    return chain.dataset(
        tags=("ODOMETRY", "LANDMARK"),
        name=name,
        prior_mean=prior_mean,
        prior_cov=prior_cov,
        metadata={"source": str(path), "format": "victoria-park", **(metadata or {})},
    )


def write_victoria_park(data: Dataset, path: str | os.PathLike) -> Path:
    """Write ``data`` in the Victoria Park text format (atomically).

    Needs a relative-position dataset with known association whose landmark ids do not
    collide with its pose ids (the format has one number space).
    """
    if not isinstance(sensor_model(data.sensor), RelativePositionSensor):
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
