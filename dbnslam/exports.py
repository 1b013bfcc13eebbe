"""Trajectories and DBNs in the files other tools read: TUM and KITTI (evo, ROS users), g2o
(g2o and Ceres users).

Formats (planar poses ``[x, y, theta]`` in metres and radians, global frame; DESIGN.md):

``tum``
    One pose per line, ``timestamp x y 0 qx qy qz qw``, space separated, the yaw as the unit
    quaternion ``(0, 0, sin(theta/2), cos(theta/2))``: exactly the 8 columns evo's TUM reader
    accepts.  The timestamp is the pose id (the step index for simulated worlds) unless given.
    An estimate's covariances go to a sidecar ``F.cov.csv`` (timestamp, then the upper triangle
    of the global 3x3 pose covariance, units in its header), since evo's reader takes no more
    columns.
``kitti``
    One pose per line, the 3x4 matrix ``[R | t]`` row by row, ``R`` the rotation by ``theta``
    about z and ``t = (x, y, 0)``.  KITTI has no timestamps: line ``i`` is row ``i``.
``g2o``
    The dataset's DBN itself (:func:`dbnslam.datasets.write_g2o`): vertices, odometry and
    sightings with their information; :func:`dbnslam.datasets.read_g2o` reads it back.

TUM and KITTI files start with a ``#`` comment line saying what they hold (evo skips it); a g2o
file ends with it (GTSAM's reader reads no edge after a comment).  A later export replaces a
file only when the folder's record proves the toolkit wrote it, as it is now
(:mod:`dbnslam.owned`); a TUM file and its sidecar are written as one unit.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from .datasets import g2o_text
from .errors import DbnslamError
from .owned import file_problem, remove_owned, write_unit
from .text import printable

__all__ = [
    "FORMATS",
    "SUFFIXES",
    "format_for",
    "ExportError",
    "check_export_target",
    "cov_sidecar_path",
    "export_estimate",
    "export_truth",
    "kitti_rows",
    "tum_rows",
    "write_kitti",
    "write_tum",
]

#: The export formats, by the name ``--format`` takes.
FORMATS = ("tum", "kitti", "g2o")

#: The columns of a TUM covariance sidecar after the timestamp (m^2, m^2 rad, rad^2).
COV_COLUMNS = ("cxx", "cxy", "cxt", "cyy", "cyt", "ctt")


class ExportError(DbnslamError):
    """An export that cannot be written as asked (format, target, missing truth)."""


def cov_sidecar_path(path: str | os.PathLike) -> Path:
    """The covariance sidecar of the TUM file ``path``: ``path`` with ``.cov.csv`` appended."""
    path = Path(path)
    return path.with_name(path.name + ".cov.csv")


def _text(value: float) -> str:
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def _poses(poses, where: str) -> np.ndarray:
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 3 or not len(poses):
        raise ExportError(f"{where}: poses must have shape (n, 3) with n >= 1, got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        row = int(np.flatnonzero(~np.all(np.isfinite(poses), axis=1))[0])
        raise ExportError(f"{where}: pose row {row} is not finite")
    return poses


def tum_rows(poses, stamps) -> np.ndarray:
    """``(n, 8)`` TUM rows ``timestamp x y z qx qy qz qw`` of planar ``poses`` ``(n, 3)``."""
    poses = np.asarray(poses, dtype=float)
    half = poses[:, 2] / 2.0
    zero = np.zeros(len(poses))
    return np.column_stack(
        [stamps, poses[:, 0], poses[:, 1], zero, zero, zero, np.sin(half), np.cos(half)]
    )


def kitti_rows(poses) -> np.ndarray:
    """``(n, 12)`` KITTI rows (``[R | t]`` row-major) of planar ``poses`` ``(n, 3)``."""
    poses = np.asarray(poses, dtype=float)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    zero, one = np.zeros(len(poses)), np.ones(len(poses))
    return np.column_stack(
        [c, -s, zero, poses[:, 0], s, c, zero, poses[:, 1], zero, zero, one, zero]
    )


def _lines(rows: np.ndarray) -> str:
    return "".join(" ".join(map(_text, row)) + "\n" for row in rows)


def _header(what: str) -> str:
    return f"# {printable(what)} (written by dbnslam)\n"


def check_export_target(path, fmt: str) -> None:
    """Refuse, before any work, an export of ``fmt`` to ``path`` that :mod:`dbnslam.owned`
    would refuse (a user's file, a report's, a suffix the format is not written as)."""
    kind = _format(fmt)  # the owned.py kind of each format is its name
    targets = [(Path(path), kind)]
    if kind == "tum":
        targets.append((cov_sidecar_path(path), "covariance"))
    for target, k in targets:
        if (why := file_problem(target, k)) is not None:
            raise ExportError(f"{target}: {why}; refusing to write it (choose another --out)")


def _stamps(stamps, n: int, where: str) -> np.ndarray:
    stamps = np.asarray(stamps, dtype=float)
    if stamps.shape != (n,) or not np.all(np.isfinite(stamps)):
        raise ExportError(
            f"{where}: timestamps must be {n} finite numbers, got shape {stamps.shape}"
        )
    if n > 1 and np.any(np.diff(stamps) <= 0):
        row = int(np.flatnonzero(np.diff(stamps) <= 0)[0]) + 1
        raise ExportError(f"{where}: timestamps must increase (row {row})")
    return stamps


def write_tum(path, poses, stamps, cov=None, what: str = "poses") -> list[Path]:
    """Write planar ``poses`` ``(n, 3)`` at ``stamps`` ``(n,)`` as a TUM file, and their global
    covariances ``cov`` ``(n, 3, 3)`` (m^2, rad^2), when given, to :func:`cov_sidecar_path`.

    Both files are written as one unit (:func:`dbnslam.owned.write_unit`); nothing is written
    when either target is refused.  Without ``cov`` a sidecar the toolkit wrote there earlier
    is removed (it belonged to other poses); a user's file is never touched.  Returns the paths
    written (the TUM file first)."""
    path = Path(path)
    poses = _poses(poses, str(path))
    stamps = _stamps(stamps, len(poses), str(path))
    check_export_target(path, "tum")
    out = io.StringIO()
    out.write(_header(f"{what}: TUM, timestamp x y z qx qy qz qw (m, unit quaternion)"))
    out.write(_lines(tum_rows(poses, stamps)))
    files = [(path, out.getvalue(), "tum")]
    sidecar = cov_sidecar_path(path)
    if cov is not None:
        cov = np.asarray(cov, dtype=float)
        if cov.shape != (len(poses), 3, 3):
            raise ExportError(f"{path}: covariances must have shape ({len(poses)}, 3, 3)")
        iu = np.triu_indices(3)
        out = io.StringIO()
        out.write(_header(f"{what}: global pose covariances of {path.name}"))
        out.write("# units: cxx cxy cyy m^2; cxt cyt m rad; ctt rad^2; timestamp as the TUM file\n")
        out.write("timestamp," + ",".join(COV_COLUMNS) + "\n")
        for stamp, c in zip(stamps, cov, strict=True):
            out.write(_text(stamp) + "," + ",".join(map(_text, c[iu])) + "\n")
        files.append((sidecar, out.getvalue(), "covariance"))
    written = write_unit(files, ExportError)
    if cov is None:
        remove_owned(sidecar)  # a sidecar of earlier poses never stays beside these
    return written


def write_kitti(path, poses, what: str = "poses") -> list[Path]:
    """Write planar ``poses`` ``(n, 3)`` as a KITTI pose file (atomically); returns ``[path]``."""
    path = Path(path)
    poses = _poses(poses, str(path))
    check_export_target(path, "kitti")
    header = _header(f"{what}: KITTI, [R | t] row-major, planar (z = 0)")
    return write_unit([(path, header + _lines(kitti_rows(poses)), "kitti")], ExportError)


#: The suffixes that name a format.
SUFFIXES = {".tum": "tum", ".kitti": "kitti", ".g2o": "g2o"}


def format_for(path, fmt: str | None = None) -> str:
    """The format of an export to ``path``: ``fmt`` when given (refused when the suffix names
    another: ``e.kitti`` is never written as TUM), else the suffix's (:data:`SUFFIXES`), else
    ``"tum"``."""
    implied = SUFFIXES.get(Path(path).suffix.lower())
    if fmt is None:
        return implied or "tum"
    fmt = _format(fmt)
    if implied is not None and implied != fmt:
        raise ExportError(
            f"{path}: the suffix says {implied} but --format is {fmt}; rename the file or drop "
            "--format"
        )
    return fmt


def _format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}")
    return fmt


def export_estimate(estimate, path, fmt: str = "tum", stamps=None) -> list[Path]:
    """Write an :class:`~dbnslam.estimates.Estimate`'s poses as ``fmt`` (``"tum"`` or
    ``"kitti"``); returns the paths written.

    TUM timestamps are ``stamps`` ``(P,)`` or else the pose ids.  The covariance sidecar is
    written when every pose covariance was computed; otherwise it is left out (and a stale
    sidecar this toolkit wrote is removed), which ``estimate.pose_cov`` being NaN says."""
    fmt = _format(fmt)
    what = f"estimate {estimate.name} ({estimate.distribution})"
    if fmt == "g2o":
        raise ExportError(
            f"{path}: g2o holds a dataset's DBN, not an estimate; export the dataset "
            "(--dataset D --format g2o)"
        )
    if fmt == "kitti":
        return write_kitti(path, estimate.pose_mean, what)
    stamps = estimate.pose_ids if stamps is None else stamps
    has_cov = not np.any(np.isnan(estimate.pose_cov))
    return write_tum(path, estimate.pose_mean, stamps, estimate.pose_cov if has_cov else None, what)


def export_truth(data, path, fmt: str = "tum", stamps=None) -> list[Path]:
    """Write a dataset's true poses as ``fmt`` (TUM timestamps: ``stamps`` or the pose ids);
    a dataset without truth is refused."""
    fmt = _format(fmt)
    if data.truth is None:
        raise ExportError(f"{path}: dataset {data.name!r} has no ground truth to export")
    if fmt == "g2o":
        raise ExportError(f"{path}: g2o holds the DBN, not the truth; use tum or kitti")
    what = f"ground truth of {data.name}"
    if fmt == "kitti":
        return write_kitti(path, data.truth.poses, what)
    return write_tum(
        path, data.truth.poses, data.pose_ids if stamps is None else stamps, None, what
    )


def export_dataset(data, path, information: str = "information") -> list[Path]:
    """Write a dataset's DBN as g2o (:func:`dbnslam.datasets.g2o_text`: GTSAM's ``readG2o``
    and g2o read it), refusing a file the toolkit did not write; landmark ids get their own
    number space when they clash with pose ids (``LANDMARK2``, which only
    :func:`dbnslam.datasets.read_g2o` reads: relabel the landmarks for g2o)."""
    path = Path(path)
    check_export_target(path, "g2o")
    clash = bool(set(data.landmark_ids.tolist()) & set(data.pose_ids.tolist()))
    tag = "LANDMARK2" if clash else "EDGE_SE2_XY"
    trailer = _header(f"DBN of {data.name}: g2o, {information} matrices")
    text = g2o_text(data, path, information=information, landmark_tag=tag, trailer=trailer)
    return write_unit([(path, text, "g2o")], ExportError)
