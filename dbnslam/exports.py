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

Every file starts with ``#`` comment lines (which evo, g2o and GTSAM skip) carrying a random
``# run:`` token: that is how a later export knows a file is one it wrote and may replace it.
A file the toolkit did not write is never replaced (the rule of ``--out``).
"""

from __future__ import annotations

import io
import os
import secrets
from pathlib import Path

import numpy as np

from .datasets import write_g2o
from .datasets.textio import atomic_write_text
from .errors import DbnslamError
from .outputs import replace_problem
from .text import printable

__all__ = [
    "FORMATS",
    "ExportError",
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


def _header(token: str, what: str) -> str:
    return f"# {printable(what)}\n# run: {token} (written by dbnslam)\n"


def _check_targets(paths: list[Path]) -> None:
    for target in paths:
        if (why := replace_problem(target)) is not None:
            raise ExportError(
                f"{target}: {why}; refusing to replace it (choose another --out or remove it)"
            )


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

    Both files are written atomically; nothing is written when either target is a file the
    toolkit did not write.  Returns the paths written (the TUM file first)."""
    path = Path(path)
    poses = _poses(poses, str(path))
    stamps = _stamps(stamps, len(poses), str(path))
    targets = [path] + ([cov_sidecar_path(path)] if cov is not None else [])
    _check_targets(targets)
    token = secrets.token_hex(8)
    out = io.StringIO()
    out.write(_header(token, f"{what}: TUM, timestamp x y z qx qy qz qw (m, unit quaternion)"))
    out.write(_lines(tum_rows(poses, stamps)))
    texts = [out.getvalue()]
    if cov is not None:
        cov = np.asarray(cov, dtype=float)
        if cov.shape != (len(poses), 3, 3):
            raise ExportError(f"{path}: covariances must have shape ({len(poses)}, 3, 3)")
        iu = np.triu_indices(3)
        out = io.StringIO()
        out.write(_header(token, f"{what}: global pose covariances of {path.name}"))
        out.write("# units: cxx cxy cyy m^2; cxt cyt m rad; ctt rad^2; timestamp as the TUM file\n")
        out.write("timestamp," + ",".join(COV_COLUMNS) + "\n")
        for stamp, c in zip(stamps, cov, strict=True):
            out.write(_text(stamp) + "," + ",".join(map(_text, c[iu])) + "\n")
        texts.append(out.getvalue())
    return [atomic_write_text(p, t) for p, t in zip(targets, texts, strict=True)]


def write_kitti(path, poses, what: str = "poses") -> list[Path]:
    """Write planar ``poses`` ``(n, 3)`` as a KITTI pose file (atomically); returns ``[path]``."""
    path = Path(path)
    poses = _poses(poses, str(path))
    _check_targets([path])
    header = _header(secrets.token_hex(8), f"{what}: KITTI, [R | t] row-major, planar (z = 0)")
    return [atomic_write_text(path, header + _lines(kitti_rows(poses)))]


def _format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; choose from {', '.join(FORMATS)}")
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
    written = write_tum(
        path, estimate.pose_mean, stamps, estimate.pose_cov if has_cov else None, what
    )
    sidecar = cov_sidecar_path(path)
    if not has_cov and sidecar.is_file() and _ours(sidecar):
        sidecar.unlink()  # a stale sidecar of an earlier export, never a user's file
    return written


def _ours(path: Path) -> bool:
    return replace_problem(path) is None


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
    """Write a dataset's DBN as g2o (:func:`dbnslam.datasets.write_g2o`), refusing a file the
    toolkit did not write; landmark ids get their own number space when they clash with pose
    ids (``LANDMARK2``)."""
    path = Path(path)
    _check_targets([path])
    clash = bool(set(data.landmark_ids.tolist()) & set(data.pose_ids.tolist()))
    tag = "LANDMARK2" if clash else "EDGE_SE2_XY"
    header = _header(secrets.token_hex(8), f"DBN of {data.name}: g2o, {information} matrices")
    return [write_g2o(data, path, information=information, landmark_tag=tag, header=header)]
