"""The ``dbnslam export`` and ``dbnslam explore`` commands: files other programs open (TUM,
KITTI, g2o; the offline stage explorer page).  Thin argument handling over
:mod:`dbnslam.exports` and :mod:`dbnslam.explorer_page`."""

from __future__ import annotations

import argparse
from pathlib import Path

from .errors import DbnslamError
from .interrupts import check_signals

__all__ = ["cmd_explore", "cmd_export"]


def _sources(args: argparse.Namespace) -> str:
    """Which export was asked for: ``estimate-file``, ``estimator``, ``truth`` or ``dbn``, or a
    one-line error naming the arguments that do not go together."""
    if args.estimate is not None:
        if args.estimator or args.truth:
            raise DbnslamError("export: --estimator and --truth go with --dataset, not --estimate")
        return "estimate-file"
    if args.estimator and args.truth:
        raise DbnslamError("export: give --estimator or --truth, not both")
    if args.estimator:
        return "estimator"
    if args.truth:
        return "truth"
    if args.format != "g2o":
        raise DbnslamError(
            f"export --dataset {args.dataset}: say what to export as {args.format}: "
            "--estimator NAME, --truth, or --format g2o for the DBN"
        )
    return "dbn"


def cmd_export(args: argparse.Namespace) -> int:
    """Write an estimate (a file's or a built-in estimator's), a dataset's truth or its DBN
    in the format ``--format``; print the paths written."""
    from . import exports
    from .cliinputs import _load_data, _options

    try:
        args.format = exports.format_for(args.out, args.format)
    except exports.ExportError as exc:
        raise DbnslamError(f"export: {exc}") from None
    kind = _sources(args)
    out = Path(args.out)
    check_signals()
    if kind == "estimate-file":
        from .estimates import load_estimate

        name, path = args.estimate
        if out.exists() and out.resolve() == Path(path).resolve():
            raise DbnslamError(f"{out}: is the input estimate; refusing to write over it")
        written = exports.export_estimate(load_estimate(path, name=name), out, args.format)
    else:
        source = Path(args.dataset)
        if source.exists() and out.exists() and out.samefile(source):
            raise DbnslamError(f"{out}: is the input dataset; refusing to write over it")
        if kind != "dbn" and args.format == "g2o":
            raise DbnslamError("export: g2o holds a dataset's DBN; drop --estimator/--truth")
        try:  # before a run that may be long
            exports.check_export_target(out, args.format)
        except exports.ExportError as exc:
            raise DbnslamError(str(exc)) from None
        data, _, _ = _load_data(args)
        if kind == "dbn":
            written = exports.export_dataset(data, out)
        elif kind == "truth":
            written = exports.export_truth(data, out, args.format)
        else:
            from .compare.builtins import run_builtins

            progress = False if args.no_progress else None
            runs = run_builtins([args.estimator], data, _options(args), progress, where="export")
            estimate = runs.estimates[args.estimator]
            written = exports.export_estimate(estimate, out, args.format)
    if kind in ("estimate-file", "estimator") and args.format == "tum" and len(written) == 1:
        print(f"{out}: the estimate has no pose covariances; no .cov.csv sidecar written")
    for path in written:
        print(path)
    return 0


def cmd_explore(args: argparse.Namespace) -> int:
    """Write the stage explorer of a simulated world as one offline HTML page."""
    from .explorer_page import write_explorer_page

    if args.seed < 0:
        raise DbnslamError(f"--seed must be >= 0, got {args.seed}")
    check_signals()
    path = write_explorer_page(args.world, args.out, steps=args.steps, seed=args.seed)
    print(path)
    return 0
