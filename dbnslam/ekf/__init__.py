"""The EKF-SLAM of Wang (2004) sec. 2.2, stage by stage.

>>> import dbnslam as ds
>>> result = ds.ekf.run(ds.datasets.load("dissertation"))
>>> result.final.cov.shape
(7, 7)

Stages (each changes the state in place and returns what it computed): :func:`initialize`
(eqs. 2.16-2.19), :func:`predict` (2.20-2.22), :func:`associate` and :func:`update`
(2.23-2.29).  :class:`EKFOptions` says how to filter (one frozen object, validated once;
:data:`VARIANTS` names the ideal, FEJ, OC, iterated, unscented and invariant EKFs as options);
:func:`run` applies the stages over a dataset through a :class:`Filter`, whose
:meth:`Filter.step` is one step as a generator of its stages; :class:`Stepper` steps through
the same run one stage at a time.  ``run(..., engine="compiled")`` runs the same steps on
compiled kernels (:mod:`dbnslam.ekf.compiled`, tested equal to the stages to 1e-10;
:func:`warm_up` loads or compiles them).
"""

from ..errors import EKFError
from .association import (
    ASSOCIATION_METHODS,
    AssociationOptions,
    AssociationRecord,
    Decision,
    LandmarkIds,
    associate,
    individual_compatibility,
    records_frame,
)
from .compiled import ENGINES, warm_up
from .filter import Filter
from .options import UPDATES, VARIANTS, EKFOptions, variant_options
from .result import EKFResult
from .run import run
from .stages import (
    COVARIANCE_FORMS,
    PROPAGATIONS,
    Initialization,
    Prediction,
    Update,
    initialize,
    predict,
    update,
)
from .state import ROBOT, EKFState
from .stepper import StageView, Stepper

__all__ = [
    "ASSOCIATION_METHODS",
    "AssociationOptions",
    "COVARIANCE_FORMS",
    "ENGINES",
    "PROPAGATIONS",
    "ROBOT",
    "AssociationRecord",
    "Decision",
    "EKFError",
    "EKFOptions",
    "EKFResult",
    "Filter",
    "EKFState",
    "Initialization",
    "StageView",
    "Stepper",
    "Prediction",
    "UPDATES",
    "Update",
    "VARIANTS",
    "associate",
    "individual_compatibility",
    "initialize",
    "LandmarkIds",
    "predict",
    "records_frame",
    "run",
    "update",
    "variant_options",
    "warm_up",
]
