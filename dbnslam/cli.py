"""The ``dbnslam`` command: thin argument parsing over library calls.

Known errors (:class:`~dbnslam.errors.DbnslamError`) become a one-line message on stderr and
exit code 1; everything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
import traceback
import warnings
from pathlib import Path

from . import cliargs
from .catalogue import datasets_table
from .cli_executors import dask_client, executor_from
from .cli_files import cmd_explore, cmd_export
from .cliinputs import _load_data, _options, outside_estimators
from .errors import AssociationWarning, DbnslamError, ReferenceWarning, RunWarning
from .interrupts import ACTIVE, EXIT_CODES, HungUp, Signals, Terminated, check_signals
from .outputs import check_target, write_folder
from .text import printable

# The heavy modules (numpy, pandas, gtsam, matplotlib) are imported inside the commands, so that
# a Ctrl-C during start-up is handled like one at any other moment: one line, exit code 130.


def cmd_datasets(args: argparse.Namespace) -> int:
    """Print the named datasets with their sizes (from :mod:`dbnslam.catalogue`, without loading
    them; ``--long`` adds the descriptions)."""
    print(datasets_table(long=args.long))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Run the estimators on a dataset, add the given estimate files, print the summary,
    write the report folder."""
    import matplotlib

    matplotlib.use("Agg")  # files only; never a window
    import pandas as pd

    from . import compare

    if args.runs < 0:
        raise compare.CompareError(f"--runs must be >= 0, got {args.runs}")
    if args.runs > compare.montecarlo.MAX_RUNS:
        raise compare.CompareError(
            f"--runs {args.runs} is more than {compare.montecarlo.MAX_RUNS}; split the work"
        )
    check_signals()  # the imports are done: a swallowed Ctrl-C ends here
    check_target(args.out, "report")  # before a minute of work, not after
    data, world, simulated = _load_data(args)
    if args.runs and not simulated:
        raise compare.CompareError(f"--runs needs a simulated world, not {args.dataset!r}")
    external = outside_estimators(args, "compare", rerun=False)
    progress = False if args.no_progress else None
    options = _options(args)
    started = time.perf_counter()
    if args.jobs is not None and args.jobs < 1:
        raise compare.CompareError(f"--jobs must be at least 1, got {args.jobs}")
    cmp = compare.compare(
        data, args.estimators, external=external, options=options, progress=progress,
        jobs=args.jobs,
    )  # fmt: skip
    seconds = {"compare": time.perf_counter() - started}
    mc = None
    if args.runs:
        if not args.estimators:
            raise compare.CompareError("--runs needs built-in --estimators to run on each world")
        mc = compare.monte_carlo(
            world,
            runs=args.runs,
            seed=args.seed,
            estimators=args.estimators,
            options=options,
            progress=progress,
            **({"known_association": False} if args.without_ids else {}),
        )
        seconds["Monte Carlo"] = time.perf_counter() - started - seconds["compare"]
    started = time.perf_counter()
    report_split: dict = {}
    out = compare.write_report(
        cmp, args.out, monte_carlo=mc, progress=progress, timings=report_split
    )
    seconds["report"] = time.perf_counter() - started
    seconds.update({f"report {k}": v for k, v in report_split.items()})
    with pd.option_context(
        "display.width", 200, "display.max_columns", 30, "display.float_format", "{:.4g}".format
    ):
        print(printable(f"{data!r}; reference: {cmp.reference}"))
        shown = cmp.summary.drop(columns=["verdict_reason"], errors="ignore")
        if data.known_association:  # exact by construction: in summary.csv, not on screen
            scores = [c for c in shown if c.startswith("da_") or c.startswith("landmarks_")]
            shown = shown.drop(columns=scores)
        print(printable(shown.T.to_string()))
        if "verdict_reason" in cmp.summary:
            for name, row in cmp.summary.iterrows():
                print(printable(f"{name}: {row['verdict']} ({row['verdict_reason']})"))
    if mc is not None:
        share = ", ".join(f"{k} {v:.0%}" for k, v in mc.outside().items())
        print(
            f"Monte Carlo, {mc.runs} runs: steps with average NEES outside "
            f"[{mc.band[0]:.2f}, {mc.band[1]:.2f}]: {share}"
        )
        if external:
            print(
                f"not in the Monte Carlo: {', '.join(external)} (an estimate file is of one "
                "dataset and cannot be rerun on each simulated world)"
            )
    print(_time_split(cmp, external, seconds))
    print(f"report written to {out}/report.md and {out}/report.html (opens offline)")
    return 0


