"""The toolkit's exceptions: one root, one subclass per part of the toolkit.

Library code raises these; only :mod:`dbnslam.cli` turns them into a one-line
message and exit code 1.
"""

from __future__ import annotations


class DbnslamError(Exception):
    """Root of every error the toolkit raises on purpose."""


class SpatialError(DbnslamError, ValueError):
    """Bad input to a spatial relationship or a propagation (shape, non-finite value)."""


class ModelError(DbnslamError, ValueError):
    """Bad input to one of the DBN's conditional densities."""


class DatasetError(DbnslamError, ValueError):
    """A dataset that is malformed; the message names the file and line when there is one."""


class EKFError(DbnslamError, RuntimeError):
    """The EKF cannot go on: the message names the step and, where there is one, the landmark."""


class GraphError(DbnslamError, RuntimeError):
    """The factor graph cannot be built or solved: the message names the variable."""


class EstimateError(DbnslamError, ValueError):
    """An estimate that is malformed or does not fit its dataset: the message names the file
    and the key (NPZ) or line (CSV) when it came from one."""


class InvalidArgument(DbnslamError, ValueError):
    """An argument of a public function with the wrong shape or value; the message names the
    function and the parameter."""


class InvalidType(DbnslamError, TypeError):
    """An argument of a public function of the wrong type; the message names the function and
    the parameter."""


class OptionsError(InvalidArgument):
    """A bad option of any estimator, or one that does not apply to the data or to the other
    options (an option is refused, never ignored): an unknown choice, a value out of range,
    ``range_initialization`` on data that are not range-only, ``gate`` with known association.
    Every option error is one of these, whichever estimator raised it; the message names the
    option and what it conflicts with."""


class EKFOptionError(EKFError, OptionsError):
    """A bad option of the EKF (unknown method name, bad step selection): an
    :class:`OptionsError` and an :class:`EKFError`."""


class GraphOptionError(GraphError, OptionsError):
    """A bad option of the smoothers: an :class:`OptionsError` and a :class:`GraphError`."""


class PageError(DbnslamError, ValueError):
    """A page (``report.html``, the explorer) that is not one the toolkit wrote, or whose data
    block cannot be read: the message names the file."""


class ReferenceWarning(UserWarning):
    """A reference the tables rest on failed its own check (a batch optimum that stopped on its
    iteration limit or lies far above its chi-square bound): the numbers measured against it
    are printed, and this warning says not to trust them."""


class AssociationWarning(UserWarning):
    """Data association stopped short of what it was asked: JCBB's search hit its limit
    (``EKFOptions.jcbb_max_nodes``) and kept the best hypothesis it had tried."""


class RunWarning(UserWarning):
    """An estimator raised in some runs of a Monte Carlo experiment: those runs are counted as
    failed (``MonteCarloResult.failed_runs()``, with the seed to rerun each and the traceback)
    and left out of the estimator's averages, instead of ending the whole table.  ``traceback``:
    the first failure's (the command line prints it with ``--debug``)."""

    def __init__(self, message: str, traceback: str = ""):
        super().__init__(message)
        self.traceback = traceback
