"""The ``dbnslam`` command: thin argument parsing over library calls.

Known errors (:class:`~dbnslam.errors.DbnslamError`) become a one-line message on stderr and
exit code 1; everything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys

import pandas as pd

from . import __version__, datasets
from .errors import DbnslamError


def _datasets_table() -> pd.DataFrame:
    rows = []
    for name in datasets.available():
        row = datasets.load(name).summary()
        row["dataset"] = name
        row["description"] = datasets.describe(name)
        rows.append(row)
    return pd.DataFrame(rows).set_index("dataset")


def cmd_datasets(args: argparse.Namespace) -> int:
    """Print the named datasets with their sizes."""
    with pd.option_context(
        "display.width", 200, "display.max_colwidth", 70, "display.max_columns", 20
    ):
        print(_datasets_table().to_string())
    return 0


class _Parser(argparse.ArgumentParser):
    """Argument errors as one line and exit code 1, like every other error of the command."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(1)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="dbnslam",
        description="EKF-SLAM (Wang 2004, sec. 2.2) beside a GTSAM smoother of the same DBN.",
    )
    parser.add_argument("--version", action="version", version=f"dbnslam {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("datasets", help="list the named datasets with their sizes")
    p.set_defaults(func=cmd_datasets)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return args.func(args)
    except DbnslamError as exc:
        print(f"dbnslam: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("dbnslam: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
