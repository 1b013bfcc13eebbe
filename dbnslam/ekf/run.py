"""Running the EKF over a dataset: the four stages per step, results in global coordinates."""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import fields

import numpy as np

from ..datasets import Dataset
from ..errors import EKFError, EKFOptionError, InvalidArgument
from ..joint import JointGaussian, select_steps
from ..progress import progress_bar
from .compiled import CompiledSteps, compiled_engine
from .filter import Filter
from .options import EKFOptions
from .result import EKFResult
from .state import ROBOT

__all__ = ["run"]


def run(
    data: Dataset,
    options: EKFOptions | None = None,
    *,
    joint_every: int | None = None,
    joint_steps: Iterable[int] | None = None,
    progress: bool | None = None,
    engine: str = "readable",
    **unknown,
) -> EKFResult:
    """Run the dissertation's EKF-SLAM over ``data``.

    Per step ``k``: predict with ``u_k`` (k >= 1), associate the measurements taken at ``x_k``,
    update with the associated ones, then initialize the new landmarks
    (:meth:`~dbnslam.ekf.Filter.step`).  With the range-only sensor a landmark cannot be
    initialized from one range: its ranges wait in :class:`~dbnslam.ekf.delayed.DelayedRanges`
    until they place it (:mod:`dbnslam.trilateration`), and association must be ``"known"``.

    Parameters
    ----------
    options
        How to filter: an :class:`~dbnslam.ekf.EKFOptions` (propagation, association,
        linearization, update form, ...), or one of :data:`~dbnslam.ekf.VARIANTS`; default the
        dissertation's EKF.
    joint_every, joint_steps
        Also keep the full joint Gaussian every ``joint_every`` steps and at ``joint_steps``
        (the final step is always kept).
    progress
        Progress bar on stderr; default: only when stderr is a terminal.
    engine
        ``"readable"`` (default): the stages of :mod:`dbnslam.ekf.stages`, the definition;
        ``"compiled"``: the same steps on compiled kernels (:mod:`dbnslam.ekf.compiled`, equal
        to the readable run to 1e-10, several times faster; compiled once per machine), for
        the options they cover (refused, naming what, for the others); ``"auto"``: compiled
        where the options are covered, else readable (what Monte Carlo uses).

    Raises
    ------
    EKFError
        naming the step and landmark when an innovation covariance is not positive definite,
        the state is no longer finite, or the dataset is inconsistent with the options
        (:class:`~dbnslam.errors.EKFOptionError`, also for a filter option given as a keyword:
        they belong in ``options``).
    """
    if unknown:
        raise EKFOptionError(_misplaced(unknown, "ekf.run"))
    filt = Filter(data, options, where="ekf.run")
    try:
        keep = select_steps(data.num_steps, joint_every, joint_steps)
    except InvalidArgument as exc:
        raise EKFOptionError(f"ekf.run: {exc}") from None
    return _run(filt, keep, progress, compiled_engine(filt, engine, progress, "ekf.run"))


def _run(filt: Filter, keep: set[int], progress: bool | None, fast: bool = False) -> EKFResult:
    """Every step of ``filt``, keeping the pose after each and the joints at ``keep``."""
    data, K = filt.data, filt.data.num_steps
    pose_mean, pose_cov = np.empty((K + 1, 3)), np.empty((K + 1, 3, 3))
    joints: dict[int, JointGaussian] = {}
    bar = progress_bar(K + 1, f"EKF {data.name}", progress)
    compiled = CompiledSteps(filt) if fast else None
    started = time.perf_counter()
    # overflow in a diverging run is caught by the finiteness checks, which name the step
    with np.errstate(over="ignore", invalid="ignore"), bar:
        for k in range(K + 1):
            try:
                if compiled is None or not compiled.step(k):
                    for _ in filt.step(k):
                        pass
            except EKFError as exc:
                raise EKFError(f"step {k} (pose id {data.pose_ids[k]}): {exc}") from None
            pose_mean[k], pose_cov[k] = filt.state.mean[ROBOT], filt.state.storage[ROBOT, ROBOT]
            if k in keep:
                joints[k] = filt.joint(k)
            bar.update()
    return EKFResult(
        dataset=data.name,
        sensor=data.sensor,
        pose_ids=data.pose_ids.copy(),
        pose_mean=pose_mean,
        pose_cov=pose_cov,
        nis=filt.nis,
        nis_dof=filt.nis_dof,
        association=tuple(filt.log),
        final=joints[K],
        joints=joints,
        stage_seconds=filt.stage_seconds,
        seconds=time.perf_counter() - started,
        options=filt.options.as_dict(),
    )


def _misplaced(keywords: dict, where: str) -> str:
    """The error for filter options given as keywords (before :class:`EKFOptions` existed)."""
    names = {f.name for f in fields(EKFOptions)}
    given = ", ".join(f"{k}={v!r}" for k, v in keywords.items() if k in names)
    if not given:
        return f"{where}: unexpected keywords {sorted(keywords)}"
    return f"{where}: filter options go in an EKFOptions: {where}(data, EKFOptions({given}))"
