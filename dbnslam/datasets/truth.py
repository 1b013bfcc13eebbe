"""Ground truth from a noise-free twin of a dataset (iSAM's ``*_groundtruth.txt``).

A simulator that writes its measurements before adding noise gives the truth implicitly: the
true poses are the noise-free odometry composed from the first pose, and every noise-free
sighting of a landmark, put into the world through its true pose, lands on the same point.
:func:`truth_from_noise_free` builds the :class:`~dbnslam.datasets.schema.GroundTruth` that way
and checks that the twin really is one (same chain, same sightings, sightings that agree).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import DatasetError
from ..spatial import compound_point
from .schema import Dataset, GroundTruth

__all__ = ["truth_from_noise_free"]


def truth_from_noise_free(data: Dataset, noise_free: Dataset, tolerance: float = 0.05) -> Dataset:
    """``data`` with the ground truth of its noise-free twin.

    ``noise_free`` holds the same odometry chain and sightings without noise and may run
    longer and hold more sightings than ``data`` (gtsam's ``cityTrees_reduced_1k.g2o`` is the
    first 999 steps of ``cityTrees10000`` less three of their 409 sightings); every sighting of
    ``data`` must be one of the twin's (same step, same landmark).  True poses ``(K + 1, 3)``:
    ``data``'s prior mean composed with the noise-free odometry.  True landmark ``l`` ``(2,)``:
    the mean over *all* its noise-free sightings of ``x_k (+) z``; every sighting must land
    within ``tolerance`` metres of that mean (the files round to a few millimetres), else
    :class:`~dbnslam.errors.DatasetError`.
    """
    K = data.num_steps
    if noise_free.num_steps < K or not np.array_equal(noise_free.pose_ids[: K + 1], data.pose_ids):
        raise DatasetError(
            f"{noise_free.name}: its odometry chain does not start with the poses of {data.name}"
        )

    def sightings(d: Dataset):
        return zip(d.measurement_step.tolist(), d.measurement_landmark.tolist(), strict=True)

    twin = set(sightings(noise_free))
    for i, key in enumerate(sightings(data)):
        if key not in twin:
            raise DatasetError(
                f"{noise_free.name}: has no sighting of landmark {key[1]} at step {key[0]}, "
                f"which {data.name} has (measurement {i}): not its noise-free twin"
            )
    poses = replace(noise_free, prior_mean=data.prior_mean).dead_reckoning()
    world = compound_point(poses[noise_free.measurement_step], noise_free.measurement_value)
    ids, inverse = np.unique(noise_free.measurement_landmark, return_inverse=True)
    counts = np.bincount(inverse, minlength=len(ids))
    points = np.stack([np.bincount(inverse, world[:, c], len(ids)) for c in (0, 1)], 1)
    points /= counts[:, None]
    spread = np.linalg.norm(world - points[inverse], axis=1)
    if (worst := int(np.argmax(spread))) is not None and spread[worst] > tolerance:
        raise DatasetError(
            f"{noise_free.name}: sighting {worst} of landmark {ids[inverse[worst]]} lands "
            f"{spread[worst]:.3f} m from the landmark's other sightings (tolerance {tolerance} m): "
            "not a noise-free twin"
        )
    seen = np.isin(ids, data.measurement_landmark)
    truth = GroundTruth(poses=poses[: K + 1], landmark_ids=ids[seen], landmarks=points[seen])
    return replace(data, truth=truth)
