"""The exact MAP filtering estimate: the batch optimum of the data up to each step.

iSAM2 gives the filtering marginal of ``x_k`` after one update per step; when its linearization
points lag behind, its estimate stays above the optimum of the same data and its marginal is
not the exact one.  ``method="prefix-batch"`` (:func:`smooth_prefix_batch`) computes what it
approximates: at every covered step ``k``, GTSAM's Levenberg-Marquardt on the factor graph of
steps ``0..k`` (started from the previous covered step's optimum, the new poses by odometry and
the new landmarks from their first sighting - or from ``initial`` where it is given, e.g. the
batch smoother's estimate), then ``gtsam.Marginals`` of ``x_k`` on that graph.  Its cost grows
with the square of the run's length.
"""

from __future__ import annotations

import gtsam
import numpy as np

from .. import models
from ..datasets import UNKNOWN, Dataset
from ..errors import GraphOptionError
from ..progress import progress_bar
from ..spatial import compound
from .batch import batch_result, solve_batch
from .build import check_determined, initial_values, step_factors
from .factors import L, X
from .marginal_tables import joint, landmark_order, pose_vector
from .params import PrefixBatchParams
from .result import SmootherResult

__all__ = ["smooth_prefix_batch"]


def _extend(values: gtsam.Values, data: Dataset, landmarks, k: int, sensor, start) -> None:
    """Add ``x_k`` and the landmarks first seen at step ``k`` to ``values``, in place: from
    ``start`` (``(poses, {id: xy})``) when given, else by odometry from ``x_{k-1}`` (or the
    prior) and from that first sighting."""
    if start is not None:
        pose = np.asarray(start[0][k], dtype=float)
    elif k == 0:
        pose = np.asarray(data.prior_mean, dtype=float)
    else:
        pose = compound(pose_vector(values.atPose2(X(k - 1))), data.odometry[k - 1])
    values.insert(X(k), gtsam.Pose2(*pose))
    rows = data.measurement_slice(k)
    for i in range(rows.start, rows.stop):
        j = int(landmarks[i])
        if j != UNKNOWN and not values.exists(L(j)):
            if start is not None and j in start[1]:
                guess = start[1][j]
            else:
                guess = sensor.inverse(pose, data.measurement_value[i])
            values.insert(L(j), np.asarray(guess, dtype=float))


def smooth_prefix_batch(
    data: Dataset,
    landmarks: np.ndarray,
    params: PrefixBatchParams,
    pose_marginals: bool,
    progress: bool | None,
    initial=None,
) -> SmootherResult:
    """Batch on every covered prefix (module docstring): ``filter_mean`` / ``filter_cov`` of
    ``x_k`` and ``step_error`` (the prefix optimum's error) at the steps ``0, every, 2 every,
    ..., K`` (NaN elsewhere); the rest of the result is the batch solution of all the data."""
    if not models.sensor_model(data.sensor).places:
        raise GraphOptionError(
            "smooth(method='prefix-batch'): range-only data leave a beacon undetermined until "
            "enough ranges place it; use 'isam2'"
        )
    sensor = models.sensor_model(data.sensor)
    K = data.num_steps
    start = None if initial is None else initial_values(data, landmarks, initial)
    covered = params.covered(K)
    filt_mean, filt_cov = np.full((K + 1, 3), np.nan), np.full((K + 1, 3, 3), np.nan)
    step_error = np.full(K + 1, np.nan)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    lm_params, k_built = params.batch(), -1
    bar = progress_bar(len(covered), f"prefix-batch {data.name}", progress)
    with bar:
        for k in covered:
            while k_built < k:  # the graph and the starting point grow to step k
                k_built += 1
                for f in step_factors(data, k_built, landmarks):
                    graph.add(f)
                _extend(values, data, landmarks, k_built, sensor, start)
            prefix = data.prefix(k)
            used = landmarks[: data.measurement_slice(k).stop]
            check_determined(graph, values)
            lm = solve_batch(prefix, used, graph, values, lm_params)
            values = lm.values
            marginals = gtsam.Marginals(graph, values)
            filt_mean[k] = pose_vector(values.atPose2(X(k)))
            step_error[k] = lm.error
            ids = landmark_order(used)
            final = joint(marginals, k, filt_mean[k], ids, values.atPoint2, values)
            filt_cov[k] = final.cov[:3, :3]
            bar.update()
    # the last covered step is K: its solve is the batch solution of all the data
    return batch_result(
        data,
        landmarks,
        graph,
        lm,
        marginals,
        pose_marginals,
        method="prefix-batch",
        filter_mean=filt_mean,
        filter_cov=filt_cov,
        step_error=step_error,
    )
