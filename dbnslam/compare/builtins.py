"""The toolkit's own estimators by name, run the one way every caller runs them.

:func:`run_builtins` is the only place that knows what a built-in estimator needs from another:

* with a dataset that has no landmark ids, the smoothers replay the association of the EKF of
  the same run (``options["ekf"]``), since a factor graph needs every measurement's landmark;
* batch Levenberg-Marquardt starts from the EKF's estimate (from dead reckoning it can take 70+
  iterations and stop in a worse local minimum, as on Victoria Park);
* each estimator computes what its :class:`~dbnslam.estimates.Estimate` holds: the smoothers
  their filtering marginals (``isam2``, ``fixed-lag``, ``prefix-batch``) or every pose's
  smoothed marginal (``batch``).

So :func:`~dbnslam.compare.compare`, each run of :func:`~dbnslam.compare.monte_carlo` and
``dbnslam estimate`` give the same estimate for the same data and options.

>>> import dbnslam as ds
>>> data = ds.datasets.load("dissertation")
>>> runs = run_builtins(["batch"], data)
>>> list(runs.estimates), runs.ran
(['batch'], ('ekf', 'batch'))
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from dataclasses import fields as dataclass_fields
from functools import partial

import numpy as np

from .. import ekf as ekf_
from .. import graph, models
from ..datasets import Dataset, check_dataset
from ..datasets.textio import parse_float, parse_int
from ..errors import DbnslamError, OptionsError
from ..estimates import Estimate
from ..parallel import Background, TaskFailure
from .reference_gap import evenly_spaced_steps, exact_at, start_from, with_reference_gap

__all__ = [
    "ESTIMATORS",
    "OPTION_TYPES",
    "BuiltinRuns",
    "CompareError",
    "CompareOptionError",
    "check_options",
    "failure",
    "options_from_text",
    "plan",
    "run_builtins",
]

#: The smoothers, in the order they run, with the type of their options.
SMOOTHERS = {
    "isam2": graph.ISAM2Params,
    "fixed-lag": graph.FixedLagParams,
    "batch-fixed-lag": graph.BatchFixedLagParams,
    "prefix-batch": graph.PrefixBatchParams,
    "batch": graph.BatchParams,
}

#: The toolkit's own estimators, by name: the EKF and its variants (:data:`dbnslam.ekf.VARIANTS`),
#: then the smoothers.
ESTIMATORS = (*ekf_.VARIANTS, *SMOOTHERS)

#: The options object each built-in estimator takes.
OPTION_TYPES = {**{name: ekf_.EKFOptions for name in ekf_.VARIANTS}, **SMOOTHERS}


class CompareError(DbnslamError, ValueError):
    """Bad input to :func:`compare` or :func:`monte_carlo`."""


class CompareOptionError(CompareError, OptionsError):
    """Bad options of the estimators given to :func:`compare` or :func:`monte_carlo` (an
    :class:`~dbnslam.errors.OptionsError`, as every option error)."""


def plan(names: Sequence[str], data: Dataset, where: str = "run_builtins") -> tuple[str, ...]:
    """The order the built-in estimators ``names`` run in on ``data``: the EKF first when it
    is asked for or the others need it (module docstring), then the other variants, then the
    smoothers (iSAM2, fixed-lag, batch).  Raises :class:`CompareError` for an unknown or
    repeated name."""
    names = tuple(names)
    if unknown := [n for n in names if n not in ESTIMATORS]:
        raise CompareError(f"{where}: unknown estimators {unknown}; choose from {ESTIMATORS}")
    if len(set(names)) != len(names):
        raise CompareError(f"{where}: estimators {list(names)} name one twice")
    smoothers = [n for n in SMOOTHERS if n in names]
    needs_ekf = "batch" in names or (bool(smoothers) and not data.known_association)
    filters = [n for n in ekf_.VARIANTS if n in names or (n == "ekf" and needs_ekf)]
    return (*filters, *smoothers)


def check_options(
    order: Sequence[str], options: Mapping | None, where: str, data: Dataset | None = None
) -> dict:
    """``options`` checked against the estimators that run (``order``, from :func:`plan`): a
    mapping ``{name: options object}`` whose names run, each value of its estimator's type
    (:data:`OPTION_TYPES`), merged with the variant's own fields for the EKF variants
    (:func:`dbnslam.ekf.variant_options`), and, given ``data``, each EKF option applying to
    it (:meth:`dbnslam.ekf.EKFOptions.check_applies`: refused before any run, not in every
    run of a Monte Carlo).  Raises :class:`CompareOptionError` naming the estimator and what
    is wrong."""
    out = _checked_options(order, options, where)
    if data is not None:
        for name, value in out.items():
            if isinstance(value, ekf_.EKFOptions):
                try:
                    value.check_applies(data.sensor, data.known_association, data.name)
                except DbnslamError as exc:
                    raise CompareOptionError(f"{where}: options of {name!r}: {exc}") from None
    return out


def _checked_options(order: Sequence[str], options: Mapping | None, where: str) -> dict:
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise CompareOptionError(
            f"{where}: options must be a mapping {{estimator: options object}}, "
            f"not {type(options).__name__}"
        )
    out = {}
    for name, value in options.items():
        if name not in OPTION_TYPES:
            raise CompareOptionError(
                f"{where}: options for {name!r}, which is not a built-in estimator "
                f"(choose from {ESTIMATORS})"
            )
        if name not in order:
            raise CompareOptionError(
                f"{where}: options for {name!r}, which does not run here (running: {list(order)})"
            )
        expected = OPTION_TYPES[name]
        if type(value) is not expected:  # exactly: a FixedLagParams is no ISAM2Params here
            raise CompareOptionError(
                f"{where}: options for {name!r} must be a {expected.__module__.split('.')[1]}."
                f"{expected.__name__}, not {type(value).__name__}"
            )
        try:
            out[name] = ekf_.variant_options(name, value) if name in ekf_.VARIANTS else value
        except DbnslamError as exc:
            raise CompareOptionError(f"{where}: {exc}") from None
    return out


@dataclass(frozen=True, eq=False)
class BuiltinRuns:
    """What :func:`run_builtins` ran: ``estimates`` and native ``results`` (an
    :class:`~dbnslam.ekf.EKFResult` or :class:`~dbnslam.graph.SmootherResult`) of the
    requested estimators in their order, ``seconds`` the wall time of each estimator that ran,
    ``ran`` the order they ran in (the EKF first when the others need it, even if not
    requested), and ``association`` ``(M,)`` the landmark of each measurement the smoothers
    used (the EKF's association when the dataset has no ids, else ``None``)."""

    estimates: dict[str, Estimate]
    results: dict[str, object]
    seconds: dict[str, float] = field(default_factory=dict)
    ran: tuple[str, ...] = ()
    association: np.ndarray | None = None
    beside: tuple[str, ...] = ()  # the estimators that ran in a process of their own
    waited: float = 0.0  # seconds this process waited for them once its own work was done


def run_builtins(
    names: Sequence[str],
    data: Dataset,
    options: Mapping | None = None,
    progress: bool | None = None,
    *,
    gap_steps: int = 0,
    where: str = "run_builtins",
    failures: dict | None = None,
    jobs: int = 1,
    engine: str = "readable",
) -> BuiltinRuns:
    """Run the built-in estimators ``names`` (any of :data:`ESTIMATORS`) on ``data``, each
    with its options object from ``options`` (``{name: EKFOptions | ISAM2Params |
    FixedLagParams | PrefixBatchParams | BatchParams}``; the defaults where absent), the
    dependencies first (module docstring).  ``progress``: progress bars on stderr (default:
    as the output can show it).

    ``gap_steps > 0``: when ``isam2`` runs without ``prefix-batch`` (and the sensor places a
    landmark from one measurement: not range-only data), also measure how far its
    per-step estimate is from the optimum of the same data at about ``gap_steps`` evenly spaced
    steps (and the last) and at the steps of its largest updates: iSAM2 records its graph
    error at the evenly spaced ones (``error_every``, which changes no estimate),
    ``prefix-batch`` solves those prefixes (started from batch's estimate, else the EKF's), and
    the iSAM2 estimate's metadata ``reference_gap`` holds, per step, the error gap, the
    Mahalanobis distance of iSAM2's filtering mean under the exact marginal, and the
    covariance's ratio eigenvalues and KL against it (:mod:`.reference_gap`).

    ``failures``: a dict to record, instead of raising, the error of an estimator that fails
    (``{name: failure(exc)}``, :func:`failure`); it is then left out of the result, and so are
    the estimators that need it (a smoother replaying the EKF's association, batch starting
    from the EKF's estimate).  Monte Carlo runs use it: one estimator's failure is a failed
    run of that estimator, not the end of the table.

    ``jobs > 1``: up to ``jobs - 1`` of the smoothers that need nothing from the EKF (known
    association; not batch, which starts from the EKF's estimate) run each in a worker process
    of their own (:class:`dbnslam.parallel.Background`) while this process runs the rest; the
    numbers are the same, bit for bit, as one after another (each is a deterministic function
    of the data and its options), and so are the errors raised.  The smoothers run beside the
    others show no progress bar of their own (``BuiltinRuns.beside`` names them).

    ``engine``: the EKF variants' (:func:`dbnslam.ekf.run`): ``"readable"`` (default) or
    ``"auto"`` (the compiled kernels where the options have them; Monte Carlo's).

    Raises
    ------
    CompareError
        for an unknown or repeated name, or options that do not apply (module
        :func:`check_options`); the estimators' own errors as they raise them (unless
        ``failures`` records them).
    """
    check_dataset(data, where)
    names = tuple(names)
    order = plan(names, data, where)
    options = check_options(order, options, where, data)
    every = None
    # where one measurement cannot place a landmark it waits for more (graph/prefix.py)
    exact_possible = models.sensor_model(data.sensor).places
    if gap_steps and "isam2" in order and "prefix-batch" not in order and exact_possible:
        every = max(1, -(-data.num_steps // int(gap_steps)))  # ceil: about gap_steps steps
        isam2 = options.get("isam2", graph.ISAM2Params())
        covered = isam2.filter_every  # checked where iSAM2 keeps its filtering marginal
        every = -(-every // covered) * covered
        if isam2.error_every is None and not isam2.converge:
            options["isam2"] = replace(isam2, error_every=every)
    results, estimates, seconds = {}, {}, {}
    filt, association = None, None
    with ExitStack() as stack:
        beside = {
            name: stack.enter_context(Background(partial(_beside, data, options.get(name)), name))
            for name in _beside_names(order, data, jobs)
        }
        for name in order:
            if name not in beside:
                filt, association = _one(
                    name, data, options, progress, failures, filt, association, results,
                    estimates, seconds, engine,
                )  # fmt: skip
        evenly = None  # the check's evenly spaced exact solves, here while iSAM2 runs beside
        if every is not None and "isam2" in beside:
            steps = evenly_spaced_steps(data.num_steps, every)
            evenly = exact_at(data, steps, association, estimates.get("batch", filt))
        t_wait = time.perf_counter()
        for name, job in beside.items():
            _collect(name, job.result(), failures, results, estimates, seconds)
        waited = time.perf_counter() - t_wait if beside else 0.0
    ran = [n for n in order if n in results]
    results, estimates = {n: results[n] for n in ran}, {n: estimates[n] for n in ran}
    seconds = {n: seconds[n] for n in ran}
    if every is not None and "isam2" in estimates:
        start = estimates.get("batch", filt)
        estimates["isam2"] = with_reference_gap(
            data, estimates["isam2"], results["isam2"], every, association, start, evenly
        )
    return BuiltinRuns(
        {n: estimates[n] for n in names if n in estimates},
        {n: results[n] for n in names if n in results},
        seconds,
        tuple(order),
        association,
        tuple(beside),
        waited,
    )


def _one(
    name, data, options, progress, failures, filt, association, results, estimates, seconds,
    engine="readable",
):  # fmt: skip
    """Run estimator ``name`` here, after those it needs; returns the EKF's estimate and the
    association the smoothers replay (updated when ``name`` is the EKF)."""
    t0 = time.perf_counter()
    try:
        if name in ekf_.VARIANTS:
            chosen = options.get(name, ekf_.VARIANTS[name])
            result = ekf_.run(data, chosen, progress=progress, engine=engine)
            estimate = result.estimate(name)
            if name == "ekf":
                filt = estimate
                association = None if data.known_association else filt.association
        else:
            needs = _needs_ekf(name, data)
            if needs and failures and "ekf" in failures:
                raise CompareError(f"{name} {needs}, which failed")
            result, estimate = _smooth(name, data, options.get(name), association, filt, progress)
    except Exception as exc:  # noqa: BLE001 - recorded per estimator when asked to
        if failures is None:
            raise
        failures[name] = failure(exc)
        return filt, association
    seconds[name] = time.perf_counter() - t0
    results[name], estimates[name] = result, estimate
    return filt, association


#: The smoothers worth a process of their own, slowest first (each is seconds to minutes on a
#: long run; the rest of a comparison runs beside them).
_BESIDE = ("isam2", "fixed-lag", "batch-fixed-lag", "prefix-batch")


def _beside_names(order, data, jobs: int) -> list[str]:
    """The estimators of ``order`` to run in processes of their own (at most ``jobs - 1``):
    the slow smoothers that need nothing from the EKF, when something else runs too."""
    if jobs <= 1 or len(order) < 2:
        return []
    free = [n for n in _BESIDE if n in order and _needs_ekf(n, data) is None]
    free = free[: jobs - 1]
    return free if len(free) < len(order) else free[:-1]


def _beside(data, params, name):
    """One smoother in a worker process: ``("ok", result, estimate, seconds)`` or ``("raised",
    the exception)`` (sent back as it is, to be raised or recorded there)."""
    t0 = time.perf_counter()
    try:
        result, estimate = _smooth(name, data, params, None, None, False)
    except Exception as exc:  # noqa: BLE001 - the parent raises or records it
        return ("raised", exc)
    return ("ok", result, estimate, time.perf_counter() - t0)


def _collect(name, outcome, failures, results, estimates, seconds) -> None:
    """Take in what a smoother run beside the others gave (:func:`_beside`)."""
    if isinstance(outcome, TaskFailure):  # its worker died or the result did not come back
        exc = CompareError(f"{name}: {outcome.reason}")
    elif outcome[0] == "raised":
        exc = outcome[1]
    else:
        _, results[name], estimates[name], seconds[name] = outcome
        return
    if failures is None:
        raise exc
    failures[name] = failure(exc)


def _needs_ekf(name: str, data: Dataset) -> str | None:
    """What smoother ``name`` takes from the EKF on ``data`` (said in words), or ``None``."""
    if not data.known_association:
        return "replays the EKF's association"
    if name == "batch":
        return "starts from the EKF's estimate"
    return None


def failure(exc: BaseException) -> dict:
    """``{"error": "Type: message" (one line), "traceback": the formatted traceback, "kind":
    "raised"}`` of an estimator's exception, picklable and kept by Monte Carlo results."""
    message = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    text = f"{type(exc).__name__}: {message}" if message else type(exc).__name__
    return {"error": text, "traceback": "".join(traceback.format_exception(exc)), "kind": "raised"}


def _smooth(name, data, params, association, start: Estimate | None, progress):
    """One smoother: batch from the EKF's estimate, every smoother replaying ``association``."""
    initial = None
    if name == "batch" and start is not None:
        initial = start_from(start)
    result = graph.smooth(
        data,
        name,
        params=params,
        initial=initial,
        association=association,
        pose_marginals=name == "batch",  # what the estimate holds (module docstring)
        progress=progress,
        check=False,  # compare and monte_carlo report a failed check themselves
    )
    estimate = result.estimate()
    if association is not None:
        estimate = replace(estimate, association=np.asarray(association))
    return result, estimate


def options_from_text(assignments: Sequence[str], where: str = "--option") -> dict:
    """Options objects from ``NAME.FIELD=VALUE`` texts (the command line's ``--option``):
    ``["ekf.gate=0.999", "isam2.relinearize_threshold=0.01"]`` gives ``{"ekf":
    EKFOptions(gate=0.999), "isam2": ISAM2Params(relinearize_threshold=0.01)}``; an EKF
    variant starts from its own options (:data:`dbnslam.ekf.VARIANTS`).  Values are read by the
    field's type (plain numbers only; ``true``/``false``; ``none`` where a field may be
    unset).  Raises :class:`CompareError` naming the text and what is wrong."""
    fields_of = {name: {f.name: f for f in dataclass_fields(t)} for name, t in OPTION_TYPES.items()}
    changes: dict[str, dict] = {}
    for text in assignments:
        key, sep, value = str(text).partition("=")
        name, dot, field_name = key.strip().rpartition(".")
        if not sep or not dot or not name or not field_name:
            raise CompareOptionError(
                f"{where} {text!r}: expected NAME.FIELD=VALUE, e.g. ekf.gate=0.999"
            )
        if name not in OPTION_TYPES:
            raise CompareOptionError(f"{where} {text!r}: {name!r} is not one of {ESTIMATORS}")
        if field_name not in fields_of[name]:
            raise CompareOptionError(
                f"{where} {text!r}: {name!r} has no option {field_name!r}; its options: "
                f"{sorted(fields_of[name])}"
            )
        if field_name in changes.setdefault(name, {}):
            raise CompareOptionError(f"{where} {text!r}: {name}.{field_name} is given twice")
        field = fields_of[name][field_name]
        changes[name][field_name] = _field_value(field, value.strip(), text, where)
    out = {}
    for name, values in changes.items():
        base = ekf_.VARIANTS[name] if name in ekf_.VARIANTS else OPTION_TYPES[name]()
        try:
            out[name] = replace(base, **values)
        except DbnslamError as exc:
            raise CompareOptionError(f"{where}: {name}: {exc}") from None
    return out


def _field_value(field, text: str, whole: str, where: str):
    """``text`` read as the type the options field is annotated with."""
    kind = str(field.type)
    if "None" in kind and text.lower() == "none":
        return None
    if kind.startswith("bool"):
        if text.lower() in ("true", "false"):
            return text.lower() == "true"
        raise CompareOptionError(f"{where} {whole!r}: {field.name} must be true or false")
    if kind.startswith("int"):
        if (value := parse_int(text)) is None:
            raise CompareOptionError(f"{where} {whole!r}: {field.name} must be a whole number")
        return value
    if kind.startswith("float"):
        if (value := parse_float(text)) is None:
            raise CompareOptionError(f"{where} {whole!r}: {field.name} must be a plain number")
        return value
    return text
