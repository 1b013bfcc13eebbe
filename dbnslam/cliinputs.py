"""What the commands read from their arguments: the dataset (``--dataset``, ``--seed``,
``--without-ids``) and the estimators' options objects (``--option``).  Shared by
:mod:`dbnslam.cli` and :mod:`dbnslam.cli_files`; the heavy modules are imported inside."""

from __future__ import annotations

import argparse

from .errors import DbnslamError

__all__ = ["_load_data", "_options"]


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
