"""``report.html``: the comparison as one interactive page that opens offline.

What it shows: the summary table (sortable by any column; verdicts and NEES bands coloured),
each estimator's per-step pose NEES against the 95 % band, the trajectories with the 95 %
ellipse of every estimate at the step a slider picks (and the final landmark ellipses), the
final joint correlations over (pose, landmarks) of each estimate as a heatmap, and a switch per
estimator that shows or hides it in every plot.

Why Plotly: a well-kept plotting library whose whole JavaScript ships inside the ``plotly``
wheel (``plotly.offline.get_plotlyjs()``), so it is inlined and the page loads nothing from
the network; it gives hover, zoom and legend toggles without code of ours.  The figures are
built in the page's script from the embedded numbers (not by plotly.py), so the page holds each
number once.

The numbers: ``summary`` (every row and column of ``summary.csv``, JSON floats, NaN as null)
and ``per_step`` and ``landmarks`` (the columns the plots use of ``per_step.csv`` and
``landmarks.csv``, per estimator, as base64 little-endian float64: exact, and a third of the
size of text).  The heatmaps are display-only: correlations rounded to 1/127 (int8).  Read them
back with :func:`report_data`.
"""

from __future__ import annotations

import base64
from importlib import resources
from pathlib import Path

import numpy as np
from matplotlib.colors import to_hex
from scipy import stats

from ..errors import PageError
from ..text import printable
from ..webpage import page, read_page_data
from .figures import estimate_colors
from .verdict import LEVEL, SINGLE_RUN_RATE

__all__ = ["PER_STEP_COLUMNS", "PLOTLY", "html_report", "plotly_js", "report_data"]

#: The columns of ``per_step.csv`` the page embeds (exactly), per estimator.
PER_STEP_COLUMNS = ("step", "x", "y", "theta", "cov_xx", "cov_xy", "cov_yy", "nees", "pos_err")
#: The columns of ``landmarks.csv`` the page embeds.
LANDMARK_COLUMNS = ("landmark", "x", "y", "cov_xx", "cov_xy", "cov_yy")
#: The confidence of the ellipses and of the per-step NEES band.
CONFIDENCE = 0.95


def _b64(values) -> str:
    return base64.b64encode(np.ascontiguousarray(values, dtype="<f8").tobytes()).decode("ascii")


def _from_b64(text: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype="<f8")


def _columns(frame, columns) -> dict:
    return {c: _b64(frame[c].to_numpy(dtype=float)) for c in columns}


def _correlations(cov: np.ndarray) -> dict:
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = np.where(np.outer(sd, sd) > 0, cov / np.outer(sd, sd), 0.0)
    q = np.clip(np.round(corr * 127), -127, 127).astype(np.int8)
    return {"n": int(len(cov)), "int8": base64.b64encode(q.tobytes()).decode("ascii")}


def _summary(cmp) -> dict:
    frame = cmp.summary.reset_index()
    rows = []
    for record in frame.itertuples(index=False):
        row = []
        for value in record:
            if isinstance(value, np.generic):
                value = value.item()
            if isinstance(value, float) and value != value:
                value = None
            row.append(value)
        rows.append(row)
    return {"columns": list(frame.columns), "rows": rows}


def _state_labels(est) -> list[str]:
    return ["x", "y", "θ"] + [f"m{j}.{a}" for j in est.landmark_ids for a in "xy"]


def _data(cmp) -> dict:
    names = list(cmp.estimates)
    colors = estimate_colors(names)
    per_step = {
        name: _columns(group, PER_STEP_COLUMNS)
        for name, group in cmp.per_step.groupby("estimator", sort=False)
    }
    landmarks = {
        name: _columns(group, LANDMARK_COLUMNS)
        for name, group in cmp.landmarks.groupby("estimator", sort=False)
    }
    joints = {}
    for name, est in cmp.estimates.items():
        if est.final_cov is not None:
            joints[name] = {**_correlations(est.final_cov), "labels": _state_labels(est)}
    truth = None
    if cmp.data.truth is not None:
        truth = {"x": _b64(cmp.data.truth.poses[:, 0]), "y": _b64(cmp.data.truth.poses[:, 1])}
        truth["landmarks_x"] = _b64(cmp.data.truth.landmarks[:, 0])
        truth["landmarks_y"] = _b64(cmp.data.truth.landmarks[:, 1])
    return {
        "dataset": cmp.data.name,
        "reference": cmp.reference,
        "estimators": names,
        "colors": {n: to_hex(colors[n]) for n in names},
        "truth_color": to_hex("0.2"),
        "summary": _summary(cmp),
        "per_step": per_step,
        "landmarks": landmarks,
        "joints": joints,
        "truth": truth,
        "ellipse_scale": float(np.sqrt(stats.chi2.ppf(CONFIDENCE, 2))),
        "nees_band": [
            float(stats.chi2.ppf(q, 3)) for q in ((1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2)
        ],
        "verdict_note": f"each test at level {LEVEL:g}; a single run's verdict raises a false "
        f"alarm in at most {SINGLE_RUN_RATE:.0%} of consistent runs (Bonferroni)",
    }


#: The report folder's one copy of Plotly's JavaScript, beside ``report.html``.
PLOTLY = "plotly.min.js"


def plotly_js() -> str:
    """Plotly's whole JavaScript, from the ``plotly`` wheel (no network)."""
    import plotly.offline

    return plotly.offline.get_plotlyjs()


def html_report(cmp, notes: dict | None = None) -> str:
    """The page of comparison ``cmp`` (``notes``: ``{estimator: line}`` shown under the table,
    such as the notes of the comparison).  It loads Plotly from :data:`PLOTLY` beside it (the
    report folder holds one copy, :func:`plotly_js`): the page itself is its numbers and its
    script."""
    asset = resources.files("dbnslam") / "assets"
    script = (asset / "report.js").read_text(encoding="utf-8")
    # every string of the page (names, notes, reasons) as the terminal and report.md show it
    data = _printable({**_data(cmp), "notes": notes or {}})
    return page(
        f"dbnslam report: {printable(cmp.data.name)}",
        (asset / "report_body.html").read_text(encoding="utf-8"),
        data,
        script,
        (asset / "report.css").read_text(encoding="utf-8"),
        libraries=(PLOTLY,),
    )


def _printable(value):
    """``value`` (the page's JSON data) with every string, keys too, :func:`printable`."""
    if isinstance(value, str):
        return printable(value)
    if isinstance(value, dict):
        return {_printable(k): _printable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_printable(v) for v in value]
    return value


def report_data(path) -> dict:
    """The numbers embedded in a ``report.html`` (:func:`html_report`): ``summary``
    (``columns``, ``rows``) as written, and ``per_step`` / ``landmarks`` as ``{estimator:
    {column: array}}`` decoded from their float64 encoding.  Raises
    :class:`~dbnslam.errors.PageError` naming the file for a page the toolkit did not write
    as a report (or cannot be read)."""
    data = read_page_data(Path(path))
    try:
        for key in ("per_step", "landmarks"):
            data[key] = {
                name: {c: _from_b64(v) for c, v in cols.items()} for name, cols in data[key].items()
            }
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise PageError(
            f"{path}: not a report page (its data block has no readable {key!r}: "
            f"{type(exc).__name__}: {exc})"
        ) from None
    return data
