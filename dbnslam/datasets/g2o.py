"""The g2o 2-D format with landmarks, read into and written from a :class:`Dataset`.

Tags (``I`` entries are the upper triangle of a matrix, row by row)::

    VERTEX_SE2  id x y theta              initial pose guess (pose 0's: the prior mean)
    VERTEX_XY   id x y                    initial guess of a landmark (ignored)
    EDGE_SE2    i j dx dy dtheta I*6      odometry i -> j in the frame of i
    EDGE_SE2_XY i l x y I*3               sighting of landmark l from pose i, in the frame of i
    LANDMARK2   i l x y I*3               the same sighting, landmark ids in their own number space
    FIX         id                        anchors the first pose (prior covariance 0)
    EDGE_PRIOR_SE2 id x y theta I*6       the prior p(x_0) on the first pose (g2o's EdgeSE2Prior)

Standard g2o stores the *information* matrix.  The two landmark files shipped with gtsam
(``victoriaPark_reduced_1k.g2o`` and ``cityTrees_reduced_1k.g2o``) store its square root
instead: their ``EDGE_SE2 ... 100 0 0 500 0 500`` are the odometry lines of
``victoria_park.txt`` whose covariance is ``diag(1e-4, 4e-6, 4e-6)`` (100 = 1e-4 ** -0.5), and
``LANDMARK2 ... 1.581139 0 1.581139`` are its sightings with covariance 0.4 I.  Pass
``information="sqrt-information"`` for them: the entries are then the upper-triangular ``U`` of
``Lambda = U^T U``.

The dataset is the DBN of Wang (2004) fig. 2.5: a chain of odometry and sightings.  An
``EDGE_SE2`` that does not extend the chain (a pose-to-pose loop closure) is not part of that
DBN and is rejected with its line.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..spatial import compound_point
from .chain import ChainBuilder
from .schema import Dataset
from .textio import (
    LineParser,
    atomic_write_text,
    covariance_from_information,
    format_floats,
    matrix_to_upper_triangle,
    records,
)

__all__ = ["INFORMATION_KINDS", "read_g2o", "write_g2o"]

INFORMATION_KINDS = ("information", "sqrt-information")

_I3 = {f"I{n}": "float" for n in ("xx", "xy", "xt", "yy", "yt", "tt")}
_I2 = {f"I{n}": "float" for n in ("xx", "xy", "yy")}
_LAYOUTS = {
    "VERTEX_SE2": {"id": "int", "x": "float", "y": "float", "theta": "float"},
    "VERTEX_XY": {"id": "int", "x": "float", "y": "float"},
    "EDGE_SE2": {"i": "int", "j": "int", "dx": "float", "dy": "float", "dtheta": "float", **_I3},
    "EDGE_SE2_XY": {"i": "int", "l": "int", "x": "float", "y": "float", **_I2},
    "LANDMARK2": {"i": "int", "l": "int", "x": "float", "y": "float", **_I2},
    "FIX": {"id": "int"},
    "EDGE_PRIOR_SE2": {"id": "int", "x": "float", "y": "float", "theta": "float", **_I3},
}


def read_g2o(
    path: str | os.PathLike,
    information: str = "information",
    name: str | None = None,
    prior_cov=None,
    metadata: dict | None = None,
) -> Dataset:
    """Read a 2-D g2o file with landmarks into a relative-position :class:`Dataset`.

    ``information`` says what the matrix entries are (see the module docstring).  The prior
    mean is pose 0's ``VERTEX_SE2`` (or zero) and the prior covariance zero unless given.
    Raises :class:`~dbnslam.errors.DatasetError` naming the file and line of the first
    malformed line.
    """
    if information not in INFORMATION_KINDS:
        raise DatasetError(f"information must be one of {INFORMATION_KINDS}, got {information!r}")
    path = Path(path)
    vertices: dict[int, list[float]] = {}
    landmark_vertices: dict[int, LineParser] = {}
    vertex_lines: dict[int, LineParser] = {}
    edges, sightings, fixes, priors = [], [], [], []
    for lineno, fields in records(path):
        tag = fields[0]
        if tag not in _LAYOUTS:
            raise DatasetError(
                f"{path}:{lineno}: unknown tag {tag!r}, expected one of {', '.join(_LAYOUTS)}"
            )
        p = LineParser(path, lineno, fields, _LAYOUTS[tag])
        vals = p.values()
        if tag in ("VERTEX_SE2", "VERTEX_XY"):
            if vals[0] in vertices or vals[0] in landmark_vertices:
                raise p.error(f"vertex id {vals[0]} is defined twice (duplicate id)")
            if tag == "VERTEX_SE2":
                vertices[vals[0]] = vals[1:]
                vertex_lines[vals[0]] = p
            else:
                landmark_vertices[vals[0]] = p
        elif tag == "EDGE_SE2":
            cov = covariance_from_information(p, vals[5:], 3, information)
            edges.append((p, vals[0], vals[1], vals[2:5], cov))
        elif tag == "FIX":
            fixes.append((p, vals[0]))
        elif tag == "EDGE_PRIOR_SE2":
            priors.append(
                (p, vals[0], vals[1:4], covariance_from_information(p, vals[4:], 3, information))
            )
        else:
            cov = covariance_from_information(p, vals[4:], 2, information)
            sightings.append((p, tag, vals[0], vals[1], vals[2:4], cov))

    chain = ChainBuilder(path)
    for p, i, j, u, cov in edges:
        if j in landmark_vertices:
            raise p.error(f"pose id {j} is used already by a landmark (duplicate id)")
        chain.odometry(p, i, j, u, cov)
        if vertices and j not in vertices:
            raise p.error(f"pose {j} has no VERTEX_SE2")
    if not chain.poses:
        if not vertices:
            raise DatasetError(f"{path}: no poses (no EDGE_SE2 or VERTEX_SE2 lines)")
        chain.start(min(vertices))
    first = chain.poses[0]
    for p, fixed in fixes:
        if fixed != first:
            raise p.error(f"only the first pose ({first}) can be fixed, not {fixed}")
    prior_mean = vertices.get(first, [0.0, 0.0, 0.0])
    for p, pid, mean, cov in priors:
        if pid != first:
            raise p.error(f"the prior must be on the first pose ({first}), not {pid}")
        if fixes or len(priors) > 1:
            raise p.error("the first pose has more than one prior (FIX or EDGE_PRIOR_SE2)")
        if prior_cov is not None:
            raise p.error("the file holds the prior; prior_cov cannot be given as well")
        prior_mean, prior_cov = mean, cov
    for vid, p in vertex_lines.items():
        if vid not in chain.step_of:
            raise p.error(f"pose vertex {vid} is reached by no EDGE_SE2 of the odometry chain")
    sighted = {lm for _, _, _, lm, _, _ in sightings}
    for vid, p in landmark_vertices.items():
        if vid not in sighted:
            raise p.error(f"landmark vertex {vid} is sighted by no edge")
    for p, tag, i, lm, z, cov in sightings:
        chain.sighting(p, i, lm, z, cov, shared_ids=tag == "EDGE_SE2_XY")
    return chain.dataset(
        tags=("EDGE_SE2", tag_of_sightings(sightings)),
        name=name,
        prior_mean=prior_mean,
        prior_cov=prior_cov,
        metadata={
            "source": str(path),
            "format": "g2o",
            "information": information,
            **(metadata or {}),
        },
    )


def tag_of_sightings(sightings) -> str:
    """The tag of the sighting lines, for covariance errors."""
    return sightings[0][1] if sightings else "EDGE_SE2_XY"


def _entries(cov: np.ndarray, information: str, where: str) -> np.ndarray:
    try:
        info = np.linalg.inv(cov)
        if information == "sqrt-information":
            return matrix_to_upper_triangle(np.linalg.cholesky(info).T)
    except np.linalg.LinAlgError:
        raise DatasetError(f"{where}: covariance is singular; g2o stores its inverse") from None
    return matrix_to_upper_triangle(0.5 * (info + info.T))


def write_g2o(
    data: Dataset,
    path: str | os.PathLike,
    information: str = "information",
    landmark_tag: str = "EDGE_SE2_XY",
    header: str = "",
) -> Path:
    """Write ``data`` as g2o (atomically): vertices from dead reckoning, then the edges.

    ``landmark_tag`` is ``"EDGE_SE2_XY"`` (landmark ids share the vertex number space, so they
    must not collide with pose ids) or ``"LANDMARK2"`` (a separate number space).  A prior
    covariance of zero is written as ``FIX``, any other as ``EDGE_PRIOR_SE2``, so
    :func:`read_g2o` gives the same dataset back.  ``header`` (``#`` comment lines) comes first.
    """
    if information not in INFORMATION_KINDS:
        raise DatasetError(f"information must be one of {INFORMATION_KINDS}, got {information!r}")
    if landmark_tag not in ("EDGE_SE2_XY", "LANDMARK2"):
        raise DatasetError(f"landmark_tag must be EDGE_SE2_XY or LANDMARK2, got {landmark_tag!r}")
    if data.sensor != "relative-position":
        raise DatasetError(f"{path}: g2o landmark edges hold relative positions, not {data.sensor}")
    if not data.known_association:
        raise DatasetError(f"{path}: g2o needs a landmark id for every sighting")
    clash = sorted(set(data.landmark_ids.tolist()) & set(data.pose_ids.tolist()))
    if landmark_tag == "EDGE_SE2_XY" and clash:
        raise DatasetError(
            f"{path}: landmark ids {clash[:5]} are also pose ids; use "
            "landmark_tag='LANDMARK2' or relabel the landmarks"
        )
    poses = data.dead_reckoning()
    lines = [
        f"VERTEX_SE2 {pid} {format_floats(x)}" for pid, x in zip(data.pose_ids, poses, strict=True)
    ]
    if landmark_tag == "EDGE_SE2_XY":
        first = {}
        for i in range(data.num_measurements):
            first.setdefault(int(data.measurement_landmark[i]), i)
        for lm, i in first.items():
            xy = compound_point(poses[data.measurement_step[i]], data.measurement_value[i])
            lines.append(f"VERTEX_XY {lm} {format_floats(xy)}")
    if np.all(data.prior_cov == 0.0):
        lines.append(f"FIX {data.pose_ids[0]}")
    else:
        e = _entries(data.prior_cov, information, f"{path}: prior")
        lines.append(
            f"EDGE_PRIOR_SE2 {data.pose_ids[0]} {format_floats(data.prior_mean)} {format_floats(e)}"
        )
    ids = data.pose_ids
    for k in range(1, data.num_poses):
        e = _entries(data.odometry_cov[k - 1], information, f"{path}: odometry step {k}")
        lines.append(
            f"EDGE_SE2 {ids[k - 1]} {ids[k]} {format_floats(data.odometry[k - 1])} "
            f"{format_floats(e)}"
        )
    for i in range(data.num_measurements):
        e = _entries(data.measurement_cov[i], information, f"{path}: measurement {i}")
        lm = data.measurement_landmark[i]
        lines.append(
            f"{landmark_tag} {ids[data.measurement_step[i]]} {lm} "
            f"{format_floats(data.measurement_value[i])} {format_floats(e)}"
        )
    return atomic_write_text(path, header + "\n".join(lines) + "\n")