def _time_split(cmp, external: dict, seconds: dict) -> str:
    """``time: ekf 1.1 s, isam2 16.3 s, ...``: each estimator run here, the rest of the
    comparison (marginals, references, metrics), the Monte Carlo, and the report folder's
    figures (drawn and saved) and its tables and pages."""
    ran = {n: e.runtime_s for n, e in cmp.estimates.items() if n not in external}
    parts = [f"{printable(n)} {t:.1f} s" for n, t in ran.items()]
    here = sum(t for n, t in ran.items() if n not in cmp.beside)  # the others overlapped them
    rest = seconds["compare"] - here - cmp.beside_wait_s  # not the wait for those beside
    parts.append(f"references and metrics {max(rest, 0):.1f} s")
    if "Monte Carlo" in seconds:
        parts.append(f"Monte Carlo {seconds['Monte Carlo']:.1f} s")
    parts.append(f"figures {seconds['report figures']:.1f} s")
    parts.append(f"tables and pages {seconds['report tables and pages']:.1f} s")
    line = "time: " + ", ".join(parts)
    if cmp.beside:  # its time overlapped the others': the wall time is less than the sum
        line += (
            f"\n{', '.join(cmp.beside)} ran in a process of its own, beside the others (--jobs); "
            f"this process then waited {cmp.beside_wait_s:.1f} s for it"
        )
    return line


def cmd_consistency(args: argparse.Namespace) -> int:
    """Monte Carlo credibility table (and phase diagram with --sweep); writes its folder."""
    import matplotlib

    matplotlib.use("Agg")

    from . import compare, datasets
    from .compare.consistency import parse_sweep

    if args.runs < 4:
        raise compare.CompareError(f"--runs must be at least 4 (credibility), got {args.runs}")
    if not args.timeout > 0:
        return _bad_input(f"--timeout must be a positive number of seconds, got {args.timeout}")
    if args.world not in datasets.WORLDS:
        raise compare.CompareError(
            f"--world {args.world!r} is not a simulated world; choose from "
            f"{sorted(datasets.WORLDS)}"
        )
    sweep = parse_sweep(args.sweep) if args.sweep else None
    share = _share(args)
    if isinstance(share, int):
        return share
    estimator_options = _options(args)
    external = outside_estimators(args, "consistency", rerun=True)
    check_signals()  # the imports are done: a swallowed Ctrl-C ends here
    if args.save is None:
        check_target(args.out, "consistency")  # before the runs, not after
    elif (why := _save_problem(args.save)) is not None:
        return _bad_input(why)
    options = {} if args.sensor is None else {"sensor": args.sensor}
    if args.measurement_sigma is not None:
        options["measurement_sigma"] = tuple(args.measurement_sigma)
    if args.odometry_sigma is not None:
        options["odometry_sigma"] = tuple(args.odometry_sigma)
    if args.unknown_association:
        options["known_association"] = False
    if args.clutter_rate is not None:
        options["clutter_rate"] = args.clutter_rate
    datasets.simulate(args.world, noise=False, **options)  # bad options named before the runs
    if args.scheduler is not None and args.executor is not None:
        return _bad_input("give --scheduler or --executor, not both")
    if args.scheduler is not None:
        executor = dask_client(args.scheduler)
        release = executor.close
    else:
        logs = Path(args.out).resolve().with_name(Path(args.out).name + "-submitit")
        executor, release = executor_from(args.executor, args.slurm, logs)
    run = (args.world, args.runs, args.seed, args.estimators, executor)
    common = {
        "options": estimator_options,
        "external": external,
        "progress": False if args.no_progress else None,
        "timeout": args.timeout,
        "engine": args.engine,
    }
    try:
        if args.save is not None:  # one result to merge later; bound=False as the lab's
            mc = compare.monte_carlo(*run, bound=False, **common, **share, **options)
        else:
            lab = compare.consistency(*run, sweep, **common, **options)
    finally:
        if release is not None:
            release()
    if args.save is not None:
        written = mc.save(args.save)
        lost = f", {len(mc.lost_runs)} lost (rerun them with --run-range)" if mc.lost_runs else ""
        print(f"{mc!r}{lost}")
        print(f"written to {written}; dbnslam merge PARTS... --out DIR joins the shards")
        return 0
    out = compare.write_consistency_report(lab, args.out)
    _print_lab(lab)
    print(f"report written to {out}/report.md")
    for value, why in lab.errors.items():  # the table is written; the failed points said
        print(printable(f"dbnslam: error: {lab.sweep}={value}: {why}"), file=sys.stderr)
    return 1 if lab.errors else 0


