"""The estimate file formats: NPZ (everything) and CSV (poses, optionally landmarks).

NPZ keys (arrays; shapes with ``P`` poses and ``n`` landmarks, global frame, metres/radians):

=====================  ===================  ==============================================
key                    shape                meaning
=====================  ===================  ==============================================
``pose_ids``           ``(P,)`` int         the dataset's pose ids, in the dataset's order
``pose_mean``          ``(P, 3)``           ``[x, y, theta]``
``pose_cov``           ``(P, 3, 3)``        covariance of each pose
``landmark_ids``       ``(n,)`` int         landmark ids
``landmark_mean``      ``(n, 2)``           ``[mx, my]`` at the end
``landmark_cov``       ``(n, 2, 2)``        covariance of each landmark
``final_cov``          ``(3+2n, 3+2n)``     optional: joint over (last pose, landmarks)
``nis``, ``nis_dof``   ``(P,)``, ``(P,)``   optional: NIS of each step and its dof
``association``        ``(M,)`` int         optional: landmark of each measurement, -1 none
``joint_steps``        ``(J,)`` int         optional: rows with a joint; for each row ``s``
``joint_mean_<s>``     ``(3+2m,)``          ... its mean,
``joint_cov_<s>``      ``(3+2m, 3+2m)``     ... covariance
``joint_landmark_ids_<s>``  ``(m,)`` int    ... and landmarks
``metadata``           0-d string           JSON: ``name``, ``distribution``, ``runtime_s``, ...
=====================  ===================  ==============================================

CSV, for estimators that log poses: a header and one row per pose,
``pose_id,x,y,theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta`` and optionally
``nis,nis_dof`` (``nis`` may be empty where ``nis_dof`` is 0); landmarks in a second file
``landmark,x,y,cov_xx,cov_xy,cov_yy``, by default the one beside it named
``<stem>.landmarks.csv``.  Lines starting with ``#`` before the header may carry
``# name: ...``, ``# distribution: filtering|smoothed`` and ``# runtime_s: ...``.  The toolkit
also writes ``# landmarks: NAME`` (or ``none``) and ``# run: TOKEN`` in the poses file and
``# run: TOKEN`` in the landmarks file: the two are one save, and a pair whose tokens differ
is refused.  Numbers are plain decimal or scientific (``1.5``, ``-2e-3``); ids are integers.

Readers check everything before returning and name the file and the key or line of the first
problem; writers go through a temporary file, so a file is never half-written.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

__all__ = [
    "CSV_LANDMARK_COLUMNS",
    "CSV_NIS_COLUMNS",
    "CSV_POSE_COLUMNS",
    "DISTRIBUTIONS",
    "NPZ_JOINT_KEY",
    "NPZ_KEYS",
    "NPZ_OPTIONAL",
    "NPZ_REQUIRED",
    "POSE_COV_NAMES",
    "landmarks_path",
]

#: What an estimate's per-pose distribution is: after step ``k``'s data (a filter's) or given
#: all the data (a smoother's).
DISTRIBUTIONS = ("filtering", "smoothed")

#: The upper triangle of a pose covariance, row first, as CSV columns.
POSE_COV_NAMES = ("cov_xx", "cov_xy", "cov_xtheta", "cov_yy", "cov_ytheta", "cov_thetatheta")

NPZ_REQUIRED = (
    "pose_ids",
    "pose_mean",
    "pose_cov",
    "landmark_ids",
    "landmark_mean",
    "landmark_cov",
)
NPZ_OPTIONAL = ("final_cov", "nis", "nis_dof", "association", "joint_steps", "metadata")
NPZ_KEYS = NPZ_REQUIRED + NPZ_OPTIONAL
NPZ_JOINT_KEY = re.compile(r"joint_(mean|cov|landmark_ids)_(\d+)")

CSV_POSE_COLUMNS = ("pose_id", "x", "y", "theta", *POSE_COV_NAMES)
CSV_NIS_COLUMNS = ("nis", "nis_dof")
CSV_LANDMARK_COLUMNS = ("landmark", "x", "y", "cov_xx", "cov_xy", "cov_yy")


def landmarks_path(path: str | os.PathLike) -> Path:
    """Where the landmarks of the CSV estimate ``path`` live: ``<stem>.landmarks.csv``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.landmarks.csv")
