"""Reading estimates from files (the formats of :mod:`dbnslam.estimates.formats`, documented
there), and :func:`load_estimate` / :func:`save_estimate` choosing the format by suffix.

Readers check everything before returning and name the file and the key or line of the first
problem.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from ..datasets.csvtable import CsvTable
from ..datasets.textio import (
    parse_float,
    require_regular_file,
    unescape_comment,
    upper_triangle_to_matrix,
)
from ..errors import DbnslamError, EstimateError
from ..joint import JointGaussian
from .estimate import Estimate
from .formats import (
    CSV_LANDMARK_COLUMNS,
    CSV_NIS_COLUMNS,
    CSV_POSE_COLUMNS,
    DISTRIBUTIONS,
    NPZ_JOINT_KEY,
    NPZ_KEYS,
    NPZ_REQUIRED,
    POSE_COV_NAMES,
    landmarks_path,
)
from .writers import save_estimate, write_estimate_csv, write_estimate_npz

__all__ = [
    "CSV_LANDMARK_COLUMNS",
    "CSV_POSE_COLUMNS",
    "NPZ_KEYS",
    "landmarks_path",
    "load_estimate",
    "read_estimate_csv",
    "read_estimate_npz",
    "save_estimate",
    "write_estimate_csv",
    "write_estimate_npz",
]

# ---------------------------------------------------------------------------------- NPZ


def read_estimate_npz(
    path: str | os.PathLike,
    name: str | None = None,
    distribution: str | None = None,
    strict: bool = True,
) -> Estimate:
    """Read an NPZ estimate (see the module docstring); ``name`` / ``distribution`` override
    the file's metadata.  ``strict=False`` also accepts pose covariances that are all NaN ("not
    computed", as an in-memory estimate may hold them; a saved comparison does)."""
    path = Path(path)
    require_regular_file(path, EstimateError)
    _check_zip(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except FileNotFoundError:
        raise EstimateError(f"{path}: no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise EstimateError(f"{path}: not a readable NPZ file ({exc})") from None
    if strict:
        _no_nan(path, "pose_cov", arrays.get("pose_cov", np.zeros(0)))
    joint_keys = {k for k in arrays if NPZ_JOINT_KEY.fullmatch(k)}
    if unknown := sorted(set(arrays) - set(NPZ_KEYS) - joint_keys):
        raise EstimateError(
            f"{path}: unexpected key {unknown[0]!r}; the keys are {', '.join(NPZ_KEYS)} "
            "and joint_mean_/joint_cov_/joint_landmark_ids_<row>"
        )
    if missing := [k for k in NPZ_REQUIRED if k not in arrays]:
        raise EstimateError(f"{path}: missing key {missing[0]!r}")
    meta = _npz_metadata(path, arrays.get("metadata"))
    joints = _npz_joints(path, arrays, joint_keys)
    name = name or meta.get("name") or path.stem
    distribution = distribution or meta.get("distribution") or "filtering"
    runtime = meta.get("runtime_s")
    try:
        return Estimate(
            name=name,
            distribution=distribution,
            pose_ids=arrays["pose_ids"],
            pose_mean=arrays["pose_mean"],
            pose_cov=_no_nan(path, "pose_cov", arrays["pose_cov"])
            if strict
            else arrays["pose_cov"],
            landmark_ids=arrays["landmark_ids"],
            landmark_mean=arrays["landmark_mean"],
            landmark_cov=arrays["landmark_cov"],
            final_cov=arrays.get("final_cov"),
            joints=joints,
            nis=arrays.get("nis"),
            nis_dof=arrays.get("nis_dof"),
            association=arrays.get("association"),
            runtime_s=float("nan") if runtime is None else runtime,
            metadata=meta.get("metadata") or {},
            source=str(path),
        )
    except EstimateError:
        raise
    except DbnslamError as exc:  # e.g. a JointGaussian with inconsistent shapes
        raise EstimateError(f"{path}: {exc}") from None


def _no_nan(path: Path, key: str, values: np.ndarray) -> np.ndarray:
    if values.dtype.kind == "f" and np.any(np.isnan(values)):
        i = int(np.argmax(np.any(np.isnan(values.reshape(len(values), -1)), axis=1)))
        raise EstimateError(f"{path}: {key}[{i}] holds NaN")
    return values


#: The most an NPZ estimate may inflate to (the sum of its members, uncompressed).
MAX_NPZ_BYTES = 2**30
#: The longest metadata JSON string an NPZ estimate may hold.
MAX_METADATA_CHARS = 10**7


def _check_zip(path: Path) -> None:
    """An NPZ is a zip archive of ``.npy`` members whose uncompressed size is bounded: a plain
    ``.npy`` named ``.npz`` or a zip bomb is refused before anything is inflated."""
    if not zipfile.is_zipfile(path):
        raise EstimateError(f"{path}: not a readable NPZ file (not a zip archive of .npy arrays)")
    try:
        with zipfile.ZipFile(path) as z:
            total = sum(info.file_size for info in z.infolist())
    except (OSError, zipfile.BadZipFile) as exc:
        raise EstimateError(f"{path}: not a readable NPZ file ({exc})") from None
    if total > MAX_NPZ_BYTES:
        raise EstimateError(
            f"{path}: inflates to {total} bytes, more than {MAX_NPZ_BYTES}; refusing to read it"
        )


def _npz_metadata(path: Path, raw) -> dict:
    if raw is None:
        return {}
    text = str(raw.item() if raw.ndim == 0 else raw)
    if len(text) > MAX_METADATA_CHARS:
        raise EstimateError(f"{path}: metadata is longer than {MAX_METADATA_CHARS} characters")
    try:
        meta = json.loads(text)
    except (ValueError, TypeError):
        raise EstimateError(f"{path}: metadata is not a JSON string") from None
    except RecursionError:
        raise EstimateError(f"{path}: metadata is nested too deeply to be read") from None
    if not isinstance(meta, dict):
        raise EstimateError(f"{path}: metadata must be a JSON object")
    if meta.get("distribution") not in (None, *DISTRIBUTIONS):
        raise EstimateError(
            f"{path}: metadata distribution must be one of {DISTRIBUTIONS}, "
            f"got {meta['distribution']!r}"
        )
    if meta.get("name") is not None and not isinstance(meta["name"], str):
        raise EstimateError(f"{path}: metadata name must be a string")
    runtime = meta.get("runtime_s")
    if runtime is not None and (isinstance(runtime, bool) or not isinstance(runtime, int | float)):
        raise EstimateError(f"{path}: metadata runtime_s must be a number of seconds")
    return meta


def _npz_joints(path: Path, arrays: dict, joint_keys: set[str]) -> dict:
    if "joint_steps" not in arrays:
        if joint_keys:
            raise EstimateError(f"{path}: {sorted(joint_keys)[0]!r} without 'joint_steps'")
        return {}
    steps = arrays["joint_steps"]
    if steps.ndim != 1 or (steps.size and steps.dtype.kind not in "iu"):
        raise EstimateError(f"{path}: joint_steps must be a 1-D integer array")
    wanted = {
        f"joint_{part}_{s}" for s in steps.tolist() for part in ("mean", "cov", "landmark_ids")
    }
    if missing := sorted(wanted - joint_keys):
        raise EstimateError(f"{path}: missing key {missing[0]!r} (listed in joint_steps)")
    if extra := sorted(joint_keys - wanted):
        raise EstimateError(f"{path}: key {extra[0]!r} is not listed in joint_steps")
    joints = {}
    for s in steps.tolist():
        ids = arrays[f"joint_landmark_ids_{s}"]
        if ids.ndim != 1 or (ids.size and ids.dtype.kind not in "iu"):
            raise EstimateError(f"{path}: joint_landmark_ids_{s} must be a 1-D integer array")
        mean, cov = arrays[f"joint_mean_{s}"], arrays[f"joint_cov_{s}"]
        if mean.dtype.kind != "f" or cov.dtype.kind != "f":
            raise EstimateError(f"{path}: joint_mean_{s} and joint_cov_{s} must be float arrays")
        try:
            joints[s] = JointGaussian(s, mean, cov, ids.astype(np.int64))
        except ValueError as exc:
            raise EstimateError(f"{path}: joint at row {s}: {exc}") from None
    return joints


# ---------------------------------------------------------------------------------- CSV


def read_estimate_csv(
    path: str | os.PathLike,
    landmarks: str | os.PathLike | None = None,
    name: str | None = None,
    distribution: str | None = None,
) -> Estimate:
    """Read a CSV estimate: poses from ``path``, landmarks from ``landmarks`` (default: the
    :func:`landmarks_path` beside it, if it exists).  ``name`` and ``distribution`` override
    the ``# name:`` / ``# distribution:`` comments (defaults: the file's stem, filtering)."""
    path = Path(path)
    poses = CsvTable(path, CSV_POSE_COLUMNS, CSV_NIS_COLUMNS, EstimateError)
    has_nis = "nis" in poses.header or "nis_dof" in poses.header
    if has_nis and not {"nis", "nis_dof"} <= set(poses.header):
        raise EstimateError(f"{path}: columns nis and nis_dof must be given together")
    if not poses.rows:
        raise EstimateError(f"{path}: no pose rows")
    ids, means, covs, nis, dof, lines = [], [], [], [], [], []
    for lineno, row in poses.rows:
        lines.append(lineno)
        ids.append(poses.integer(lineno, row, "pose_id"))
        means.append([poses.number(lineno, row, c) for c in ("x", "y", "theta")])
        covs.append(
            upper_triangle_to_matrix([poses.number(lineno, row, c) for c in POSE_COV_NAMES], 3)
        )
        if has_nis:
            dof.append(poses.integer(lineno, row, "nis_dof"))
            nis.append(poses.number(lineno, row, "nis", empty_ok=dof[-1] == 0))
    lm_path = _landmarks_file(path, poses.comments, landmarks)
    lm_ids, lm_mean, lm_cov, lm_lines = [], [], [], []
    if lm_path is not None:
        rows = CsvTable(lm_path, CSV_LANDMARK_COLUMNS, (), EstimateError)
        _check_pair(path, poses.comments, lm_path, rows.comments)
        for lineno, row in rows.rows:
            lm_lines.append(lineno)
            lm_ids.append(rows.integer(lineno, row, "landmark"))
            lm_mean.append([rows.number(lineno, row, c) for c in ("x", "y")])
            lm_cov.append(
                upper_triangle_to_matrix(
                    [rows.number(lineno, row, c) for c in ("cov_xx", "cov_xy", "cov_yy")], 2
                )
            )
    return Estimate(
        name=name or unescape_comment(poses.comments.get("name", "")) or path.stem,
        distribution=distribution or poses.comments.get("distribution") or "filtering",
        pose_ids=np.array(ids, dtype=np.int64),
        pose_mean=np.array(means),
        pose_cov=np.array(covs),
        landmark_ids=np.array(lm_ids, dtype=np.int64),
        landmark_mean=np.array(lm_mean).reshape(-1, 2),
        landmark_cov=np.array(lm_cov).reshape(-1, 2, 2),
        nis=np.array(nis) if has_nis else None,
        nis_dof=np.array(dof, dtype=np.int64) if has_nis else None,
        runtime_s=_runtime(path, poses.comments),
        source=str(path),
        lines={"pose_ids": (str(path), lines), "landmark_ids": (str(lm_path), lm_lines)},
    )


def _landmarks_file(path: Path, comments: dict, given) -> Path | None:
    """The landmarks file of the CSV estimate ``path``: ``given``, else the one its
    ``# landmarks:`` comment names (``none``: no landmarks, whatever lies beside it), else - a
    file another program wrote - ``<stem>.landmarks.csv`` when it exists."""
    if given is not None:
        return Path(given)
    named = comments.get("landmarks")
    if named is None:
        beside = landmarks_path(path)
        return beside if beside.exists() else None
    if named == "none":
        return None
    if named == "given":
        raise EstimateError(
            f"{path}: its landmarks were written to another folder; pass landmarks= their file"
        )
    if Path(named).is_absolute() or ".." in Path(named).parts:
        raise EstimateError(f"{path}: '# landmarks: {named}' must name a file beside it")
    target = path.parent / named
    if not target.exists():
        raise EstimateError(f"{path}: its landmarks file {target} is missing")
    return target


def _check_pair(path: Path, comments: dict, lm_path: Path, lm_comments: dict) -> None:
    """The poses and the landmarks of a CSV estimate must be of one save (the same ``# run:``
    token when the toolkit wrote either)."""
    mine, theirs = comments.get("run"), lm_comments.get("run")
    if mine == theirs:
        return
    raise EstimateError(
        f"{lm_path}: belongs to another save than {path} (run {theirs or 'none'} against "
        f"{mine or 'none'}): a landmarks file left from an earlier run, or a write that was "
        "interrupted; save the estimate again"
    )


def _runtime(path: Path, comments: dict) -> float:
    """``# runtime_s:`` of a CSV estimate (NaN without it)."""
    text = comments.get("runtime_s")
    if text is None:
        return float("nan")
    value = parse_float(text)
    if value is None or value < 0:
        raise EstimateError(f"{path}: '# runtime_s: {text}' is not a duration in seconds")
    return value


# ---------------------------------------------------------------------------------- both


def load_estimate(
    path: str | os.PathLike,
    *,
    name: str | None = None,
    distribution: str | None = None,
    landmarks: str | os.PathLike | None = None,
) -> Estimate:
    """Read an estimate written by :meth:`Estimate.save` or by another program (``.npz`` or
    ``.csv``; see the module docstring for both formats)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        if landmarks is not None:
            raise EstimateError(f"{path}: 'landmarks' applies to CSV estimates only")
        return read_estimate_npz(path, name=name, distribution=distribution)
    if suffix == ".csv":
        return read_estimate_csv(path, landmarks=landmarks, name=name, distribution=distribution)
    raise EstimateError(f"{path}: unknown estimate format {suffix!r}; expected .npz or .csv")
