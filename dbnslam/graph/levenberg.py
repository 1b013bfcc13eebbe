"""GTSAM's Levenberg-Marquardt, driven step by step from Python on Python-held ``Values``.

Why: pybind11 copies a C++-owned ``gtsam.Values`` into every ``CustomFactor`` callback.
``gtsam.LevenbergMarquardtOptimizer`` evaluates each trial point on ``Values`` that exist only
in C++, so on Victoria Park every one of its 3640 exact perception factors received a copy of
all 7120 variables per error evaluation (7.2 s per iteration against 0.09 s with native
factors).  Here every ``Values`` the callbacks see is returned to Python first (``retract``), so
pybind11 hands the callbacks that same object.

What stays GTSAM's: linearization (``NonlinearFactorGraph.linearize``), the damped linear system
(one isotropic ``JacobianFactor`` prior per variable, as ``LevenbergMarquardtState::
buildDampedSystem``), its elimination and back-substitution (``GaussianFactorGraph.optimize``
with GTSAM's COLAMD ordering and default Cholesky elimination), ``retract``, the errors, and the
stopping rule (``gtsam.checkConvergence``).  The loop reproduces ``LevenbergMarquardtOptimizer``
(``tryLambda``, ``increaseLambda``, ``decreaseLambda`` with a fixed lambda factor, and
``NonlinearOptimizer::defaultOptimize``) with GTSAM's default parameters; the tests check that
it reaches the same optimum as GTSAM's own optimizer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np

from ..errors import InvalidArgument
from .factors import key_dim

__all__ = ["LMResult", "levenberg_marquardt"]

#: ``LevenbergMarquardtParams::minModelFidelity``'s default (not exposed in GTSAM's Python API):
#: a step is accepted when the actual cost reduction is at least this share of the predicted.
MIN_MODEL_FIDELITY = 1e-3


@dataclass(frozen=True)
class LMResult:
    """The optimum and how it was reached: ``values`` (Python-held), ``error`` (``0.5 sum
    ||r||^2``), outer ``iterations``, ``inner_iterations`` (linear solves), ``lambda_``, and
    ``converged``: whether GTSAM's ``checkConvergence`` ended the run (``False`` when it stopped
    on its iteration limit or a non-finite error instead)."""

    values: gtsam.Values
    error: float
    iterations: int
    inner_iterations: int
    lambda_: float
    converged: bool = True


class _Damping:
    """``sqrt(lambda) I`` priors on every variable, one graph per lambda (cached: lambda
    takes few distinct values during a run)."""

    def __init__(self, values: gtsam.Values):
        self._keys = [(key, key_dim(key)) for key in values.keys()]
        self._graphs: dict[float, gtsam.GaussianFactorGraph] = {}

    def graph(self, lam: float) -> gtsam.GaussianFactorGraph:
        g = self._graphs.get(lam)
        if g is None:
            g = gtsam.GaussianFactorGraph()
            sigma = 1.0 / math.sqrt(lam)
            parts = {
                d: (np.eye(d), np.zeros(d), gtsam.noiseModel.Isotropic.Sigma(d, sigma))
                for d in (2, 3)
            }
            add = g.add
            for key, d in self._keys:
                add(key, *parts[d])
            self._graphs[lam] = g
        return g


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph,
    initial: gtsam.Values,
    params: gtsam.LevenbergMarquardtParams | None = None,
    *,
    batched=None,
    ordering: gtsam.Ordering | None = None,
) -> LMResult:
    """Minimize ``graph``'s error from ``initial`` as ``gtsam.LevenbergMarquardtOptimizer``
    does with ``params`` (default ``LevenbergMarquardtParams()``; isotropic damping and a fixed
    lambda factor, which are GTSAM's defaults, are the variants implemented).

    ``batched``: more factors of the same problem, kept out of ``graph`` and evaluated all at
    once (an object with ``error(values) -> float`` and ``linearize(values) ->
    GaussianFactorGraph``, e.g. :class:`~dbnslam.graph.sightings.RelativePositionSightings`).
    ``ordering``: the elimination ordering (default GTSAM's COLAMD of ``graph``; pass the
    COLAMD of the whole problem when some factors are ``batched``).
    """
    params = params or gtsam.LevenbergMarquardtParams()
    if params.getDiagonalDamping() or not params.getUseFixedLambdaFactor():
        raise InvalidArgument("only GTSAM's default damping (isotropic, fixed lambda factor)")
    if ordering is None:
        ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph)
    lm = _LevenbergMarquardt(_Problem(graph, batched), params, ordering, initial)
    values, error, lam = initial, lm.problem.error(initial), params.getlambdaInitial()
    if error <= params.getErrorTol() or params.getMaxIterations() <= 0:
        return LMResult(values, error, 0, 0, lam)
    while True:  # NonlinearOptimizer::defaultOptimize
        current = error
        values, error, lam = lm.iterate(values, error, lam)
        converged = math.isfinite(current) and gtsam.checkConvergence(
            lm.rel_tol, params.getAbsoluteErrorTol(), params.getErrorTol(), current, error
        )
        if converged or lm.iterations >= params.getMaxIterations() or not math.isfinite(current):
            return LMResult(values, error, lm.iterations, lm.inner, lam, bool(converged))


class _Problem:
    """The graph and the ``batched`` factors beside it, evaluated and linearized as one."""

    def __init__(self, graph: gtsam.NonlinearFactorGraph, batched):
        self.graph, self.batched = graph, batched

    def error(self, values: gtsam.Values) -> float:
        batched = self.batched
        return self.graph.error(values) + (0.0 if batched is None else batched.error(values))

    def linearize(self, values: gtsam.Values) -> gtsam.GaussianFactorGraph:
        linear = self.graph.linearize(values)
        if self.batched is not None:
            linear.push_back(self.batched.linearize(values))
        return linear


class _LevenbergMarquardt:
    """One run's iterations (``LevenbergMarquardtOptimizer::iterate``): the counts of outer
    iterations (steps taken) and inner ones (linear solves) so far."""

    def __init__(self, problem: _Problem, params, ordering, initial: gtsam.Values):
        self.problem, self.ordering = problem, ordering
        self.rel_tol = params.getRelativeErrorTol()
        self.factor, self.upper = params.getlambdaFactor(), params.getlambdaUpperBound()
        self.lower = params.getlambdaLowerBound()
        self.damping, self.zero = _Damping(initial), _zero_delta(initial)
        self.iterations = self.inner = 0

    def iterate(self, values: gtsam.Values, error: float, lam: float) -> tuple:
        """``(values, error, lambda)`` after one outer iteration: ``tryLambda`` until a step
        is taken (``decreaseLambda``), the error stops changing, or lambda passes its bound
        (``increaseLambda`` after each rejected try)."""
        linear = self.problem.linearize(values)
        old_linear = linear.error(self.zero)
        while True:
            trial, trial_error, accepted, stop = self._try(linear, old_linear, values, error, lam)
            if accepted:  # decreaseLambda
                self.iterations += 1
                self.inner += 1
                return trial, trial_error, max(self.lower, lam / self.factor)
            if stop:  # GTSAM counts no inner iteration for it
                return values, error, lam
            lam *= self.factor  # increaseLambda
            self.inner += 1
            if lam >= self.upper:
                return values, error, lam

    def _try(self, linear, old_linear: float, values, error: float, lam: float) -> tuple:
        """``(trial, trial_error, accepted, stop)`` of the step damped by ``lam``: accepted
        when the actual reduction is at least :data:`MIN_MODEL_FIDELITY` of the predicted,
        ``stop`` when the error changes by less than the relative tolerance."""
        damped = gtsam.GaussianFactorGraph()
        damped.push_back(linear)
        damped.push_back(self.damping.graph(lam))
        try:
            delta = damped.optimize(self.ordering)
        except RuntimeError as exc:  # GTSAM's IndeterminantLinearSystemException
            if "ndetermina" not in str(exc):
                raise
            return None, None, False, False
        change_linear = old_linear - linear.error(delta)
        if change_linear < 0:
            return None, None, False, False
        trial = values.retract(delta)  # Python-held: callbacks see it uncopied
        trial_error = self.problem.error(trial)
        change = error - trial_error
        eps = np.finfo(float).eps
        accepted = change_linear > eps * old_linear and change / change_linear > MIN_MODEL_FIDELITY
        return trial, trial_error, accepted, abs(change) < self.rel_tol * error


def _zero_delta(values: gtsam.Values) -> gtsam.VectorValues:
    """Zero ``VectorValues`` with one block per variable of ``values``."""
    zero = gtsam.VectorValues()
    for key in values.keys():
        zero.insert(key, np.zeros(key_dim(key)))
    return zero
