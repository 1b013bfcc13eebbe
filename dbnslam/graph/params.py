"""The smoothers' options, one typed object per method in GTSAM's params style, validated once."""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam

from ..errors import GraphOptionError

__all__ = [
    "BatchFixedLagParams",
    "BatchParams",
    "FixedLagParams",
    "ISAM2Params",
    "PrefixBatchParams",
    "params_for",
]

#: ``ISAM2Params.factorization``: how iSAM2 eliminates its cliques
FACTORIZATIONS = ("auto", "cholesky", "qr")


def _positive(value, name: str, where: str, integer: bool = False) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if integer:
        ok = ok and float(value).is_integer()
    if not ok or value <= 0:
        kind = "a positive integer" if integer else "a positive number"
        raise GraphOptionError(f"{where}: {name} must be {kind}, got {value!r}")


@dataclass(frozen=True)
class BatchParams:
    """Batch Levenberg-Marquardt (``gtsam.LevenbergMarquardtParams`` with these changes):
    ``max_iterations`` outer iterations at most; it stops when an iteration decreases the
    error (``0.5 chi^2``) by less than ``relative_error_tol`` times the error or by less than
    ``absolute_error_tol`` (GTSAM's ``checkConvergence``).

    The tolerances are 1e-9, not GTSAM's 1e-5: the batch optimum is the reference smoothed
    estimates and the final joint are judged against, and at 1e-5 a start perturbed by 0.3 m
    and 0.1 rad stops up to 4e-5 short in the optimum's own NEES (relative; the loop world, 60
    steps, 5 deg/step), 1e-9 reaches it to 5e-7; it costs one Levenberg-Marquardt iteration
    more (Victoria Park from the EKF's estimate: 5 iterations and 1.57 s against 4 and 1.46 s).
    """

    max_iterations: int = 100
    relative_error_tol: float = 1e-9
    absolute_error_tol: float = 1e-9

    def __post_init__(self) -> None:
        _positive(self.max_iterations, "max_iterations", "BatchParams", integer=True)
        _positive(self.relative_error_tol, "relative_error_tol", "BatchParams")
        _positive(self.absolute_error_tol, "absolute_error_tol", "BatchParams")

    def gtsam(self) -> gtsam.LevenbergMarquardtParams:
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(int(self.max_iterations))
        params.setRelativeErrorTol(float(self.relative_error_tol))
        params.setAbsoluteErrorTol(float(self.absolute_error_tol))
        return params


