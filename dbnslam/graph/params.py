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


def params_for(method: str, params, **legacy):
    """The options object of ``method``: ``params`` itself, or built from the keyword options
    ``max_iterations``, ``relinearize_threshold``, ``relinearize_skip``, ``lag`` that apply to
    it (the others are ignored, as before options objects existed)."""
    cls = _BY_METHOD[method]
    given = {k: v for k, v in legacy.items() if v is not None}
    if params is not None:
        if not isinstance(params, cls):
            raise InvalidArgument(
                f"smooth(method={method!r}): params must be a {cls.__name__}, "
                f"not {type(params).__name__}"
            )
        if given:
            raise InvalidArgument(
                f"smooth: give either params or the keyword options {sorted(given)}, not both"
            )
        return params
    fields = cls.__dataclass_fields__
    return cls(**{k: v for k, v in given.items() if k in fields})