def _save_problem(path: str) -> str | None:
    """Why ``--save PATH`` must not be written (before any run), or ``None``."""
    from .owned import file_problem

    why = file_problem(path, "montecarlo")
    return None if why is None else f"--save {path}: {why}"


def _print_lab(lab) -> None:
    """The lab's table, then each verdict's reason on a line of its own."""
    import pandas as pd

    shown = lab.table.drop(columns=["reason"])
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(printable(shown.to_string(index=False, float_format=lambda v: f"{v:.4g}")))
    for _, row in lab.table.iterrows():
        if isinstance(row.get("reason"), str):
            point = f" ({lab.sweep}={row[lab.sweep]})" if lab.sweep else ""
            print(printable(f"{row['estimator']}{point}: {row['verdict']} ({row['reason']})"))


def _share(args: argparse.Namespace) -> dict | int:
    """``{"shard": (i, S)}``, ``{"run_range": range(a, b)}`` or ``{}`` from ``--shard I/S`` /
    ``--run-range A:B``; exit status 2 (said) when they are not usable."""
    if args.shard is None and args.run_range is None:
        if args.save is not None and args.sweep:
            return _bad_input("--save writes one Monte Carlo result: give no --sweep with it")
        return {}
    if args.save is None:
        return _bad_input("--shard and --run-range need --save FILE.mc (merge the shards later)")
    if args.sweep:
        return _bad_input("--shard and --run-range take no --sweep: shard each grid point")
    if args.shard is not None and args.run_range is not None:
        return _bad_input("give --shard or --run-range, not both")
    text, sep = (args.shard, "/") if args.shard is not None else (args.run_range, ":")
    a, _, b = text.partition(sep)
    try:
        a, b = int(a), int(b)
    except ValueError:
        flag = "--shard I/S" if sep == "/" else "--run-range A:B"
        return _bad_input(f"{flag}: two whole numbers, got {text!r}")
    if sep == "/":
        if not (1 <= a <= b):
            return _bad_input(f"--shard {text}: need 1 <= I <= S (shards are numbered from 1)")
        return {"shard": (a - 1, b)}
    if not (0 <= a < b <= args.runs):
        return _bad_input(f"--run-range {text}: need 0 <= A < B <= --runs ({args.runs})")
    return {"run_range": range(a, b)}


def cmd_merge(args: argparse.Namespace) -> int:
    """Merge shards of one Monte Carlo experiment and write its consistency report."""
    import matplotlib

    matplotlib.use("Agg")
    from . import compare
    from .compare.consistency import ConsistencyResult

    check_signals()
    check_target(args.out, "consistency")  # before reading the parts
    if args.save is not None and (why := _save_problem(args.save)) is not None:
        return _bad_input(why)
    mc = compare.MonteCarloResult.merge(args.parts)
    total = mc.runs_total or mc.runs
    if mc.runs != total:
        held = set(mc.held_runs.tolist())
        missing = [r for r in range(total) if r not in held]
        raise compare.CompareError(
            f"merge: the parts hold {mc.runs} of the experiment's {total} runs (missing "
            f"{_ranges(missing)}); give every shard"
        )
    if mc.lost_runs:
        print(
            printable(
                f"dbnslam: warning: runs {_ranges(sorted(mc.lost_runs))} gave nothing (see "
                "failed_runs.csv); rerun them with consistency --run-range A:B --save and merge "
                "again"
            ),
            file=sys.stderr,
        )
    names = ", ".join(Path(part).name for part in args.parts[:5])
    more = f" and {len(args.parts) - 5} more" if len(args.parts) > 5 else ""
    lab = ConsistencyResult.of_monte_carlo(
        mc, f"merged from {len(args.parts)} shards: {names}{more}"
    )
    out = compare.write_consistency_report(lab, args.out)
    if args.save is not None:
        mc.save(args.save)
    _print_lab(lab)
    print(f"{len(args.parts)} parts, {mc.runs} runs merged; report written to {out}/report.md")
    return 0


def _ranges(runs: list[int]) -> str:
    """``"3, 7-9"``: run numbers as ranges."""
    parts, start = [], None
    for i, r in enumerate(runs):
        if start is None:
            start = r
        if i + 1 == len(runs) or runs[i + 1] != r + 1:
            parts.append(str(start) if start == r else f"{start}-{r}")
            start = None
    return ", ".join(parts)