@dataclass(frozen=True)
class ISAM2Params:
    """iSAM2 (``gtsam.ISAM2Params``): relinearize variables whose update exceeds
    ``relinearize_threshold`` (tangent-space norm), checked every ``relinearize_skip`` steps.

    ``converge=True``: after each step's update, further updates without new factors, each
    forcing the relinearization of every variable whose update exceeds
    ``relinearize_threshold``, until the graph error changes by less than
    ``converge_tolerance`` (default 1e-3, in units of ``0.5 chi^2``) or ``max_updates``
    (default 10) were made - Gauss-Newton to the optimum of the data so far, the exact MAP
    filtering estimate, when the threshold is small (measured on the esde range-bearing preset
    at 10 deg/step: with threshold 0.001 the estimate is the prefix batch optimum to 1e-3 at
    every checked step; with 0.1 the gap barely shrinks).  It costs one evaluation of the
    whole graph's error per extra update.

    ``error_every=N``: record the graph error of the estimate after every ``N``-th step (and the
    last) in :attr:`SmootherResult.step_error <dbnslam.graph.SmootherResult>`, to measure how
    far iSAM2's per-step estimate is from the optimum of the same data (``prefix-batch``); one
    evaluation of the whole graph's error each.

    ``filter_every=N``: record the filtering estimate and marginal of ``x_k`` only after every
    ``N``-th step and the last (for long runs: the newest pose's marginal is the part of a step
    that grows with the cliques a loop closure enlarges).  The steps in between are NaN in
    :attr:`SmootherResult.filter_mean <dbnslam.graph.SmootherResult>` and left out of the
    per-step tables; at the steps covered the numbers are those of ``filter_every=1``, bit for
    bit, because the estimate is still read after every update: the next pose starts from it,
    and the read brings iSAM2's solution up to date (its ``delta``), which a later
    relinearization check uses.  The default, 1, covers every step.

    ``factorization``: how iSAM2 eliminates its cliques.  ``"cholesky"`` is GTSAM's default
    (a clique holding a constrained factor, such as an exact anchor's prior, is still
    eliminated by QR: GTSAM's ``EliminatePreferCholesky``); ``"qr"`` factorizes every clique by
    QR, 1.4-2x the cost of an update on Victoria Park; ``"auto"`` (the default) runs Cholesky
    and, where GTSAM declares a graph with a constrained factor indeterminate under it, runs
    the same data again by QR (measured: ``converge=True`` on the esde preset's exact anchor at
    10 deg/step, 1 of 50 runs, reported "under-determined near X(0)" at step 28; the same data
    with a prior of 1e-6 passes).  Which one ran:
    ``result.gtsam["isam2"].params().getFactorization()``.
    """

    relinearize_threshold: float = 0.1
    relinearize_skip: int = 10
    converge: bool = False
    converge_tolerance: float | None = None
    max_updates: int | None = None
    error_every: int | None = None
    filter_every: int = 1
    factorization: str = "auto"

    def __post_init__(self) -> None:
        where = type(self).__name__
        if self.factorization not in FACTORIZATIONS:
            raise GraphOptionError(
                f"{where}: factorization must be one of {', '.join(FACTORIZATIONS)}, "
                f"got {self.factorization!r}"
            )
        _positive(self.relinearize_threshold, "relinearize_threshold", where)
        _positive(self.relinearize_skip, "relinearize_skip", where, integer=True)
        if not isinstance(self.converge, bool):
            raise GraphOptionError(
                f"{where}: converge must be True or False, got {self.converge!r}"
            )
        for name in ("converge_tolerance", "max_updates"):
            if getattr(self, name) is not None and not self.converge:
                raise GraphOptionError(f"{where}: {name} applies to converge=True only")
        if self.converge_tolerance is not None:
            _positive(self.converge_tolerance, "converge_tolerance", where)
        if self.max_updates is not None:
            _positive(self.max_updates, "max_updates", where, integer=True)
        if self.error_every is not None:
            _positive(self.error_every, "error_every", where, integer=True)
        _positive(self.filter_every, "filter_every", where, integer=True)

    @property
    def updates_cap(self) -> int:
        """The most extra updates per step (``converge``)."""
        return 0 if not self.converge else int(self.max_updates or 10)

    @property
    def tolerance(self) -> float:
        """The error change that ends the extra updates (``converge``)."""
        return float(self.converge_tolerance or 1e-3)

    def gtsam(self, qr: bool | None = None) -> gtsam.ISAM2Params:
        """GTSAM's parameters; ``qr``: factorize by QR (default: ``factorization == "qr"``;
        ``"auto"``'s second run passes True)."""
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(float(self.relinearize_threshold))
        params.relinearizeSkip = int(self.relinearize_skip)
        if self.factorization == "qr" if qr is None else qr:
            params.setFactorization("QR")
        return params


@dataclass(frozen=True)
class FixedLagParams(ISAM2Params):
    """``gtsam.IncrementalFixedLagSmoother`` over a window of ``lag`` steps, on iSAM2 with these
    relinearization settings."""

    lag: float = 50.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive(self.lag, "lag", "FixedLagParams")
        if self.converge or self.error_every is not None or self.filter_every != 1:
            raise GraphOptionError(
                "FixedLagParams: converge, error_every and filter_every apply to iSAM2 "
                "(ISAM2Params) only"
            )


