"""What the command line lists before anything heavy is imported: the built-in estimators' names
and the named datasets with their sizes.

``dbnslam --help`` and ``dbnslam datasets`` answer from here in a fraction of a second instead
of importing GTSAM, or loading ten datasets, to count them.  The numbers are what loading finds
(a test loads every dataset and compares), and the estimators are
:data:`dbnslam.compare.builtins.ESTIMATORS` (a test compares them too).
"""

from __future__ import annotations

__all__ = ["COLUMNS", "DATASETS", "ESTIMATORS", "datasets_table"]

#: The built-in estimators, in the order they are listed (the EKF and its variants, then the
#: smoothers).
ESTIMATORS = (
    "ekf",
    "ideal-ekf",
    "fej-ekf",
    "oc-ekf",
    "iekf",
    "ukf",
    "invariant-ekf",
    "ekf-nn",
    "ekf-jcbb",
    "isam2",
    "fixed-lag",
    "batch-fixed-lag",
    "prefix-batch",
    "batch",
)

#: The columns of :data:`DATASETS`' rows, as :meth:`dbnslam.datasets.Dataset.summary` names them.
COLUMNS = ("poses", "landmarks", "measurements", "sensor", "association", "ground truth")

#: Each named dataset: its sizes (:data:`COLUMNS`) and a one-line description.
DATASETS = {
    "dissertation": (
        (3, 2, 6, "relative-position", "known", "yes"),
        "Wang (2004) duration-three example, two landmarks",
    ),
    "loop": (
        (101, 24, 608, "relative-position", "known", "yes"),
        "simulated closed loop among 24 landmarks (the default)",
    ),
    "esde": (
        (401, 15, 3535, "relative-position", "known", "yes"),
        "simulated circle, 15 landmarks, 400 steps (EKF consistency)",
    ),
    "grid": (
        (4283, 1000, 17797, "relative-position", "known", "yes"),
        "simulated grid of 1000 landmarks, lawnmower path (scaling)",
    ),
    "twins": (
        (101, 48, 1216, "relative-position", "unknown", "yes"),
        "the loop with twin landmarks 0.6 m apart and clutter, no ids (association)",
    ),
    "victoria-park": (
        (6969, 151, 3640, "relative-position", "known", "no"),
        "Victoria Park, Sydney: real trees seen by a laser (gtsam data)",
    ),
    "victoria-park-1k": (
        (1000, 48, 606, "relative-position", "known", "no"),
        "first 1000 poses of Victoria Park, g2o (gtsam data)",
    ),
    "city-trees-1k": (
        (1000, 66, 406, "relative-position", "known", "yes"),
        "first 1000 poses of city-trees-10k, g2o (gtsam data; truth from iSAM's twin)",
    ),
    "plaza1": (
        (9658, 4, 3529, "range", "known", "yes"),
        "Plaza1, CMU: real robot, ranges to 4 radio beacons, RTK GPS truth (gtsam data)",
    ),
    "plaza2": (
        (4091, 4, 1816, "range", "known", "yes"),
        "Plaza2, CMU: real robot, ranges to 4 radio beacons, RTK GPS truth (gtsam data)",
    ),
    "city-trees-10k": (
        (10000, 100, 4443, "relative-position", "known", "yes"),
        "iSAM's simulated city with trees, 10000 poses, 100 landmarks (Johannsson & Kaess)",
    ),
}


def datasets_table(long: bool = False) -> str:
    """The named datasets as a text table (the README's); ``long`` adds the descriptions."""
    header = ("", *COLUMNS, *(("description",) if long else ()))
    rows = [
        (name, *(str(v) for v in sizes), *((text,) if long else ()))
        for name, (sizes, text) in DATASETS.items()
    ]
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]
    lines = []
    for r in (header, *rows):
        cells = [r[0].ljust(widths[0])]
        cells += [c.rjust(w) for c, w in zip(r[1 : len(COLUMNS) + 1], widths[1:], strict=False)]
        if long:
            cells.append(r[-1].ljust(widths[-1]))
        lines.append("  ".join(cells).rstrip())
    return "\n".join(lines)
