"""Smoothing the DBN with GTSAM's own solvers: batch Levenberg-Marquardt, iSAM2, fixed lag.

:func:`smooth` resolves the options once (:mod:`.params`), the landmark of every measurement
once, and hands over to :func:`~.batch.smooth_batch` or the incremental step loop
(:func:`~.incremental.smooth_incremental`) with its solver adapter.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from ..datasets import UNKNOWN, Dataset, check_dataset
from ..errors import GraphOptionError, InvalidArgument, ReferenceWarning
from ..estimates import Estimate
from ..joint import select_steps
from .batch import smooth_batch
from .batch_lag import BatchFixedLagSolver
from .build import explain_indeterminant, has_constraints, measurement_landmarks
from .incremental import FixedLagSolver, ISAM2Solver, smooth_incremental
from .params import (
    BatchFixedLagParams,
    BatchParams,
    FixedLagParams,
    ISAM2Params,
    PrefixBatchParams,
    params_for,
)
from .prefix import smooth_prefix_batch
from .result import SmootherResult
from .stack import check_size, deep_stack

__all__ = ["METHODS", "smooth"]

METHODS = ("batch", "isam2", "fixed-lag", "batch-fixed-lag", "prefix-batch")
_SOLVERS = {
    "isam2": ISAM2Solver,
    "fixed-lag": FixedLagSolver,
    "batch-fixed-lag": BatchFixedLagSolver,
}


def smooth(
    data: Dataset,
    method: str = "batch",
    *,
    params: BatchParams
    | ISAM2Params
    | FixedLagParams
    | BatchFixedLagParams
    | PrefixBatchParams
    | None = None,
    steps: int | None = None,
    initial=None,
    association=None,
    joint_every: int | None = None,
    joint_steps: Iterable[int] | None = None,
    pose_marginals: bool = True,
    progress: bool | None = None,
    check: bool = True,
    **unknown,
) -> SmootherResult:
    """Smooth the DBN of ``data`` with GTSAM.

    Parameters
    ----------
    method
        ``"batch"`` (Levenberg-Marquardt on the whole graph, then ``gtsam.Marginals``),
        ``"isam2"`` (one update per step; records the filtering marginal of ``x_k`` after every
        step), ``"fixed-lag"`` (``gtsam.IncrementalFixedLagSmoother`` with a window of ``lag``
        steps; every landmark is re-stamped at every step, so the map is never marginalized
        away and only poses older than the window leave it), ``"batch-fixed-lag"``
        (``gtsam.BatchFixedLagSmoother``: the same window solved by Levenberg-Marquardt at every
        step, its marginals from ``gtsam.Marginals`` of the window's graph), or
        ``"prefix-batch"`` (batch on the data up to each step: the exact MAP filtering marginal
        of ``x_k``, the reference iSAM2 approximates; quadratic in the run's length,
        :mod:`.prefix`).
    params
        The method's options: :class:`~.params.BatchParams` (``max_iterations``, default 100),
        :class:`~.params.ISAM2Params` (``relinearize_threshold`` 0.1, ``relinearize_skip`` 10)
        or :class:`~.params.FixedLagParams` (those and ``lag`` 50 steps),
        :class:`~.params.BatchFixedLagParams` (``lag`` 50 steps, ``max_iterations``); exactly the
        method's
        type (a ``FixedLagParams`` is refused for ``isam2``: its ``lag`` would not apply).
    steps, association
        As in :func:`dbnslam.graph.build`.
    initial
        Where Levenberg-Marquardt (``batch``, ``prefix-batch``) starts, and where the
        incremental methods' new variables start: an :class:`~dbnslam.estimates.Estimate`
        over every pose (e.g. ``ds.ekf.run(data).estimate()``), ``gtsam.Values``, or
        ``(poses (K + 1, 3), {landmark id: xy})``.  **The default is dead reckoning and each
        landmark's first sighting, not what** :func:`dbnslam.compare.compare` **uses**: compare
        starts batch from the EKF's estimate, which ``graph`` cannot run (the EKF and the graph
        never import each other, DESIGN.md).  From dead reckoning, a long run or large heading
        noise can end in a wrong local minimum; the result's
        :meth:`~dbnslam.graph.SmootherResult.reference_check` then fails and this function
        warns.  For compare's start: ``initial=ds.ekf.run(data).estimate()``, or
        ``ds.compare.run_builtins(["batch"], data)``.
    joint_every, joint_steps
        ``isam2``: also keep the joint over ``x_k`` and the landmarks seen so far every
        ``joint_every`` steps and at ``joint_steps`` (the final joint is always kept).
    pose_marginals
        Recover the smoothed marginal of every pose (``False`` leaves them NaN, faster).
    progress
        Progress bar on stderr (incremental methods); default: as the output can show it
        (:mod:`dbnslam.progress`).
    check
        ``batch`` and ``prefix-batch``: warn (:class:`~dbnslam.errors.ReferenceWarning`) when
        the optimum fails :meth:`~dbnslam.graph.SmootherResult.reference_check` (LM stopped on
        its iteration limit, or an error far above its chi-square bound: a wrong minimum);
        ``False`` for callers that report it themselves (``compare``, ``monte_carlo``).

    Raises
    ------
    GraphError
        naming the variable when the problem is under-determined;
        :class:`~dbnslam.errors.GraphOptionError` (an :class:`~dbnslam.errors.OptionsError`)
        for options that are not the method's (a keyword such as ``lag=``: options go in
        ``params``; ``joint_every`` with a method other than ``isam2``), refused, not ignored.
    """
    check_dataset(data, "graph.smooth")
    if method not in METHODS:
        raise GraphOptionError(f"unknown method {method!r}; choose from {METHODS}")
    options = params_for(method, params, unknown)
    if method != "isam2" and (joint_every is not None or joint_steps is not None):
        raise GraphOptionError(
            f"smooth(method={method!r}): joint_every and joint_steps apply to 'isam2' (the "
            f"joints along the run); {method!r} keeps the final joint only"
        )
    landmarks = measurement_landmarks(data, association)  # once per call
    if isinstance(initial, Estimate):
        initial = _start_of(initial, data)
    if steps is not None:
        landmarks = landmarks[: data.measurement_slice(steps).stop]
        data = data.prefix(steps)
    try:
        keep = select_steps(data.num_steps, joint_every, joint_steps)
    except InvalidArgument as exc:
        raise GraphOptionError(f"smooth: {exc}") from None
    check_size(data.num_poses + len(set(landmarks.tolist()) - {UNKNOWN}), "graph.smooth")
    started = time.perf_counter()
    result = _solve(method, data, landmarks, initial, options, keep, pose_marginals, progress)
    result = replace(result, seconds=time.perf_counter() - started)
    if check and result.dof is not None and not (verdict := result.reference_check())["ok"]:
        warnings.warn(
            f"graph.smooth({method!r}) on {data.name}: the optimum failed its check: "
            f"{verdict['reason']}"
            + (
                ""
                if initial is not None
                else "; it started from dead reckoning: try initial=ds.ekf.run(data).estimate()"
            ),
            ReferenceWarning,
            stacklevel=2,
        )
    return result


def _start_of(estimate: Estimate, data: Dataset) -> tuple:
    """``(poses, {landmark id: xy})`` of an estimate over every pose of ``data``."""
    if estimate.num_poses != data.num_poses or not np.array_equal(estimate.pose_ids, data.pose_ids):
        raise GraphOptionError(
            f"smooth: initial estimate {estimate.name!r} covers {estimate.num_poses} poses, "
            f"not the {data.num_poses} of {data.name}: a start needs every pose"
        )
    ids = estimate.landmark_ids.tolist()
    return estimate.pose_mean, dict(zip(ids, estimate.landmark_mean, strict=True))


@deep_stack  # GTSAM's recursion over a long chain's Bayes tree needs a deep stack (.stack)
def _solve(method, data, landmarks, initial, options, keep, pose_marginals, progress):
    """The method's solve, GTSAM's indeterminacy explained by variable."""
    try:
        if method == "batch":
            return smooth_batch(data, landmarks, initial, options, pose_marginals)
        if method == "prefix-batch":
            return smooth_prefix_batch(data, landmarks, options, pose_marginals, progress, initial)
        factorization = getattr(options, "factorization", None)  # iSAM2's (ISAM2Params)
        args = (landmarks, initial, keep, pose_marginals, progress)
        try:
            qr = factorization == "qr"
            return smooth_incremental(data, _SOLVERS[method](options, qr), *args)
        except RuntimeError as exc:  # "auto": QR where Cholesky fails on a constrained factor
            if not (factorization == "auto" and _indeterminate(exc) and has_constraints(data)):
                raise
        return smooth_incremental(data, _SOLVERS[method](options, True), *args)
    except RuntimeError as exc:
        if _indeterminate(exc):  # GTSAM's IndeterminantLinearSystemException
            raise explain_indeterminant(exc, data, landmarks) from None
        raise


def _indeterminate(exc: RuntimeError) -> bool:
    return "ndetermina" in str(exc)
