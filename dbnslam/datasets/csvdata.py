"""Your own data as one CSV file: the DBN's inputs, and ground truth when there is one.

One row per record, one header for all (cells a record does not use stay empty)::

    # sensor: relative-position              (or range-bearing, range; default relative-position)
    # name: my-run                           (optional; default: the file's stem)
    record,pose_id,landmark,v1,v2,v3,c11,c12,c13,c22,c23,c33[,true_landmark]
    prior,0,,0,0,0,1e-4,0,0,1e-4,0,1e-6
    odometry,1,,0.5,0,0.1,2.5e-3,0,0,4e-4,0,1e-4
    measurement,1,7,2.0,0.5,,0.01,0,,0.01,,
    measurement,1,,3.1,-1.2,,0.01,0,,0.01,,
    true_pose,0,,0,0,0,,,,,,
    true_landmark,,7,2.5,0.7,,,,,,,

=================  =========  =========  ================================================
record             pose_id    landmark   values ``v`` and covariance ``c`` (upper triangle)
=================  =========  =========  ================================================
``prior``          pose 0     empty      ``p(x_0)``: mean ``[x, y, theta]``, covariance 3x3
``odometry``       new pose   empty      ``u_k = [dx, dy, dtheta]`` in the frame of the
                                         previous pose (the row before), ``Q_k`` 3x3
``measurement``    its pose   id/empty   ``z``: ``[forward, left]`` (relative-position) or
                                         ``[bearing, range]`` (range-bearing), ``v1, v2``;
                                         ``R`` in ``c11, c12, c22``; empty landmark: unknown.
                                         Range-only (``# sensor: range``): the range in
                                         ``v1``, its variance in ``c11``, the rest empty
``true_pose``      pose       empty      true ``[x, y, theta]`` (all poses or none)
``true_landmark``  empty      id         true ``[x, y]`` in ``v1, v2``
=================  =========  =========  ================================================

Exactly one ``prior``; ``odometry`` rows in the order of the chain, each into a new pose id;
``measurement`` rows from any pose of the file, kept in file order within a pose.  The optional
``true_landmark`` column gives, for a measurement, the landmark it truly came from (for data
whose association is unknown); once any measurement has one, an empty cell or ``-1`` marks
clutter (a measurement of no landmark).  Units: metres, radians; covariances in the same
units squared.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..models import sensor_kinds, sensor_model
from .csvtable import CsvTable
from .schema import UNKNOWN, Dataset, GroundTruth
from .textio import (
    MAX_ID,
    atomic_write_text,
    check_covariances,
    comment_text,
    matrix_to_upper_triangle,
    unescape_comment,
    upper_triangle_to_matrix,
)

__all__ = ["CSV_COLUMNS", "RECORDS", "read_csv_dataset", "write_csv_dataset"]

_COV3 = ("c11", "c12", "c13", "c22", "c23", "c33")
_COV2 = ("c11", "c12", "c22")
CSV_COLUMNS = ("record", "pose_id", "landmark", "v1", "v2", "v3", *_COV3)
#: Cells each record uses (every other cell of its row must be empty).
RECORDS = {
    "prior": ("pose_id", "v1", "v2", "v3", *_COV3),
    "odometry": ("pose_id", "v1", "v2", "v3", *_COV3),
    "measurement": ("pose_id", "landmark", "v1", "v2", *_COV2, "true_landmark"),
    "true_pose": ("pose_id", "v1", "v2", "v3"),
    "true_landmark": ("landmark", "v1", "v2"),
}
_OPTIONAL_CELLS = {("measurement", "landmark"), ("measurement", "true_landmark")}
#: The cells of a range-only measurement (``# sensor: range``): one value, one variance.
_RANGE_CELLS = ("pose_id", "landmark", "v1", "c11", "true_landmark")


def read_csv_dataset(path: str | os.PathLike, name: str | None = None) -> Dataset:
    """Read the CSV dataset format (module docstring); every problem is a
    :class:`~dbnslam.errors.DatasetError` naming the file and line, and nothing is returned
    half-read."""
    path = Path(path)
    table = CsvTable(path, CSV_COLUMNS, ("true_landmark",), DatasetError)
    sensor = table.comments.get("sensor", "relative-position")
    if sensor not in sensor_kinds():
        raise DatasetError(f"{path}: '# sensor: {sensor}' is not one of {sensor_kinds()}")
    d = sensor_model(sensor).dim  # the measurement's dimension
    prior, odometry, sightings, true_poses, true_lms = None, [], [], {}, {}
    for lineno, row in table.rows:
        kind = row["record"]
        where = f"{path}:{lineno}: {kind}"
        if kind not in RECORDS:
            raise DatasetError(
                f"{path}:{lineno}: unknown record {kind!r}, expected one of {', '.join(RECORDS)}"
            )
        used = _RANGE_CELLS if kind == "measurement" and d == 1 else RECORDS[kind]
        for column in table.header[1:]:
            if column not in used and row[column] != "":
                raise DatasetError(f"{where}: column {column} must be empty for this record")
            if column in used and row[column] == "" and (kind, column) not in _OPTIONAL_CELLS:
                raise DatasetError(f"{where}: column {column} is empty")

        def num(c, lineno=lineno, row=row):
            return table.number(lineno, row, c)

        def ident(c, lineno=lineno, row=row, where=where):
            value = table.integer(lineno, row, c)
            if not 0 <= value <= MAX_ID:
                raise DatasetError(
                    f"{where}: column {c} is {value}, expected an id in 0..{MAX_ID} (GTSAM keys)"
                )
            return value

        if kind in ("prior", "odometry"):
            rec = (
                lineno,
                ident("pose_id"),
                [num(c) for c in ("v1", "v2", "v3")],
                upper_triangle_to_matrix([num(c) for c in _COV3], 3),
            )
            if kind == "prior":
                if prior is not None:
                    raise DatasetError(f"{where}: a second prior (the first is on line {prior[0]})")
                prior = rec
            else:
                odometry.append(rec)
        elif kind == "measurement":
            lm = UNKNOWN if row["landmark"] == "" else ident("landmark")
            true = row.get("true_landmark", "")
            value = [num("v1")] if d == 1 else [num("v1"), num("v2")]
            cov = [[num("c11")]] if d == 1 else upper_triangle_to_matrix([num(c) for c in _COV2], 2)
            sightings.append(
                (
                    lineno,
                    ident("pose_id"),
                    lm,
                    value,
                    np.asarray(cov, dtype=float),
                    None if true == "" else UNKNOWN if true == "-1" else ident("true_landmark"),
                )
            )
        elif kind == "true_pose":
            pid = ident("pose_id")
            if pid in true_poses:
                raise DatasetError(f"{where}: pose {pid} has a second true pose")
            true_poses[pid] = (lineno, [num(c) for c in ("v1", "v2", "v3")])
        else:
            j = ident("landmark")
            if j in true_lms:
                raise DatasetError(f"{where}: landmark {j} has a second true position")
            true_lms[j] = [num("v1"), num("v2")]
    if prior is None:
        raise DatasetError(f"{path}: no prior record (the first pose and its covariance)")
    step_of = {prior[1]: 0}
    for lineno, pid, _, _ in odometry:
        if pid in step_of:
            raise DatasetError(f"{path}:{lineno}: odometry: pose {pid} exists already")
        step_of[pid] = len(step_of)
    check_covariances(path, np.array([prior[3]]), [prior[0]], "prior")
    q = np.array([o[3] for o in odometry]).reshape(-1, 3, 3)
    check_covariances(path, q, [o[0] for o in odometry], "odometry")
    r = np.array([s[4] for s in sightings]).reshape(-1, d, d)
    check_covariances(path, r, [s[0] for s in sightings], "measurement")
    for lineno, pid, *_ in sightings:
        if pid not in step_of:
            raise DatasetError(
                f"{path}:{lineno}: measurement from pose {pid}, which no prior or "
                "odometry record creates"
            )
    truth = _truth(path, step_of, true_poses, true_lms, sightings)
    steps = np.array([step_of[s[1]] for s in sightings], dtype=int)
    order = np.argsort(steps, kind="stable")
    if truth is not None and truth.association is not None:
        truth = GroundTruth(
            truth.poses, truth.landmark_ids, truth.landmarks, truth.association[order]
        )
    try:
        return Dataset(
            name=name or unescape_comment(table.comments.get("name", "")) or path.stem,
            sensor=sensor,
            prior_mean=prior[2],
            prior_cov=prior[3],
            odometry=np.array([o[2] for o in odometry]).reshape(-1, 3),
            odometry_cov=q,
            measurement_step=steps[order],
            measurement_value=np.array([s[3] for s in sightings]).reshape(-1, d)[order],
            measurement_cov=r[order],
            measurement_landmark=np.array([s[2] for s in sightings], dtype=int)[order],
            pose_ids=np.array(list(step_of)),
            truth=truth,
            metadata={"source": str(path), "format": "dbnslam csv"},
        )
    except DatasetError as exc:
        raise DatasetError(f"{path}: {exc}") from None


def _truth(path, step_of, true_poses, true_lms, sightings) -> GroundTruth | None:
    if not true_poses and not true_lms:
        if any(s[5] is not None for s in sightings):
            raise DatasetError(f"{path}: true_landmark given but no true_pose/true_landmark rows")
        return None
    for pid, (lineno, _) in true_poses.items():
        if pid not in step_of:
            raise DatasetError(f"{path}:{lineno}: true_pose: pose {pid} does not exist")
    if missing := [p for p in step_of if p not in true_poses]:
        raise DatasetError(f"{path}: pose {missing[0]} has no true_pose (give all or none)")
    poses = np.array([true_poses[p][1] for p in step_of])
    ids = sorted(true_lms)
    given = [s[5] for s in sightings]
    assoc = None
    if any(g is not None for g in given):  # then an empty cell, like -1, marks clutter
        given = [UNKNOWN if g is None else g for g in given]
        assoc = np.array(given, dtype=int)
        for (lineno, *_), j in zip(sightings, given, strict=True):
            if j != UNKNOWN and j not in true_lms:
                raise DatasetError(f"{path}:{lineno}: true_landmark {j} has no true_landmark row")
    return GroundTruth(
        poses, np.array(ids, dtype=int), np.array([true_lms[j] for j in ids]).reshape(-1, 2), assoc
    )


def _fmt(values) -> list[str]:
    out = []
    for v in values:
        text = repr(float(v))
        out.append(text[:-2] if text.endswith(".0") else text)
    return out


def write_csv_dataset(data: Dataset, path: str | os.PathLike) -> Path:
    """Write ``data`` in the CSV dataset format, atomically; reading it back gives the same
    arrays, bit for bit (every sensor: range-only measurements in ``v1`` and ``c11``)."""
    path = Path(path)
    with_truth_assoc = data.truth is not None and data.truth.association is not None
    header = list(CSV_COLUMNS) + (["true_landmark"] if with_truth_assoc else [])
    out = io.StringIO()
    out.write(f"# sensor: {data.sensor}\n# name: {comment_text(data.name)}\n")
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)

    def row(record, pose="", landmark="", values=(), cov=(), true=""):
        cells = [record, str(pose), str(landmark), *_fmt(values)]
        cells += [""] * (6 - len(cells))
        if len(cov) == 1:  # the variance of a range
            cov_cells = [_fmt(cov)[0], "", "", "", "", ""]
        elif len(cov) == 3:  # c11, c12, c22 of a 2x2
            cov_cells = [_fmt([cov[0]])[0], _fmt([cov[1]])[0], "", _fmt([cov[2]])[0], "", ""]
        else:
            cov_cells = _fmt(cov) + [""] * (6 - len(cov))
        cells += cov_cells
        if with_truth_assoc:
            cells.append(str(true))
        writer.writerow(cells)

    ids = data.pose_ids
    row("prior", ids[0], values=data.prior_mean, cov=matrix_to_upper_triangle(data.prior_cov))
    for k in range(1, data.num_poses):
        row(
            "odometry",
            ids[k],
            values=data.odometry[k - 1],
            cov=matrix_to_upper_triangle(data.odometry_cov[k - 1]),
        )
    for i in range(data.num_measurements):
        lm = data.measurement_landmark[i]
        row(
            "measurement",
            ids[data.measurement_step[i]],
            "" if lm == UNKNOWN else int(lm),
            data.measurement_value[i],
            matrix_to_upper_triangle(data.measurement_cov[i]),
            int(data.truth.association[i]) if with_truth_assoc else "",
        )
    if data.truth is not None:
        for pid, pose in zip(ids, data.truth.poses, strict=True):
            row("true_pose", pid, values=pose)
        for j, xy in zip(data.truth.landmark_ids, data.truth.landmarks, strict=True):
            row("true_landmark", landmark=int(j), values=xy)
    return atomic_write_text(path, out.getvalue())
