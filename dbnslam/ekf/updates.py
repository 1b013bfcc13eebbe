"""The update stage's forms, one function each with one signature, chosen once per run.

Every form takes ``(state, sensor, z (p, d), R (p, d, d), landmarks (p,), linearization, k)``,
changes the :class:`~dbnslam.ekf.state.EKFState` in place and returns the
:class:`~dbnslam.ekf.stages.Update` it computed (eqs. 2.23-2.29 or their stand-ins):

``standard``
    the dissertation's update, with ``grad h`` where the run's
    :class:`~dbnslam.ekf.linearization.Linearization` says (the estimate, the truth, the first
    estimates, or projected onto the observability constraint);
``iterated``
    Gauss-Newton on the measurement (Bell & Cathey 1993), :func:`~dbnslam.ekf.stages._update`
    with ``iterations > 1``;
``unscented``
    UKF-SLAM's sigma-point update (:func:`~dbnslam.ekf.unscented.unscented_update`);
``invariant``
    the right-invariant EKF's update (:func:`dbnslam.ekf.invariant.update`).

:func:`choose` turns :attr:`EKFOptions.update <dbnslam.ekf.EKFOptions>` into the function the
run calls; the options that do not apply to a form were refused when the options were made.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

from . import invariant
from .options import EKFOptions
from .stages import Update, _update
from .state import ROBOT
from .unscented import unscented_update

__all__ = ["UpdateForm", "choose"]

#: ``(state, sensor, z, R, landmarks, linearization, k) -> Update``
UpdateForm = Callable[..., Update]


def standard(state, sensor, z, R, landmarks, linearization, k, *, form: str) -> Update:
    """Eqs. 2.23-2.29 with ``grad h`` where ``linearization`` puts it at step ``k``."""
    at = nullspace = None
    if not linearization.standard:
        pose = state.mean[ROBOT]
        at = linearization.measurement(k, pose, landmarks)
        nullspace = linearization.nullspace(k, pose, landmarks)
    return _update(state, sensor, z, R, landmarks, form, at, nullspace=nullspace)


def iterated(
    state, sensor, z, R, landmarks, linearization, k, *, form: str, iterations: int, tolerance
) -> Update:
    """The iterated update, relinearized at each iterate (the estimate's linearization)."""
    return _update(state, sensor, z, R, landmarks, form, None, iterations, tolerance)


def unscented(state, sensor, z, R, landmarks, linearization, k) -> Update:
    """UKF-SLAM's update: sigma points over the robot and the landmarks involved."""
    return unscented_update(state, sensor, z, R, landmarks)


def right_invariant(state, sensor, z, R, landmarks, linearization, k, *, form: str) -> Update:
    """The right-invariant EKF's update: group retraction and covariance transport."""
    return invariant.update(state, sensor, z, R, landmarks, form)


def choose(options: EKFOptions) -> UpdateForm:
    """The update function of ``options`` (resolved: the iterated update's defaults filled in),
    with its own options bound."""
    if options.update == "iterated":
        return partial(
            iterated,
            form=options.covariance_form,
            iterations=options.iterations,
            tolerance=options.tolerance,
        )
    if options.update == "unscented":
        return unscented
    if options.update == "invariant":
        return partial(right_invariant, form=options.covariance_form)
    return partial(standard, form=options.covariance_form)
