"""Tidy per-pose and per-landmark tables (pandas), the same for every estimator."""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["landmark_table", "pose_table", "with_columns"]


def with_columns(frame: pd.DataFrame, columns: dict) -> pd.DataFrame:
    """``frame`` with ``columns`` (``{name: values or scalar}``, in order): those it has
    already replaced in place, the others joined at the end at once (one concatenation
    instead of a pandas assignment per column)."""
    columns = dict(columns)
    for name in [c for c in columns if c in frame]:
        frame[name] = columns.pop(name)
    if not columns:
        return frame
    return pd.concat([frame, pd.DataFrame(columns, index=frame.index)], axis=1)


def pose_table(estimator: str, pose_ids, mean, cov) -> pd.DataFrame:
    """One row per step: ``mean`` ``(K + 1, 3)``, standard deviations and correlations of
    ``cov`` ``(K + 1, 3, 3)`` (global frame), for the ``to_frame`` methods of both estimators."""
    mean, P = np.asarray(mean), np.asarray(cov)
    sd = np.sqrt(np.clip(np.diagonal(P, axis1=1, axis2=2), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = {
            f"rho_{a}{b}": P[:, i, j] / (sd[:, i] * sd[:, j])
            for (i, a), (j, b) in (
                ((0, "x"), (1, "y")),
                ((0, "x"), (2, "theta")),
                ((1, "y"), (2, "theta")),
            )
        }
    return pd.DataFrame(
        {
            "estimator": estimator,
            "step": np.arange(len(mean)),
            "pose_id": pose_ids,
            "x": mean[:, 0],
            "y": mean[:, 1],
            "theta": mean[:, 2],
            "sd_x": sd[:, 0],
            "sd_y": sd[:, 1],
            "sd_theta": sd[:, 2],
            **rho,
        }
    )


def landmark_table(estimator: str, landmark_ids, mean, cov) -> pd.DataFrame:
    """One row per landmark: ``mean`` ``(L, 2)`` and the entries of ``cov`` ``(L, 2, 2)``."""
    m, C = np.asarray(mean).reshape(-1, 2), np.asarray(cov).reshape(-1, 2, 2)
    return pd.DataFrame(
        {
            "estimator": estimator,
            "landmark": landmark_ids,
            "x": m[:, 0],
            "y": m[:, 1],
            "cov_xx": C[:, 0, 0],
            "cov_xy": C[:, 0, 1],
            "cov_yy": C[:, 1, 1],
        }
    )
