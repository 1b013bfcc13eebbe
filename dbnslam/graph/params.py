"""The smoothers' options, one typed object per method in GTSAM's params style, validated once."""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam

from ..errors import InvalidArgument

__all__ = ["BatchParams", "FixedLagParams", "ISAM2Params", "params_for"]


def _positive(value, name: str, where: str, integer: bool = False) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if integer:
        ok = ok and float(value).is_integer()
    if not ok or value <= 0:
        kind = "a positive integer" if integer else "a positive number"
        raise InvalidArgument(f"{where}: {name} must be {kind}, got {value!r}")


@dataclass(frozen=True)
class BatchParams:
    """Batch Levenberg-Marquardt (``gtsam.LevenbergMarquardtParams`` with these changes):
    ``max_iterations`` outer iterations at most."""

    max_iterations: int = 100

    def __post_init__(self) -> None:
        _positive(self.max_iterations, "max_iterations", "BatchParams", integer=True)

    def gtsam(self) -> gtsam.LevenbergMarquardtParams:
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(int(self.max_iterations))
        return params


@dataclass(frozen=True)
class ISAM2Params:
    """iSAM2 (``gtsam.ISAM2Params``): relinearize variables whose update exceeds
    ``relinearize_threshold`` (tangent-space norm), checked every ``relinearize_skip`` steps."""

    relinearize_threshold: float = 0.1
    relinearize_skip: int = 10

    def __post_init__(self) -> None:
        _positive(self.relinearize_threshold, "relinearize_threshold", type(self).__name__)
        _positive(self.relinearize_skip, "relinearize_skip", type(self).__name__, integer=True)

    def gtsam(self) -> gtsam.ISAM2Params:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(float(self.relinearize_threshold))
        params.relinearizeSkip = int(self.relinearize_skip)
        return params


@dataclass(frozen=True)
class FixedLagParams(ISAM2Params):
    """``gtsam.IncrementalFixedLagSmoother`` over a window of ``lag`` steps, on iSAM2 with these
    relinearization settings."""

    lag: float = 50.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive(self.lag, "lag", "FixedLagParams")


_BY_METHOD = {"batch": BatchParams, "isam2": ISAM2Params, "fixed-lag": FixedLagParams}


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
            raise InvalidArgument(
                f"smooth(method={method!r}): {others} do not apply to {method!r} "
                f"({cls.__name__} has {fields})" + (f"; the others go in {hint}" if apply else "")
            )
        raise InvalidArgument(f"smooth(method={method!r}): {apply} go in its options: {hint}")
    if params is None:
        return cls()
    if type(params) is not cls:
        raise InvalidArgument(
            f"smooth(method={method!r}): params must be {cls.__name__} (fields {fields}), "
            f"not {type(params).__name__}"
        )
    return params