def cmd_estimate(args: argparse.Namespace) -> int:
    """Run one built-in estimator and write its estimate (.npz or .csv)."""
    from .compare.builtins import run_builtins
    from .estimates import landmarks_path, save_estimate
    from .owned import file_problem

    check_signals()
    suffix = Path(args.out).suffix.lower()
    if suffix not in (".npz", ".csv"):
        raise DbnslamError(f"{args.out}: --out must end in .npz or .csv")
    targets = [(Path(args.out), "estimate")]
    if suffix == ".csv":
        targets.append((landmarks_path(args.out), "landmarks"))
    source = Path(args.dataset)
    for target, kind in targets:  # before the run: never the input, never a user's file
        if source.exists() and target.exists() and target.samefile(source):
            raise DbnslamError(f"{target}: is the input dataset; refusing to write over it")
        if (why := file_problem(target, kind)) is not None:
            raise DbnslamError(f"{target}: {why}; refusing to write it (choose another --out)")
    options = _options(args)
    data, _, _ = _load_data(args)
    progress = False if args.no_progress else None
    runs = run_builtins([args.estimator], data, options, progress, where="estimate")
    estimate = runs.estimates[args.estimator]
    for path in save_estimate(estimate, args.out):
        print(path)
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    """The same-DBN check of a filter; exit status 1 when its model differs."""
    from . import compare, datasets

    if args.world not in datasets.WORLDS:
        raise compare.CompareError(
            f"--world {args.world!r} is not a simulated world; choose from "
            f"{sorted(datasets.WORLDS)}"
        )
    if not args.timeout > 0:
        return _bad_input(f"--timeout must be a positive number of seconds, got {args.timeout}")
    args.estimate = [args.estimate]
    ((name, factory),) = outside_estimators(args, "check", rerun=True).items()
    check_signals()
    result = compare.model_check(factory, args.world, name=name, timeout=args.timeout)
    print(result.table.to_string(float_format=lambda v: f"{v:.6g}"))
    print(printable(f"{name} on the noise-free {args.world}: {result.verdict} ({result.reason})"))
    return 0 if result.verdict == "same model" else 1


def cmd_validate(args: argparse.Namespace) -> int:
    """Validate a filter; exit 0 when it passes, 1 on a finding, 2 on bad input."""
    import matplotlib

    matplotlib.use("Agg")
    import pandas as pd

    from . import compare, datasets
    from .compare.validation import ValidationInputError, validate

    if args.world is not None and args.world not in datasets.WORLDS:
        return _bad_input(f"--world {args.world!r} is not a simulated world; choose from "
                          f"{sorted(datasets.WORLDS)}")  # fmt: skip
    if args.runs < 0 or 0 < args.runs < 4:
        return _bad_input(f"--runs must be 0 or at least 4, got {args.runs}")
    if not args.timeout > 0:
        return _bad_input(f"--timeout must be a positive number of seconds, got {args.timeout}")
    try:
        args.estimate = [args.estimate]
        ((name, spec),) = outside_estimators(args, "validate", rerun=False).items()
        data = None
        if args.dataset is not None:
            data = datasets.load(args.dataset)
        check_signals()
        check_target(args.out, "validation")
        result = validate(
            spec,
            data,
            world=args.world,
            runs=args.runs,
            seed=args.seed,
            name=name,
            calibrated=args.fix_noise,
            timeout=args.timeout,
            progress=False if args.no_progress else None,
        )
    except (ValidationInputError, compare.CompareError, datasets.DatasetError) as exc:
        return _bad_input(str(exc))
    out = result.write(args.out)
    print(printable(f"{name}: {result.verdict}"))
    with pd.option_context("display.width", 200, "display.max_colwidth", 200):
        for _, f in result.findings.iterrows():
            print(printable(f"  {f['stage']}: {f['finding']} [{f['test']}]"))
    if result.recalibrated is not None:
        before = result.comparison.summary
        after = result.recalibrated.summary
        for est in after.index:
            if est in before.index:
                print(printable(
                    f"  with the calibrated noise, {est}: {before.loc[est, 'verdict']} -> "
                    f"{after.loc[est, 'verdict']}"
                ))  # fmt: skip
    print(f"report written to {out}/report.md")
    return 0 if result.verdict == "passes" else 1


def _bad_input(message: str) -> int:
    """Bad input to ``validate``: one line, exit status 2, nothing written."""
    print(printable(f"dbnslam: error: {message}"), file=sys.stderr)
    return 2


