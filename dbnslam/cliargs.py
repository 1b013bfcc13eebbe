"""The ``dbnslam`` command's arguments: the parser of every command and the parsers of the
``NAME=...`` values; :mod:`dbnslam.cli` runs what they parse.  Nothing heavy is imported here,
so ``dbnslam --help`` answers at once."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from . import __version__
from .catalogue import ESTIMATORS

__all__ = ["DEFAULT_DATASET", "DEFAULT_ESTIMATORS", "add_option_argument", "build_parser"]

DEFAULT_DATASET = "loop"
DEFAULT_ESTIMATORS = ("ekf", "isam2", "batch")


class _Parser(argparse.ArgumentParser):
    """Argument errors as one line and exit code 1, like every other error of the command."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(1)


def _parse_estimate(text: str) -> tuple[str, str]:
    """``NAME=PATH`` of ``--estimate``."""
    name, sep, path = text.partition("=")
    if not sep or not name.strip() or not path:
        raise argparse.ArgumentTypeError(f"expected NAME=PATH (an .npz or .csv file), got {text!r}")
    return name.strip(), path


def _parse_estimator(text: str) -> tuple[str, str]:
    """``NAME=PATH`` (an estimate file) or ``NAME=MODULE:FUNCTION`` (a function ``Dataset ->
    Estimate``, imported and run) of the ``--estimate`` of ``compare``, ``consistency``,
    ``check`` and ``validate``: which of the two is decided by :func:`estimator_spec`."""
    name, sep, spec = text.partition("=")
    if not sep or not name.strip() or not spec.strip():
        raise argparse.ArgumentTypeError(
            f"expected NAME=PATH (an .npz or .csv estimate) or NAME=MODULE:FUNCTION, got {text!r}"
        )
    return name.strip(), spec.strip()


#: The suffixes of estimate files (:func:`dbnslam.estimates.load_estimate`).
ESTIMATE_SUFFIXES = (".npz", ".csv")


def estimator_spec(spec: str) -> str:
    """``"path"`` or ``"factory"``: an estimate file (it exists, or ends in .npz / .csv), or
    ``MODULE:FUNCTION``."""
    from pathlib import Path

    if Path(spec).suffix.lower() in ESTIMATE_SUFFIXES or Path(spec).is_file():
        return "path"
    module, sep, function = spec.partition(":")
    return "factory" if sep and module and function else "path"


def add_option_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--option",
        action="append",
        metavar="NAME.FIELD=VALUE",
        help="an option of one built-in estimator, e.g. ekf-nn.gate=0.999, "
        "isam2.relinearize_threshold=0.01, iekf.iterations=3, fixed-lag.lag=20; repeatable "
        "(the fields of ekf.EKFOptions, graph.ISAM2Params, FixedLagParams, BatchParams)",
    )


def add_without_ids_argument(p) -> None:
    p.add_argument(
        "--without-ids",
        action="store_true",
        help="hide the dataset's landmark ids: the estimators associate (the EKF by JCBB), and "
        "their association is scored against the hidden ids (the truth's, or the file's as a "
        "reference)",
    )


