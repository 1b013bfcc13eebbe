"""The EKF's options: one frozen, keyword-only object validated once, and the named variants.

>>> from dbnslam.ekf import EKFOptions, VARIANTS
>>> EKFOptions(association="nn", gate=0.999).association
'nn'
>>> VARIANTS["fej-ekf"].linearization
'first-estimates'
>>> EKFOptions(update="iterated").resolved(known_association=True).iterations
10
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from .. import models
from ..errors import EKFOptionError
from .association import ASSOCIATION_METHODS, AssociationOptions
from .linearization import LINEARIZATIONS
from .stages import COVARIANCE_FORMS, PROPAGATIONS

__all__ = ["RANGE_INITIALIZATIONS", "UPDATES", "VARIANTS", "EKFOptions", "variant_options"]

#: The update stage's forms (:mod:`dbnslam.ekf.updates`): the dissertation's (eqs. 2.23-2.29),
#: iterated to convergence (Bell & Cathey 1993), unscented (Martinez-Cantin & Castellanos
#: 2005) and right-invariant (Barrau & Bonnabel 2015).
UPDATES = ("standard", "iterated", "unscented", "invariant")

#: How range-only landmarks join the state (:mod:`dbnslam.ekf.delayed`,
#: :mod:`dbnslam.ekf.cloning`): placed by the fit of their buffered ranges without
#: cross-covariance, or by stochastic cloning with every buffered range applied.
RANGE_INITIALIZATIONS = ("fit", "cloning")

#: Defaults of the iterated update's own options.
ITERATED_DEFAULTS = {"iterations": 10, "tolerance": 1e-10}


def _probability(value, name: str) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or not 0 < value < 1:
        raise EKFOptionError(f"EKFOptions: {name} must be a number in (0, 1), got {value!r}")


@dataclass(frozen=True, kw_only=True)
class EKFOptions:
    """How :func:`dbnslam.ekf.run` filters; every field is checked when the object is made.

    Parameters
    ----------
    propagation
        ``"first-order"`` (the dissertation, eqs. 2.10/2.20-2.22) or ``"unscented"`` for the
        prediction and the landmark initialization.
    association
        ``"known"`` (the dataset's landmark ids), ``"nn"`` (nearest neighbour) or ``"jcbb"``
        (joint compatibility branch and bound); ``None`` (default): ``"known"`` when every
        measurement has an id, else ``"jcbb"``.
    gate, new_landmark
        Chi-square confidences of association: individual compatibility, and the distance
        beyond which an unpaired measurement starts a landmark (``0 < gate < new_landmark <
        1``).  They apply to ``"nn"`` and ``"jcbb"``; set with known association (given, or
        decided by the data's ids) they are refused, not ignored.
    jcbb_max_nodes
        The most joint-compatibility tests JCBB's branch and bound makes in one step (default
        20000: a few seconds; the twins world's worst step needs under 1000).  When it is hit
        the step keeps the best hypothesis tried so far, with an
        :class:`~dbnslam.errors.AssociationWarning` naming the step.  Applies to ``"jcbb"``
        only (refused with another association).
    batch
        Update with all of a step's associated measurements at once (default), or one at a time.
    covariance_form
        ``"cholesky"`` (the Joseph form in its Cholesky factor, ``P - V V^T``) or ``"joseph"``
        (the literal Joseph product), see :func:`dbnslam.ekf.update`.  The unscented update
        has the first only.
    linearization
        Where the Jacobians are evaluated (:mod:`dbnslam.ekf.linearization`): ``"estimate"``
        (the dissertation's EKF), ``"truth"`` (the ideal EKF, simulation only),
        ``"first-estimates"`` (FEJ) or ``"observability-constrained"`` (OC); the last three
        need first-order propagation and the standard update.
    update
        The update stage's form (:mod:`dbnslam.ekf.updates`): ``"standard"`` (eqs.
        2.23-2.29), ``"iterated"`` (Gauss-Newton on each update, Bell & Cathey 1993),
        ``"unscented"`` (UKF-SLAM, Martinez-Cantin & Castellanos 2005; needs
        ``propagation="unscented"``) or ``"invariant"`` (the right-invariant EKF of Barrau &
        Bonnabel 2015, reported in global coordinates; needs first-order propagation).
    range_initialization
        Range-only data: ``"fit"`` (default; a beacon joins the state with the fit of its
        buffered ranges and no cross-covariance, :mod:`dbnslam.ekf.delayed`) or ``"cloning"``
        (the robot's position at every buffered range stays in the state as a clone until the
        beacon is placed; then every buffered range is applied as a proper update and the clones
        are marginalized, :mod:`dbnslam.ekf.cloning`).  Refused on other data
        (:meth:`check_applies`).
    iterations, tolerance
        The iterated update's: at most ``iterations`` linearizations (default 10), stopping when
        the step is below ``tolerance`` (default 1e-10).  Given with another update they are
        refused, not ignored.

    Raises
    ------
    EKFOptionError
        naming the field, for an unknown choice, a value out of range or a combination that does
        not exist (e.g. ``iterations`` without ``update="iterated"``).
    """

    propagation: str = "first-order"
    association: str | None = None
    gate: float = 0.99
    new_landmark: float = 0.9999
    jcbb_max_nodes: int = 20000
    batch: bool = True
    covariance_form: str = "cholesky"
    linearization: str = "estimate"
    update: str = "standard"
    iterations: int | None = None
    tolerance: float | None = None
    range_initialization: str = "fit"

    def __post_init__(self) -> None:
        for name, choices in (
            ("propagation", PROPAGATIONS),
            ("covariance_form", COVARIANCE_FORMS),
            ("linearization", LINEARIZATIONS),
            ("update", UPDATES),
            ("range_initialization", RANGE_INITIALIZATIONS),
        ):
            if getattr(self, name) not in choices:
                raise EKFOptionError(
                    f"EKFOptions: unknown {name} {getattr(self, name)!r}; choose from {choices}"
                )
        if self.association is not None and self.association not in ASSOCIATION_METHODS:
            raise EKFOptionError(
                f"EKFOptions: unknown association {self.association!r}; choose from "
                f"{ASSOCIATION_METHODS} or None (known ids when the data have them, else jcbb)"
            )
        _probability(self.gate, "gate")
        _probability(self.new_landmark, "new_landmark")
        if not self.gate < self.new_landmark:
            raise EKFOptionError(
                f"EKFOptions: need gate < new_landmark, got {self.gate} and {self.new_landmark}"
            )
        whole = isinstance(self.jcbb_max_nodes, int) and not isinstance(self.jcbb_max_nodes, bool)
        if not whole or self.jcbb_max_nodes < 1:
            raise EKFOptionError(
                f"EKFOptions: jcbb_max_nodes must be a whole number >= 1, got "
                f"{self.jcbb_max_nodes!r}"
            )
        if not isinstance(self.batch, bool):
            raise EKFOptionError(f"EKFOptions: batch must be True or False, got {self.batch!r}")
        self._check_iterated()
        self._check_combination()
        if self.association is not None:
            self._check_association_fields(self.association, "")

    def _check_association_fields(self, method: str, why: str) -> None:
        """Refuse the association fields ``method`` would ignore: ``gate`` and
        ``new_landmark`` apply to ``nn`` and ``jcbb``, ``jcbb_max_nodes`` to ``jcbb``
        (``why``: how the data decided ``method``, or empty where it was given)."""
        applies = {"gate": ("nn", "jcbb"), "new_landmark": ("nn", "jcbb")}
        applies["jcbb_max_nodes"] = ("jcbb",)
        for name, methods in applies.items():
            if getattr(self, name) != _DEFAULTS[name] and method not in methods:
                said = " or ".join(repr(m) for m in methods)
                raise EKFOptionError(
                    f"EKFOptions: {name} applies to association {said}"
                    + (f"; {why}" if why else f", not {method!r}")
                )

    def check_applies(self, sensor: str, known_association: bool, dataset: str) -> None:
        """Refuse, naming both, an option set away from its default that data of this
        ``sensor`` kind and association would ignore (DESIGN.md: options are never ignored):
        ``range_initialization`` on data that are not range-only, the association fields
        where the association (decided by the data's ids when not given) does not use them.

        Raises
        ------
        EKFOptionError
            e.g. "range_initialization applies to range-only data; dataset 'esde' is
            relative-position"."""
        ranges = models.sensor_model(sensor).initialization == "trilateration"
        if self.range_initialization != _DEFAULTS["range_initialization"] and not ranges:
            raise EKFOptionError(
                f"EKFOptions: range_initialization applies to range-only data; dataset "
                f"{dataset!r} is {sensor}"
            )
        if self.association is None:  # decided by the data's ids
            if known_association:
                why = f"dataset {dataset!r} names its landmarks, so its association is 'known'"
                self._check_association_fields("known", why + " (set association='nn' or 'jcbb')")
            else:
                why = f"dataset {dataset!r} names no landmarks, so its association is 'jcbb'"
                self._check_association_fields("jcbb", why)

    def _check_iterated(self) -> None:
        for name in ITERATED_DEFAULTS:
            if getattr(self, name) is not None and self.update != "iterated":
                raise EKFOptionError(
                    f"EKFOptions: {name} applies to update='iterated' only "
                    f"(got update={self.update!r})"
                )
        n, tol = self.iterations, self.tolerance
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise EKFOptionError(f"EKFOptions: iterations must be a whole number >= 1, got {n!r}")
        if tol is not None and not (
            isinstance(tol, int | float)
            and not isinstance(tol, bool)
            and math.isfinite(tol)
            and tol > 0
        ):
            raise EKFOptionError(f"EKFOptions: tolerance must be a positive number, got {tol!r}")

    def _check_combination(self) -> None:
        if self.linearization != "estimate" and (
            self.propagation != "first-order" or self.update != "standard"
        ):
            raise EKFOptionError(
                f"EKFOptions: linearization {self.linearization!r} needs "
                "propagation='first-order' and update='standard'"
            )
        if self.update == "unscented":
            if self.propagation != "unscented":
                raise EKFOptionError(
                    "EKFOptions: update='unscented' needs propagation='unscented' (UKF-SLAM "
                    "uses sigma points in every stage)"
                )
            if self.covariance_form != "cholesky":
                raise EKFOptionError(
                    "EKFOptions: update='unscented' updates the covariance as P - V V^T only; "
                    f"covariance_form={self.covariance_form!r} does not apply to it"
                )
        if self.update == "invariant" and self.propagation != "first-order":
            raise EKFOptionError(
                "EKFOptions: update='invariant' needs propagation='first-order' (the "
                "right-invariant error's prediction is the first-order one)"
            )

    def replace(self, **changes) -> EKFOptions:
        """A copy with ``changes``, validated again."""
        return _replace(self, changes, "EKFOptions.replace")

    def resolved(self, known_association: bool) -> EKFOptions:
        """These options with ``association`` decided for data with (or without) landmark
        ids, and the iterated update's defaults filled in."""
        changes = {}
        if self.association is None:
            changes["association"] = "known" if known_association else "jcbb"
        if self.update == "iterated":
            changes.update({k: v for k, v in ITERATED_DEFAULTS.items() if getattr(self, k) is None})
        return replace(self, **changes) if changes else self

    def association_options(self, known_association: bool) -> AssociationOptions:
        """The :class:`~dbnslam.ekf.association.AssociationOptions` these options stand for."""
        method = self.resolved(known_association).association
        return AssociationOptions(method, self.gate, self.new_landmark, self.jcbb_max_nodes)

    def as_dict(self) -> dict:
        """The fields as plain values (for metadata and tables)."""
        return asdict(self)


#: Every field's default (what "set" means for an option that does not apply).
_DEFAULTS = {f.name: f.default for f in fields(EKFOptions)}


def _replace(options: EKFOptions, changes: dict, where: str) -> EKFOptions:
    names = {f.name for f in fields(EKFOptions)}
    if unknown := sorted(set(changes) - names):
        raise EKFOptionError(f"{where}: EKFOptions has no field {unknown}; fields: {sorted(names)}")
    return replace(options, **changes)


#: The EKF and its variants, each an :class:`EKFOptions` of the same filter and stages:
#: ``ideal-ekf`` evaluates every Jacobian at the truth (simulation only; Huang, Mourikis &
#: Roumeliotis, IJRR 2010), ``fej-ekf`` at the first estimates (the same authors, ICRA 2008),
#: ``oc-ekf`` projects the measurement Jacobians onto the observability constraint (IJRR
#: 2010), ``iekf`` iterates each update to convergence (Bell & Cathey 1993), ``ukf`` is the
#: unscented SLAM of Martinez-Cantin & Castellanos (2005): sigma points over the robot (and the
#: landmarks involved) in prediction, initialization and update, ``invariant-ekf`` the
#: right-invariant EKF-SLAM of Barrau & Bonnabel (2015), reported in global coordinates;
#: ``ekf-nn`` and ``ekf-jcbb`` are the EKF associating by nearest neighbour and by joint
#: compatibility (Neira & Tardos 2001) whether or not the dataset names the landmarks, so both
#: can be scored side by side (the smoothers replay ``ekf``'s association).
VARIANTS: dict[str, EKFOptions] = {
    "ekf": EKFOptions(),
    "ideal-ekf": EKFOptions(linearization="truth"),
    "fej-ekf": EKFOptions(linearization="first-estimates"),
    "oc-ekf": EKFOptions(linearization="observability-constrained"),
    "iekf": EKFOptions(update="iterated"),
    "ukf": EKFOptions(propagation="unscented", update="unscented"),
    "invariant-ekf": EKFOptions(update="invariant"),
    "ekf-nn": EKFOptions(association="nn"),
    "ekf-jcbb": EKFOptions(association="jcbb"),
}

#: The fields that make a variant what it is (those its options change from the EKF's).
_IDENTITY = ("propagation", "linearization", "update", "association")


def variant_options(name: str, options: EKFOptions | None = None) -> EKFOptions:
    """The options the variant ``name`` of :data:`VARIANTS` runs with, given the user's
    ``options`` for it: the variant's own fields (``linearization``, ``update``,
    ``propagation``) over ``options`` where it leaves them at the EKF's default.

    Raises
    ------
    EKFOptionError
        when ``name`` is not a variant, ``options`` is not an :class:`EKFOptions`, or it sets
        one of the variant's own fields to something else (``fej-ekf`` with
        ``linearization="truth"`` is not the FEJ-EKF).
    """
    if name not in VARIANTS:
        raise EKFOptionError(f"unknown EKF variant {name!r}; choose from {tuple(VARIANTS)}")
    variant = VARIANTS[name]
    if options is None:
        return variant
    if not isinstance(options, EKFOptions):
        raise EKFOptionError(
            f"options of {name!r} must be an ekf.EKFOptions, not {type(options).__name__}"
        )
    default = EKFOptions()
    changes = {}
    for field in _IDENTITY:
        own, given = getattr(variant, field), getattr(options, field)
        if own == getattr(default, field) or given == own:
            continue
        if given != getattr(default, field):
            raise EKFOptionError(
                f"options of {name!r}: {field}={given!r} is not this variant ({name!r} is "
                f"{field}={own!r}); run 'ekf' with these options instead"
            )
        changes[field] = own
    return options.replace(**changes) if changes else options
