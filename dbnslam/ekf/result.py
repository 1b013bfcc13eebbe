"""What an EKF run returns: arrays in global coordinates and tidy DataFrames."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..estimates import Estimate
from ..joint import JointGaussian
from ..stage import STEP_ORDER
from ..tables import landmark_table, pose_table
from .association import AssociationRecord, records_frame

__all__ = ["EKFResult"]


@dataclass(frozen=True, eq=False)
class EKFResult:
    """Per-step and final estimates of :func:`dbnslam.ekf.run`.

    Attributes
    ----------
    pose_mean, pose_cov
        ``(K + 1, 3)`` and ``(K + 1, 3, 3)``: the filtered pose after step ``k``, global frame.
    nis, nis_dof
        ``(K + 1,)`` normalized innovation squared of the step's updates and its degrees of
        freedom (NaN and 0 where nothing was updated).
    association
        One :class:`~dbnslam.ekf.association.AssociationRecord` per measurement.
    final
        The joint Gaussian over the last pose and every landmark (:class:`JointGaussian`).
    joints
        ``{step: JointGaussian}`` kept with ``joint_every`` / ``joint_steps`` (and the last).
    stage_seconds
        ``(K + 1, 4)`` wall time of prediction, data association, update and initialization
        per step (:data:`dbnslam.stage.STEP_ORDER`; columns ``prediction_s``, ``association_s``,
        ``update_s``, ``initialization_s`` of :meth:`to_frame`).
    seconds
        Wall time of the whole run.
    """

    dataset: str
    sensor: str
    pose_ids: np.ndarray
    pose_mean: np.ndarray
    pose_cov: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    association: tuple[AssociationRecord, ...]
    final: JointGaussian
    joints: dict[int, JointGaussian]
    stage_seconds: np.ndarray
    seconds: float
    options: dict = field(default_factory=dict)

    @property
    def landmark_ids(self) -> np.ndarray:
        """Landmarks of the final state, in order of first sighting."""
        return self.final.landmark_ids

    @property
    def landmark_mean(self) -> np.ndarray:
        """``(L, 2)`` final landmark positions."""
        return self.final.mean[3:].reshape(-1, 2)

    @property
    def landmark_cov(self) -> np.ndarray:
        """``(L, 2, 2)`` final landmark covariances (the diagonal blocks)."""
        L = len(self.landmark_ids)
        idx = 3 + 2 * np.arange(L)[:, None] + np.arange(2)
        return self.final.cov[idx[:, :, None], idx[:, None, :]]

    def estimate(self, name: str = "ekf") -> Estimate:
        """This run as an :class:`~dbnslam.estimates.Estimate` (the filtering distribution of
        every step, the final joint, the joints kept, NIS and the association log)."""
        return Estimate(
            name=name,
            distribution="filtering",
            pose_ids=self.pose_ids,
            pose_mean=self.pose_mean,
            pose_cov=self.pose_cov,
            landmark_ids=self.landmark_ids,
            landmark_mean=self.landmark_mean,
            landmark_cov=self.landmark_cov,
            final_cov=self.final.cov,
            joints=self.joints,
            nis=self.nis,
            nis_dof=self.nis_dof,
            association=self.association_array(),
            runtime_s=self.seconds,
            metadata={"estimator": "dbnslam.ekf.run", "dataset": self.dataset, **self.options},
        )

    def association_array(self) -> np.ndarray:
        """``(M,)`` the landmark id each measurement was associated with (-1: rejected, or
        a landmark its sightings never placed: range-only or bearing-only sightings still
        waiting at the end, which the estimate holds no landmark for)."""
        out = np.full(len(self.association), -1, dtype=np.int64)
        mapped = set(self.landmark_ids.tolist())
        for r in self.association:
            if r.landmark is not None and r.landmark in mapped:
                out[r.measurement] = r.landmark
        return out

    def association_frame(self) -> pd.DataFrame:
        """One row per measurement: step, measurement index, landmark, d2, decision."""
        return records_frame(self.association)

    def to_frame(self) -> pd.DataFrame:
        """One row per step: pose mean, standard deviations, correlations, NIS, stage times."""
        frame = pose_table("ekf", self.pose_ids, self.pose_mean, self.pose_cov)
        frame["nis"], frame["nis_dof"] = self.nis, self.nis_dof
        for i, stage in enumerate(STEP_ORDER):
            frame[f"{stage.key}_s"] = self.stage_seconds[:, i]
        return frame

    def landmarks_frame(self) -> pd.DataFrame:
        """One row per landmark of the final state: mean and covariance entries."""
        return landmark_table("ekf", self.landmark_ids, self.landmark_mean, self.landmark_cov)

    def __repr__(self) -> str:
        return (
            f"EKFResult({self.dataset!r}, steps={len(self.pose_mean) - 1}, "
            f"landmarks={len(self.landmark_ids)}, seconds={self.seconds:.3f})"
        )