def _add_validate_command(sub, commands) -> None:
    p = sub.add_parser(
        "validate",
        help="validate your filter: probes per stage, Monte Carlo, the noise from the smoother; "
        "says which stage is wrong (exit 0 passes, 1 a finding, 2 bad input)",
    )
    p.add_argument(
        "--estimate",
        required=True,
        type=_parse_estimator,
        metavar="NAME=MODULE:FUNCTION|PATH",
        help="your filter: a function Dataset -> dbnslam.Estimate, imported from MODULE (the "
        "current folder included) and run on the probe worlds, the simulated runs and the "
        "dataset (this runs your code); or an estimate file of --dataset (.npz/.csv), for the "
        "checks that need no re-run",
    )
    p.add_argument(
        "--dataset",
        default=None,
        help="your dataset (a name from 'dbnslam datasets' or a path): the single-run verdict "
        "and the noise calibration run on it, the probes and the runs take its sensor and noise",
    )
    p.add_argument("--world", default=None, help="the simulated world of the Monte Carlo")
    p.add_argument("--runs", type=int, default=20, help="Monte Carlo runs (default 20; 0: none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the runs (default 0)")
    p.add_argument(
        "--timeout",
        type=float,
        default=600.0,
        help="seconds each call of your filter may take (default 600)",
    )
    p.add_argument(
        "--fix-noise",
        action="store_true",
        help="also compare on the dataset with the calibrated noise, and show what changes",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--out", default="dbnslam-validation", help="folder (default %(default)s)")
    p.set_defaults(func=commands["validate"])


def build_parser(commands: dict[str, Callable]) -> argparse.ArgumentParser:
    """The parser of every command; ``commands`` maps each command's name to the function
    that runs it (``args.func``)."""
    parser = _Parser(
        prog="dbnslam",
        description="EKF-SLAM (Wang 2004, sec. 2.2) beside a GTSAM smoother of the same DBN.",
    )
    parser.add_argument("--version", action="version", version=f"dbnslam {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("datasets", help="list the named datasets with their sizes")
    p.add_argument("--long", action="store_true", help="also describe each dataset")
    p.set_defaults(func=commands["datasets"])
    p = sub.add_parser("compare", help="EKF beside the smoothers on one dataset; writes a report")
    p.add_argument(
        "--dataset",
        default=DEFAULT_DATASET,
        help="a name from 'dbnslam datasets' or a path: .g2o, .txt / .txt.gz (Victoria Park or "
        f"iSAM's format), .csv (the toolkit's), .mat (Plaza) (default {DEFAULT_DATASET})",
    )
    p.add_argument(
        "--estimators",
        nargs="*",
        default=list(DEFAULT_ESTIMATORS),
        choices=ESTIMATORS,
        metavar="NAME",
        help=f"built-in estimators, any of {' '.join(ESTIMATORS)} "
        f"(default: {' '.join(DEFAULT_ESTIMATORS)}); none with --estimate only",
    )
    p.add_argument(
        "--estimate",
        action="append",
        type=_parse_estimator,
        metavar="NAME=PATH|MODULE:FUNCTION",
        help="add an estimate written by another program (.npz, or .csv with poses and beside "
        "it <stem>.landmarks.csv), or your own estimator: a function Dataset -> "
        "dbnslam.Estimate, imported from MODULE (the current folder included) and run on the "
        "dataset (this runs your code); repeatable",
    )
    p.add_argument("--out", default="dbnslam-report", help="report folder (default: %(default)s)")
    add_without_ids_argument(p)
    p.add_argument("--seed", type=int, default=0, help="seed of simulated datasets (default 0)")
    p.add_argument(
        "--runs",
        type=int,
        default=0,
        help="also run this many Monte Carlo runs (simulated worlds only)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="processes for the estimators: iSAM2 (and other smoothers that need nothing from "
        "the EKF) run beside the rest in N-1 processes of their own, the same numbers "
        "(default: 2 on 2 cores or more where processes fork, as on Linux)",
    )
    add_option_argument(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=commands["compare"])
    p = sub.add_parser("estimate", help="run one built-in estimator; write its estimate file")
    p.add_argument(
        "--dataset",
        default=DEFAULT_DATASET,
        help=f"a name from 'dbnslam datasets' or a path (default {DEFAULT_DATASET})",
    )
    p.add_argument(
        "--estimator",
        required=True,
        choices=ESTIMATORS,
        metavar="NAME",
        help=f"one of {' '.join(ESTIMATORS)}",
    )
    p.add_argument("--out", required=True, help="estimate file, .npz (everything) or .csv")
    add_without_ids_argument(p)
    p.add_argument("--seed", type=int, default=0, help="seed of simulated datasets (default 0)")
    add_option_argument(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=commands["estimate"])
    p = sub.add_parser(
        "consistency", help="Monte Carlo credibility of several estimators, optionally swept"
    )
    p.add_argument("--world", default="esde", help="a simulated world (default: %(default)s)")
    p.add_argument(
        "--sensor",
        default=None,
        help="relative-position, range-bearing, range or bearing (default: the world's)",
    )
    p.add_argument(
        "--measurement-sigma",
        type=float,
        nargs="+",
        default=None,
        metavar="S",
        help="standard deviations of the sensor's components (rad for bearings, m)",
    )
    p.add_argument(
        "--odometry-sigma",
        type=float,
        nargs=3,
        default=None,
        metavar=("DX", "DY", "DTHETA"),
        help="odometry noise per step: m, m, rad (default: the world's)",
    )
    p.add_argument(
        "--unknown-association",
        action="store_true",
        help="measurements without landmark ids: every estimator associates (the EKF by JCBB, "
        "ekf-nn/ekf-jcbb as named, the smoothers replaying the EKF's), scored against the truth",
    )
    p.add_argument(
        "--clutter-rate",
        type=float,
        default=None,
        metavar="RATE",
        help="spurious measurements per step, uniform in the sensor's field (default: the world's)",
    )
    p.add_argument("--runs", type=int, default=50, help="runs per grid point (default 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of the runs (default 0)")
    p.add_argument(
        "--estimators",
        nargs="+",
        default=["ekf", "ideal-ekf", "fej-ekf", "oc-ekf", "iekf", "ukf", "invariant-ekf", "isam2"],
        choices=ESTIMATORS,
        metavar="NAME",
        help=f"any of {' '.join(ESTIMATORS)} (default: the EKF, its variants and iSAM2)",
    )
    p.add_argument(
        "--sweep",
        default=None,
        metavar="NAME=V1,V2,...",
        help="sweep a noise parameter, heading-sigma (deg per step) or range-sigma (m), or one "
        "estimator's option, e.g. isam2.relinearize_threshold=0.1,0.01,0.001 or "
        "isam2.converge=false,true",
    )
    p.add_argument(
        "--estimate",
        action="append",
        type=_parse_estimator,
        metavar="NAME=MODULE:FUNCTION",
        help="add your own estimator: a function Dataset -> dbnslam.Estimate, imported from "
        "MODULE (the current folder included) and called on every simulated run (this runs "
        "your code; an estimate file, NAME=PATH, is of one dataset and cannot be rerun); "
        "repeatable",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a Dask scheduler address (tcp://host:8786) to run on; default: local processes",
    )
    p.add_argument(
        "--executor",
        default=None,
        metavar="WHERE",
        help="where the runs run: local (default: worker processes here), serial, "
        "dask://HOST:PORT, slurm (one job array through submitit) or submitit-local "
        "(submitit's local mode); the numbers are the same wherever they run",
    )
    p.add_argument(
        "--slurm",
        default=None,
        metavar="KEY=VALUE,...",
        help="with --executor slurm: submitit's options, e.g. partition=gpu,time=60,mem_gb=4 "
        "(SLURM's get slurm_ in front; job logs go to OUT-submitit/)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=600.0,
        metavar="S",
        help="seconds one run may take before its worker is ended and the run counted as failed "
        "(on a scheduler: seconds without any run finishing; default 600)",
    )
    p.add_argument(
        "--engine",
        choices=("auto", "readable"),
        default="auto",
        help="the EKF variants' engine: auto (default: the compiled kernels, equal to the "
        "readable stages to 1e-10, where the options have them) or readable (the stages)",
    )
    p.add_argument(
        "--shard",
        default=None,
        metavar="I/S",
        help="run only shard I of S (1-based: 3/20) of the --runs, seeded as the whole "
        "experiment; needs --save; dbnslam merge joins the shards",
    )
    p.add_argument(
        "--run-range",
        default=None,
        metavar="A:B",
        help="run only runs A to B-1 of the --runs (e.g. a failed run rerun alone: 47:48); "
        "needs --save",
    )
    p.add_argument(
        "--save",
        default=None,
        metavar="FILE.mc",
        help="write the Monte Carlo result to FILE.mc (no report folder) for dbnslam merge",
    )
    add_option_argument(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--out", default="dbnslam-consistency", help="folder (default %(default)s)")
    p.set_defaults(func=commands["consistency"])
    p = sub.add_parser(
        "merge",
        help="merge shards of one Monte Carlo experiment (consistency --shard --save) and write "
        "its consistency report",
    )
    p.add_argument("parts", nargs="+", metavar="PART.mc", help="the shards' files")
    p.add_argument("--out", default="dbnslam-consistency", help="folder (default %(default)s)")
    p.add_argument(
        "--save", default=None, metavar="FILE.mc", help="also write the merged result to FILE.mc"
    )
    p.set_defaults(func=commands["merge"])
    p = sub.add_parser(
        "dbn", help="regenerate figures 2.4-2.13 of the dissertation (DBNs and scenes)"
    )
    p.add_argument("--steps", type=int, default=3, help="duration: number of poses (default 3)")
    p.add_argument("--landmarks", type=int, default=2, help="number of landmarks (default 2)")
    p.add_argument("--out", default="dbnslam-dbn", help="folder for the PNGs (default %(default)s)")
    p.set_defaults(func=commands["dbn"])
    p = sub.add_parser(
        "check",
        help="the same-DBN check: does your filter reproduce the smoother on noise-free data?",
    )
    p.add_argument(
        "--estimate",
        required=True,
        type=_parse_estimator,
        metavar="NAME=MODULE:FUNCTION",
        help="your filter: a function Dataset -> dbnslam.Estimate, imported from MODULE (the "
        "current folder included) and run on the noise-free world (this runs your code)",
    )
    p.add_argument(
        "--world", default="loop", help="a simulated world, run noise-free (default: %(default)s)"
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=600.0,
        metavar="S",
        help="seconds your filter may take; it runs in a worker process, ended after that "
        "(default 600)",
    )
    p.set_defaults(func=commands["check"])
    _add_validate_command(sub, commands)
    _add_export_commands(sub, commands)
    for command in sub.choices.values():
        command.add_argument(
            "--debug",
            action="store_true",
            help="print the traceback behind an error, and behind each failed run of an estimator",
        )
    return parser


def _add_export_commands(sub, commands: dict[str, Callable]) -> None:
    """``export`` (TUM, KITTI, g2o files) and ``explore`` (the offline stage explorer)."""
    p = sub.add_parser(
        "export",
        help="write an estimate, a dataset's truth or its DBN as TUM, KITTI or g2o (evo, g2o, ROS)",
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--estimate",
        type=_parse_estimate,
        metavar="NAME=PATH",
        help="an estimate file (.npz, or .csv with its landmarks file) to export",
    )
    source.add_argument(
        "--dataset",
        help="a name from 'dbnslam datasets' or a path; with --estimator its estimate, with "
        "--truth its ground truth, with --format g2o its DBN",
    )
    p.add_argument(
        "--estimator",
        choices=ESTIMATORS,
        metavar="NAME",
        help=f"with --dataset: run one of {' '.join(ESTIMATORS)} and export its estimate",
    )
    p.add_argument("--truth", action="store_true", help="with --dataset: export the ground truth")
    p.add_argument(
        "--format",
        default=None,
        help="tum (8 columns, evo's; covariances to OUT.cov.csv), kitti (3x4 [R|t]) or g2o "
        "(the dataset's DBN); default: from the suffix of --out (.tum, .kitti, .g2o), else tum; "
        "a format that disagrees with the suffix is refused",
    )
    p.add_argument("--out", required=True, help="the file to write")
    p.add_argument("--seed", type=int, default=0, help="seed of simulated datasets (default 0)")
    add_option_argument(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=commands["export"])
    p = sub.add_parser(
        "explore",
        help="write the EKF stage explorer as one offline HTML page (no kernel, no network)",
    )
    p.add_argument(
        "--world",
        default="dissertation",
        help="a simulated world, or dissertation-8 (default %(default)s: Wang's duration-three "
        "example)",
    )
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="explore steps 0..STEPS only (default: all of dissertation, 30 of loop)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the world (default 0)")
    p.add_argument("--out", default="explorer.html", help="the page (default %(default)s)")
    p.set_defaults(func=commands["explore"])
