"""What the commands read from their arguments: the dataset (``--dataset``, ``--seed``,
``--without-ids``) and the estimators' options objects (``--option``).  Shared by
:mod:`dbnslam.cli` and :mod:`dbnslam.cli_files`; the heavy modules are imported inside."""

from __future__ import annotations

import argparse

from .errors import DbnslamError

__all__ = ["_load_data", "_options", "outside_estimators"]


def _load_data(args: argparse.Namespace):
    """``(data, world, simulated)``: the dataset ``--dataset`` names (a simulated world with
    ``--seed``), its ids hidden with ``--without-ids``."""
    from . import datasets

    world = args.dataset.removeprefix("sim-")
    simulated = world in datasets.WORLDS
    if args.seed < 0:
        raise DbnslamError(f"--seed must be >= 0, got {args.seed}")
    data = datasets.load(args.dataset, **({"seed": args.seed} if simulated else {}))
    if getattr(args, "without_ids", False):  # the ids are kept to score association against
        data = data.without_association()
    return data, world, simulated


def _options(args: argparse.Namespace) -> dict:
    """The estimators' options objects from ``--option NAME.FIELD=VALUE``."""
    from .compare.builtins import options_from_text

    return options_from_text(args.option or [])


def outside_estimators(args: argparse.Namespace, command: str, rerun: bool) -> dict:
    """``{name: path or callable}`` from ``--estimate NAME=PATH|MODULE:FUNCTION``: a path to an
    estimate file as it is, ``MODULE:FUNCTION`` imported (this runs the user's module).
    ``rerun``: the command calls each estimator on worlds of its own (Monte Carlo, the
    noise-free twin), so an estimate file, which is of one dataset, is refused."""
    from .cliargs import estimator_spec
    from .compare import CompareError
    from .compare.estimators import import_factory

    out: dict = {}
    for name, spec in getattr(args, "estimate", None) or []:
        if name in out:
            raise CompareError(f"--estimate: two estimates are named {name!r}")
        if estimator_spec(spec) == "factory":
            out[name] = import_factory(spec, name)
        elif rerun:
            raise CompareError(
                f"--estimate {name}={spec}: {command} runs the estimator on worlds of its own, "
                "and an estimate file is of one dataset; give MODULE:FUNCTION, a function "
                "Dataset -> Estimate"
            )
        else:
            out[name] = spec
    return out
