"""The g2o 2-D format with landmarks, read into and written from a :class:`Dataset`.

Tags (``I`` entries are the upper triangle of a matrix, row by row)::

    VERTEX_SE2  id x y theta              initial pose guess (pose 0's: the prior mean)
    VERTEX_XY   id x y                    initial guess of a landmark (ignored)
    EDGE_SE2    i j dx dy dtheta I*6      odometry i -> j in the frame of i
    EDGE_SE2_XY i l x y I*3               sighting of landmark l from pose i, in the frame of i
    LANDMARK2   i l x y I*3               the same sighting, landmark ids in their own number space
    BR          i l bearing range sb sr   range-bearing sighting (rad, m), standard deviations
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

from .. import models, spatial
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
    read_text_bytes,
    records,
)

__all__ = ["INFORMATION_KINDS", "g2o_text", "read_g2o", "write_g2o"]

INFORMATION_KINDS = ("information", "sqrt-information")

#: The comment line by which a file says that its ``EDGE_SE2`` and ``EDGE_PRIOR_SE2`` matrices
#: are the information of g2o's and GTSAM's error (in the frame of the measured relative pose,
#: and of the prior's mean), which :func:`g2o_text` writes; without it, a file's matrices are
#: read as the information of the odometry ``u`` itself (the convention of the landmark files
#: shipped with gtsam).
DECLARATION = "# dbnslam: EDGE_SE2 information in the frame of the measured relative pose"

_I3 = {f"I{n}": "float" for n in ("xx", "xy", "xt", "yy", "yt", "tt")}
_I2 = {f"I{n}": "float" for n in ("xx", "xy", "yy")}
_LAYOUTS = {
    "VERTEX_SE2": {"id": "int", "x": "float", "y": "float", "theta": "float"},
    "VERTEX_XY": {"id": "int", "x": "float", "y": "float"},
    "EDGE_SE2": {"i": "int", "j": "int", "dx": "float", "dy": "float", "dtheta": "float", **_I3},
    "EDGE_SE2_XY": {"i": "int", "l": "int", "x": "float", "y": "float", **_I2},
    "LANDMARK2": {"i": "int", "l": "int", "x": "float", "y": "float", **_I2},
    "BR": {
        "i": "int",
        "l": "int",
        "bearing": "float",
        "range": "float",
        "sb": "float",
        "sr": "float",
    },  # fmt: skip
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
    """Read a 2-D g2o file with landmarks into a :class:`Dataset` (relative-position, or
    range-bearing when its sightings are ``BR`` lines).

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
        elif tag == "BR":
            if not (vals[4] > 0 and vals[5] > 0):
                raise p.error("BR standard deviations must be positive")
            cov = np.diag(np.square(vals[4:6]))
            sightings.append((p, tag, vals[0], vals[1], vals[2:4], cov))
        else:
            cov = covariance_from_information(p, vals[4:], 2, information)
            sightings.append((p, tag, vals[0], vals[1], vals[2:4], cov))
    kinds = {tag == "BR" for _, tag, *_ in sightings}
    if len(kinds) > 1:
        first_br = next(p for p, tag, *_ in sightings if tag == "BR")
        raise first_br.error("BR (range-bearing) and relative-position sightings in one file")

    if _declared(path):  # back to the covariance of u (and of the prior's global perturbation)
        edges = [(p, i, j, u, _rotated(float(u[2]), cov)) for p, i, j, u, cov in edges]
        priors = [(p, pid, m, _rotated(float(m[2]), cov)) for p, pid, m, cov in priors]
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
        sensor="range-bearing" if kinds == {True} else "relative-position",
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


def _declared(path: Path) -> bool:
    """Whether the file carries :data:`DECLARATION` (as its own line)."""
    try:
        raw = read_text_bytes(path)  # read once already by records(): it fits the cap
    except DatasetError:
        return False
    return DECLARATION.encode() in raw.splitlines()


def _rotated(theta: float, cov) -> np.ndarray:
    """``J cov J^T``, ``J = blkdiag(R(theta), 1)``, symmetric: back from the frame of a relative
    pose of heading ``theta`` (or of the prior's mean) to ``u``'s (the global one), the inverse
    of :func:`dbnslam.models.odometry_cov_to_tangent` (its ``J^T`` is a rotation)."""
    J = spatial.global_from_tangent_jacobian(theta)
    out = J @ np.asarray(cov) @ J.T
    return 0.5 * (out + out.T)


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
    trailer: str = "",
) -> Path:
    """Write ``data`` as g2o (atomically), :func:`g2o_text`."""
    return atomic_write_text(path, g2o_text(data, path, information, landmark_tag, trailer))