@dataclass(frozen=True)
class BatchFixedLagParams:
    """``gtsam.BatchFixedLagSmoother`` over a window of ``lag`` steps: Levenberg-Marquardt on
    the window's graph at every step (at most ``max_iterations`` iterations), the poses that
    leave it marginalized into a prior on what they touched."""

    lag: float = 50.0
    max_iterations: int = 100

    def __post_init__(self) -> None:
        _positive(self.lag, "lag", "BatchFixedLagParams")
        _positive(self.max_iterations, "max_iterations", "BatchFixedLagParams", integer=True)

    def gtsam(self) -> gtsam.LevenbergMarquardtParams:
        return BatchParams(max_iterations=int(self.max_iterations)).gtsam()


@dataclass(frozen=True)
class PrefixBatchParams:
    """The exact MAP filtering estimate (``method="prefix-batch"``): batch Levenberg-Marquardt
    on the data up to step ``k`` (at most ``max_iterations`` iterations, started from the
    previous step's optimum), and ``gtsam.Marginals`` of ``x_k`` on that graph, at every
    ``every``-th step and the last, or at ``steps`` (a tuple of step indices; the last is
    always covered) instead.  Its cost grows with the square of the run's length (one
    whole-graph solve and marginal per covered step): the reference iSAM2 approximates."""

    every: int = 1
    max_iterations: int = 100
    steps: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        _positive(self.every, "every", "PrefixBatchParams", integer=True)
        _positive(self.max_iterations, "max_iterations", "PrefixBatchParams", integer=True)
        if self.steps is not None:
            if self.every != 1:
                raise GraphOptionError("PrefixBatchParams: give every or steps, not both")
            ok = isinstance(self.steps, tuple) and all(
                isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in self.steps
            )
            if not ok:
                raise GraphOptionError(
                    f"PrefixBatchParams: steps must be a tuple of step indices >= 0, "
                    f"got {self.steps!r}"
                )

    def covered(self, num_steps: int) -> list[int]:
        """The steps solved exactly, in order, for a run of ``num_steps`` steps (``K``)."""
        if self.steps is not None:
            if bad := [k for k in self.steps if k > num_steps]:
                raise GraphOptionError(
                    f"PrefixBatchParams: steps {bad} are past the run's last step {num_steps}"
                )
            return sorted(set(self.steps) | {num_steps})
        return sorted(set(range(0, num_steps + 1, int(self.every))) | {num_steps})

    def batch(self) -> BatchParams:
        return BatchParams(max_iterations=int(self.max_iterations))


_BY_METHOD = {
    "batch": BatchParams,
    "isam2": ISAM2Params,
    "fixed-lag": FixedLagParams,
    "batch-fixed-lag": BatchFixedLagParams,
    "prefix-batch": PrefixBatchParams,
}


def params_for(method: str, params, legacy: dict | None = None):
    """The options object of ``method``: ``params`` itself (exactly the method's type), or
    the method's defaults.  ``legacy``: keywords given to :func:`~dbnslam.graph.smooth` beside
    them (``lag=``, ``max_iterations=``, ... of earlier versions), refused with an error saying
    where they belong and whether they apply to ``method`` at all."""
    cls = _BY_METHOD[method]
    fields = sorted(cls.__dataclass_fields__)
    if legacy:
        apply = sorted(k for k in legacy if k in cls.__dataclass_fields__)
        others = sorted(k for k in legacy if k not in cls.__dataclass_fields__)
        hint = f"params={cls.__name__}({', '.join(f'{k}={legacy[k]!r}' for k in apply)})"
        if others:
            raise GraphOptionError(
                f"smooth(method={method!r}): {others} do not apply to {method!r} "
                f"({cls.__name__} has {fields})" + (f"; the others go in {hint}" if apply else "")
            )
        raise GraphOptionError(f"smooth(method={method!r}): {apply} go in its options: {hint}")
    if params is None:
        return cls()
    if type(params) is not cls:
        raise GraphOptionError(
            f"smooth(method={method!r}): params must be {cls.__name__} (fields {fields}), "
            f"not {type(params).__name__}"
        )
    return params
