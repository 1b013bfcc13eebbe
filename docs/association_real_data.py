"""Data association on real data: Victoria Park and city-trees-10k with their landmark ids
hidden, associated by nearest neighbour and by JCBB, and scored against the file's ids.

Victoria Park's ids are the file's own association (a reference, not ground truth: nobody
surveyed the trees); city-trees-10k is simulated by iSAM's authors, so its ids are true.  For
each dataset the EKF runs with the file's ids, then NN and JCBB on the same measurements without
them; the batch smoother replays each association.  Printed per row: the landmarks made (the
file has 151 / 100), the association outcomes (:mod:`dbnslam.compare.association`), and what the
wrong associations cost: the position RMSE against the batch smoother with the file's ids
(started from the EKF's estimate, as ``compare`` starts it; Victoria Park) or against the truth
(city-trees-10k).

``python docs/association_real_data.py`` (about two minutes) prints the README's table.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pandas as pd

from dbnslam import datasets, ekf, estimates, graph
from dbnslam.compare.association import association_outcomes, association_summary

ROWS = {
    "EKF, file ids": ("known", None),
    "EKF-NN": ("nn", None),
    "EKF-JCBB": ("jcbb", None),
    "batch, replaying EKF-NN": ("nn", "batch"),
    "batch, replaying EKF-JCBB": ("jcbb", "batch"),
}


def start(est) -> tuple:
    """Batch's starting point from a filter's estimate, as ``compare`` starts it."""
    return est.pose_mean, dict(zip(est.landmark_ids.tolist(), est.landmark_mean, strict=True))


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))


def table(name: str) -> pd.DataFrame:
    known = datasets.load(name)
    hidden = known.without_association()
    reference = ekf.run(known, progress=False).estimate()
    exact = graph.smooth(known, "batch", initial=start(reference), progress=False).estimate()
    target = known.truth.poses if known.truth is not None else exact.pose_mean
    rows = []
    for label, (method, smoother) in ROWS.items():
        started = time.perf_counter()
        data = known if method == "known" else hidden
        filt = ekf.run(data, ekf.EKFOptions(association=method), progress=False).estimate()
        est = filt
        if smoother is not None:
            result = graph.smooth(
                hidden,
                smoother,
                association=filt.association,
                initial=start(filt),
                progress=False,
            )
            est = replace(result.estimate(), association=filt.association)
        seconds = time.perf_counter() - started
        match = estimates.correspondence(est, hidden)
        scores = association_summary(association_outcomes(est, hidden, match), match)
        rows.append(
            {
                "dataset": name,
                "estimate": label,
                "landmarks": len(est.landmark_ids),
                "correct": scores["da_correct"],
                "wrong": scores["da_wrong"],
                "missed": scores["da_missed"],
                "rejected": scores["da_rejected"],
                "error_rate": scores["da_error_rate"],
                "split": scores["landmarks_split"],
                "merged": scores["landmarks_merged"],
                "pos_rmse_m": rmse(est.pose_mean, target),
                "seconds": seconds,
            }
        )
    return pd.DataFrame(rows)


def main() -> None:
    frames = [table(name) for name in ("victoria-park", "city-trees-10k")]
    out = pd.concat(frames, ignore_index=True)
    print(out.to_string(index=False, float_format=lambda v: f"{v:.3g}"))


if __name__ == "__main__":
    main()