def g2o_text(
    data: Dataset,
    path: str | os.PathLike = "<g2o>",
    information: str = "information",
    landmark_tag: str = "EDGE_SE2_XY",
    trailer: str = "",
) -> str:
    """``data`` as g2o text: vertices from dead reckoning, then the edges (``path`` names the
    file in errors).

    Read as written by GTSAM's ``readG2o(path, is3D=False)`` (every ``VERTEX_SE2``,
    ``VERTEX_XY`` and ``EDGE_SE2``, and range-bearing sightings as ``BR``) and by g2o.
    Relative-position sightings are ``EDGE_SE2_XY`` (g2o's ``EdgeSE2PointXY``: landmark ids
    share the vertex number space, so they must not collide with pose ids) or, with
    ``landmark_tag="LANDMARK2"``, a separate number space that only :func:`read_g2o` knows;
    GTSAM's reader skips both (it knows only ``BR`` and a lossy ``LANDMARK``).  Range-bearing
    sightings are ``BR i l bearing range sigma_bearing sigma_range`` (rad, m; a diagonal
    covariance only; landmark ids in their own number space, as GTSAM's ``L(l)``, and no
    ``VERTEX_XY``: GTSAM places each landmark from its first ``BR``).  A prior covariance of
    zero is written as ``FIX`` and any other as ``EDGE_PRIOR_SE2``, after the edges, then
    ``trailer`` (``#`` comment lines) and :data:`DECLARATION` last: GTSAM's reader reads no
    edge after a comment or a ``FIX`` line.
    Each ``EDGE_SE2`` carries the information of the error g2o and GTSAM compute (the relative
    pose's, ``(J Q J^T)^-1``, :func:`dbnslam.models.odometry_cov_to_tangent`), so that GTSAM's
    reader builds exactly the toolkit's factor; :func:`read_g2o` gives the same dataset back.
    """
    if information not in INFORMATION_KINDS:
        raise DatasetError(f"information must be one of {INFORMATION_KINDS}, got {information!r}")
    if landmark_tag not in ("EDGE_SE2_XY", "LANDMARK2"):
        raise DatasetError(f"landmark_tag must be EDGE_SE2_XY or LANDMARK2, got {landmark_tag!r}")
    edge = models.sensor_model(data.sensor).g2o_edge
    if edge is None:
        raise DatasetError(
            f"{path}: g2o sightings hold relative positions or bearing and range, not {data.sensor}"
        )
    if edge == "BR":
        off = data.measurement_cov[:, 0, 1]
        if np.any(off != 0.0):
            i = int(np.flatnonzero(off != 0.0)[0])
            raise DatasetError(
                f"{path}: measurement {i}: BR holds a diagonal bearing-range covariance; this "
                "one is correlated"
            )
        landmark_tag = "BR"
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
    if landmark_tag == "EDGE_SE2_XY":  # BR: GTSAM guesses each landmark from its first BR
        first = {}
        for i in range(data.num_measurements):
            first.setdefault(int(data.measurement_landmark[i]), i)
        for lm, i in first.items():
            xy = compound_point(poses[data.measurement_step[i]], data.measurement_value[i])
            lines.append(f"VERTEX_XY {lm} {format_floats(xy)}")
    ids = data.pose_ids
    # the information of g2o's and GTSAM's error, in the frame of the measured relative pose
    relative = models.odometry_cov_to_tangent_unchecked(data.odometry, data.odometry_cov)
    for k in range(1, data.num_poses):
        e = _entries(relative[k - 1], information, f"{path}: odometry step {k}")
        lines.append(
            f"EDGE_SE2 {ids[k - 1]} {ids[k]} {format_floats(data.odometry[k - 1])} "
            f"{format_floats(e)}"
        )
    for i in range(data.num_measurements):
        lm = data.measurement_landmark[i]
        if landmark_tag == "BR":
            sigmas = np.sqrt(np.diag(data.measurement_cov[i]))
            lines.append(
                f"BR {ids[data.measurement_step[i]]} {lm} "
                f"{format_floats(data.measurement_value[i])} {format_floats(sigmas)}"
            )
            continue
        e = _entries(data.measurement_cov[i], information, f"{path}: measurement {i}")
        lines.append(
            f"{landmark_tag} {ids[data.measurement_step[i]]} {lm} "
            f"{format_floats(data.measurement_value[i])} {format_floats(e)}"
        )
    if np.all(data.prior_cov == 0.0):  # after the edges: GTSAM's reader stops at FIX
        lines.append(f"FIX {data.pose_ids[0]}")
    else:
        body = models.prior_cov_to_tangent(data.prior_mean, data.prior_cov)
        e = _entries(body, information, f"{path}: prior")
        lines.append(
            f"EDGE_PRIOR_SE2 {data.pose_ids[0]} {format_floats(data.prior_mean)} {format_floats(e)}"
        )
    return "\n".join(lines) + "\n" + trailer + DECLARATION + "\n"