def cmd_dbn(args: argparse.Namespace) -> int:
    """Regenerate the figures of the duration-n example (Wang 2004, figs. 2.4-2.13): the DBN
    stage graphs and the spatial scenes drawn from the EKF's states."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import datasets, scenes
    from .plotting import save_png
    from .progress import progress_bar

    check_signals()  # the imports are done: a swallowed Ctrl-C ends here
    check_target(args.out, "dbn-figures")
    data = datasets.simulate("dissertation", duration=args.steps, landmarks=args.landmarks)
    try:
        figures = scenes.section_figures(data)
    except DbnslamError as exc:
        raise DbnslamError(
            f"dbn --steps {args.steps} --landmarks {args.landmarks}: {exc}; nothing written"
        ) from None
    captions = scenes.SECTION_CAPTIONS

    def fill(tmp: Path) -> None:
        title = f"# Section 2.2's figures, duration {args.steps}, {args.landmarks} landmark(s)"
        lines = [title, ""]
        with progress_bar(len(figures), "figures of section 2.2", None, "figure") as bar:
            for number, fig in figures.items():
                name = f"figure_{number.replace('.', '_')}.png"
                save_png(fig, tmp / name)
                plt.close(fig)
                lines += [
                    f"![Figure {number}]({name})",
                    "",
                    captions[number].format(n=args.steps) + f" (figure {number}).",
                    "",
                ]
                bar.update()
        (tmp / "README.md").write_text("\n".join(lines), encoding="utf-8")

    out = write_folder(args.out, fill, "dbn-figures")
    for number in figures:
        print(out / f"figure_{number.replace('.', '_')}.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The command's parser, each command bound to the function here that runs it."""
    commands = {
        "datasets": cmd_datasets,
        "compare": cmd_compare,
        "estimate": cmd_estimate,
        "consistency": cmd_consistency,
        "merge": cmd_merge,
        "dbn": cmd_dbn,
        "check": cmd_check,
        "validate": cmd_validate,
        "export": cmd_export,
        "explore": cmd_explore,
    }
    return cliargs.build_parser(commands)


def main(argv: list[str] | None = None) -> int:
    args = None
    with Signals() as signals:
        ACTIVE.append(signals)
        try:
            parser = build_parser()
            args = parser.parse_args(argv)
            if not getattr(args, "func", None):
                parser.print_usage(sys.stderr)
                print(f"{parser.prog}: error: a command is required", file=sys.stderr)
                return 2
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ReferenceWarning)
                warnings.simplefilter("always", AssociationWarning)
                warnings.simplefilter("always", RunWarning)
                code = args.func(args)
            for w in caught:  # the toolkit's warnings as one line each, others as Python's
                if issubclass(w.category, ReferenceWarning | AssociationWarning | RunWarning):
                    print(printable(f"dbnslam: warning: {w.message}"), file=sys.stderr)
                    if getattr(args, "debug", False) and getattr(w.message, "traceback", ""):
                        print(w.message.traceback, file=sys.stderr, end="")
                else:
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)
            signals.check()  # a signal swallowed on its way still ends the command
            return code
        except DbnslamError as exc:
            if getattr(args, "debug", False):
                traceback.print_exc()
            print(printable(f"dbnslam: error: {exc}"), file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            return _ended_by(signal.SIGINT)
        except HungUp:
            return _ended_by(signal.SIGHUP)
        except Terminated:
            return _ended_by(signal.SIGTERM)
        except ImportError:
            if signals.received is None:
                raise
            return _ended_by(signals.received)
        finally:
            ACTIVE.remove(signals)


_ENDED = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated", signal.SIGHUP: "hung up"}


def _ended_by(signum: int) -> int:
    """One line on stderr for a signal that ended the command, and its exit code."""
    try:
        print(f"dbnslam: {_ENDED[signum]}", file=sys.stderr)
    except OSError:  # the terminal that was closed (SIGHUP) may take no more output
        pass
    return EXIT_CODES[signum]


def run() -> None:
    """The console script: :func:`main`, then exit with its code.  After Ctrl-C, SIGTERM or
    SIGHUP the process leaves at once (``os._exit``): an interpreter interrupted inside an
    import can otherwise re-raise the signal while it shuts down and die by it instead of exit
    code 130 / 143 / 129."""
    try:
        code = main()
    except BrokenPipeError:  # `dbnslam datasets | head`: the reader left; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = 1
    if code in EXIT_CODES.values():
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except OSError:
                pass
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
