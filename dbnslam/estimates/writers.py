"""Writing estimates to files (the formats of :mod:`dbnslam.estimates.formats`); every writer
goes through a temporary file, so a file is never half-written."""

from __future__ import annotations

import csv
import io
import json
import os
import secrets
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..datasets.textio import comment_text
from ..errors import EstimateError
from ..owned import remove_owned, write_unit
from .formats import CSV_LANDMARK_COLUMNS, CSV_NIS_COLUMNS, CSV_POSE_COLUMNS, landmarks_path

if TYPE_CHECKING:  # the type only: the estimate module imports this one
    from .estimate import Estimate

__all__ = ["save_estimate", "write_estimate_csv", "write_estimate_npz"]


def write_estimate_npz(
    estimate: Estimate, path: str | os.PathLike, overwrite: bool = False
) -> Path:
    """Write every field of ``estimate`` to ``path`` (compressed NPZ), atomically; a file
    there that the toolkit did not write (:mod:`dbnslam.owned`) is refused unless
    ``overwrite``."""
    arrays = {
        "pose_ids": estimate.pose_ids,
        "pose_mean": estimate.pose_mean,
        "pose_cov": estimate.pose_cov,
        "landmark_ids": estimate.landmark_ids,
        "landmark_mean": estimate.landmark_mean,
        "landmark_cov": estimate.landmark_cov,
    }
    if estimate.final_cov is not None:
        arrays["final_cov"] = estimate.final_cov
    if estimate.nis is not None:
        arrays["nis"], arrays["nis_dof"] = estimate.nis, estimate.nis_dof
    if estimate.association is not None:
        arrays["association"] = estimate.association
    if estimate.joints:
        arrays["joint_steps"] = np.array(list(estimate.joints), dtype=np.int64)
        for row, joint in estimate.joints.items():
            arrays[f"joint_mean_{row}"] = joint.mean
            arrays[f"joint_cov_{row}"] = joint.cov
            arrays[f"joint_landmark_ids_{row}"] = joint.landmark_ids
    meta = {
        "name": estimate.name,
        "distribution": estimate.distribution,
        "runtime_s": None if np.isnan(estimate.runtime_s) else estimate.runtime_s,
        "written_by": "dbnslam",
        **{"metadata": _jsonable(estimate.metadata)},
    }
    arrays["metadata"] = np.array(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    (written,) = write_unit([(path, buffer.getvalue(), "estimate")], EstimateError, overwrite)
    return written


def _jsonable(value):
    """``value`` with numpy scalars and arrays turned into JSON types (others as text)."""
    return json.loads(
        json.dumps(value, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v))
    )


def _format(value: float) -> str:
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def write_estimate_csv(
    estimate: Estimate,
    path: str | os.PathLike,
    landmarks: str | os.PathLike | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Write the poses of ``estimate`` to ``path`` and its landmarks to ``landmarks`` (default
    :func:`landmarks_path`; not written when there are none), atomically; returns the paths.

    The two files are one unit: both carry the same random ``# run:`` token, and the poses file
    names its landmarks file (``# landmarks: NAME``, or ``none``), so a landmarks file left from
    another run is refused when read, never mixed in.  Both are written as one unit
    (:func:`dbnslam.owned.write_unit`: both temporaries, the renames, the record last); a file
    there that the toolkit did not write is refused unless ``overwrite``.  Saving an estimate
    without landmarks removes the companion ``<stem>.landmarks.csv`` when the toolkit's record
    proves it wrote it, and never touches one it did not write.

    The CSV format carries no joint covariance: ``final_cov`` and ``joints`` are not kept."""
    path = Path(path)
    token = secrets.token_hex(8)
    lm_path = Path(landmarks) if landmarks is not None else landmarks_path(path)
    if np.any(np.isnan(estimate.pose_cov)):
        i = int(np.argmax(np.any(np.isnan(estimate.pose_cov), axis=(1, 2))))
        raise EstimateError(
            f"{path}: pose covariance of pose {estimate.pose_ids[i]} was not computed; "
            "a CSV estimate needs all of them"
        )
    header = list(CSV_POSE_COLUMNS) + (list(CSV_NIS_COLUMNS) if estimate.nis is not None else [])
    out = io.StringIO()
    out.write(f"# name: {comment_text(estimate.name)}\n# distribution: {estimate.distribution}\n")
    if estimate.runtime_s == estimate.runtime_s:  # not NaN
        out.write(f"# runtime_s: {_format(estimate.runtime_s)}\n")
    beside = lm_path.parent.resolve() == path.parent.resolve()
    named = "none" if not len(estimate.landmark_ids) else (lm_path.name if beside else "given")
    out.write(f"# landmarks: {named}\n# run: {token}\n")
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    iu = np.triu_indices(3)
    for i in range(estimate.num_poses):
        row = [str(int(estimate.pose_ids[i]))]
        row += [_format(v) for v in estimate.pose_mean[i]]
        row += [_format(v) for v in estimate.pose_cov[i][iu]]
        if estimate.nis is not None:
            dof = int(estimate.nis_dof[i])
            row += ["" if dof == 0 else _format(estimate.nis[i]), str(dof)]
        writer.writerow(row)
    poses_text = out.getvalue()
    files = [(path, poses_text, "estimate")]
    if len(estimate.landmark_ids):
        out = io.StringIO()
        out.write(f"# poses: {path.name}\n# run: {token}\n")
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(CSV_LANDMARK_COLUMNS)
        for j, m, c in zip(
            estimate.landmark_ids, estimate.landmark_mean, estimate.landmark_cov, strict=True
        ):
            writer.writerow([str(int(j)), *map(_format, m), *map(_format, c[np.triu_indices(2)])])
        files.append((lm_path, out.getvalue(), "landmarks"))
    written = write_unit(files, EstimateError, overwrite)
    if not len(estimate.landmark_ids):
        remove_owned(lm_path)  # a stale companion of an earlier save, never a user's file
    return written


def save_estimate(
    estimate: Estimate, path: str | os.PathLike, overwrite: bool = False
) -> list[Path]:
    """Write ``estimate`` as NPZ or CSV, chosen by the suffix of ``path``; a file there (or a
    landmarks file beside a CSV) that the toolkit did not write is refused unless
    ``overwrite``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return [write_estimate_npz(estimate, path, overwrite)]
    if suffix == ".csv":
        return write_estimate_csv(estimate, path, overwrite=overwrite)
    raise EstimateError(f"{path}: unknown estimate format {suffix!r}; expected .npz or .csv")
