"""The report folder: CSV tables, PNG figures, ``report.md`` and the interactive, offline
``report.html`` (:mod:`.report_html`), written atomically.

Everything goes into a fresh temporary folder beside the target; only when all of it is written
does it replace the target, and only if the target is a report the toolkit wrote itself
(:mod:`dbnslam.outputs`): an interrupted run never leaves a half-written report, and a user's
own file or folder is never replaced.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from ..outputs import write_folder
from ..plotting import save_png
from ..progress import progress_bar
from ..text import fenced, figure_label, printable
from ..text import markdown_text as md
from .core import Comparison
from .figures import FIGURES, plot_nees_on_axes
from .report_html import PLOTLY, html_report, plotly_js
from .verdict import LEVEL, SINGLE_RUN_RATE

__all__ = ["write_consistency_report", "write_report"]

_GUIDE = {
    "trajectories": "Trajectories and landmarks with 95 % ellipses: every estimate is drawn over "
    "the reference smoothers (wide, translucent). Where an estimate's ellipses are smaller than "
    "the smoother's, it claims more certainty than the same DBN supports.",
    "nees": "Pose NEES per step of one run against the 95 % chi-square band of 3 degrees of "
    "freedom: far above the band, an estimator is over-confident.",
    "covariances": "Final joint covariance over (pose, landmarks) and its correlations: the "
    "reference smoother's joint marginal, then each estimate's, same landmark order.",
    "information": "Each estimate's normalized information matrix over (pose, landmarks) "
    "(entries above 1e-3); last: the smoother's information over every pose and landmark, "
    "exactly sparse.",
    "fill_in": "Non-zeros of the square-root information R after GTSAM's symbolic elimination, "
    "for the filter's order (past poses first, landmarks last), COLAMD and METIS: the filter's "
    "order ends in one clique with every landmark.",
    "bayes_tree": "GTSAM's Bayes tree of the same graph for the filter's order and COLAMD (node "
    "area and colour: clique size): the filter's order is a chain that ends in one dense clique, "
    "the EKF's full covariance.",
    "association": "Association errors per step (wrong landmark, clutter that started a "
    "landmark, a re-sighting declared new) under the pose NEES: a wrong association is where a "
    "filter's error leaves its covariance behind.",
    "monte_carlo": "Average pose NEES over the Monte Carlo runs with the band for that many runs.",
}


def _verdict_lines(cmp: Comparison) -> list[str]:
    """One line per estimate: its verdict and the tests behind it."""
    if "verdict" not in cmp.summary:
        return []
    lines = [
        "## Verdicts",
        "",
        f"Each test at level {LEVEL:.0%} under a consistent estimator: with all four (joint "
        f"NEES, worst direction, NIS, whiteness) a consistent estimate is called inconsistent "
        f"in at most {SINGLE_RUN_RATE:.0%} of runs (`dbnslam.compare.verdict`).",
        "",
    ]
    for name, row in cmp.summary.iterrows():
        lines.append(f"- **{md(name)}: {row['verdict']}**: {md(row['verdict_reason'])}")
    return [*lines, ""]


def _association_lines(cmp: Comparison) -> list[str]:
    """One line per estimate whose association was scored."""
    if "da_error_rate" not in cmp.summary:
        return []
    _, basis = cmp.data.association_labels()
    lines = ["## Data association", "", f"Scored against the dataset's labels ({basis}).", ""]
    for name, row in cmp.summary.iterrows():
        if row.isna()["da_error_rate"]:
            continue
        lines.append(
            f"- {md(name)}: {row['da_correct']:.0f} correct, {row['da_wrong']:.0f} to the wrong "
            f"landmark, {row['da_spurious_new']:.0f} spurious new landmarks, "
            f"{row['da_missed']:.0f} missed re-sightings, {row['da_rejected']:.0f} rejected "
            f"(error rate {row['da_error_rate']:.2%}); {row['landmarks_split']:.0f} landmarks "
            f"split, {row['landmarks_merged']:.0f} merged"
        )
    return [*lines, ""]


def _markdown(cmp: Comparison, names: list[str], mc) -> str:
    lines = [
        f"# dbnslam report: {md(cmp.data.name)}",
        "",
        f"{cmp.data.summary()['poses']} poses, {cmp.data.num_measurements} measurements, "
        f"sensor {cmp.data.sensor}. Reference for errors: **{cmp.reference}**.",
        "",
        *[
            f"**Warning**: {md(name)}: {md(why)}; the columns measured against it are not to be "
            "trusted."
            for name, why in cmp.reference_problems.items()
        ],
        *([""] if cmp.reference_problems else []),
        *[f"**Note**: {md(name)}: {md(why)}." for name, why in cmp.notes.items()],
        *([""] if cmp.notes else []),
        *_verdict_lines(cmp),
        *_association_lines(cmp),
        "## Summary",
        "",
        "One column per estimator; the same numbers as `summary.csv` (the verdicts' reasons "
        "are above).",
        "",
        *fenced(
            cmp.summary.drop(columns=["verdict_reason"], errors="ignore").T.to_string(
                float_format=lambda v: f"{v:.4g}"
            )
        ),
        "",
    ]
    if mc is not None:
        out = mc.outside()
        lines += [
            "## Monte Carlo",
            "",
            f"{md(mc.runs_phrase())} of `{mc.world}`, band "
            f"[{mc.band[0]:.2f}, {mc.band[1]:.2f}] ({mc.confidence:.0%}). Share of steps "
            "outside: " + ", ".join(f"{md(k)} {v:.0%}" for k, v in out.items()) + ".",
            "",
        ]
        if left := [n for n in cmp.estimates if n not in mc.nees]:
            lines += [
                f"Not in the Monte Carlo: {', '.join(map(md, left))} - an estimate of this one "
                "dataset cannot be rerun on each simulated world; pass a factory (a function "
                "Dataset -> Estimate) to `monte_carlo(external=...)` to replay it per run.",
                "",
            ]
    lines += ["## How to read the figures", ""]
    for name in names:
        lines += [f"### {name}", "", f"![{name}]({name}.png)", "", _GUIDE.get(name, ""), ""]
    lines += ["Tables: `summary.csv`, `per_step.csv`, `landmarks.csv`.", ""]
    return printable("\n".join(lines))


def write_report(
    cmp: Comparison,
    out: str | os.PathLike,
    monte_carlo=None,
    progress: bool | None = None,
    timings: dict | None = None,
) -> Path:
    """Write the report of ``cmp`` (and a Monte Carlo result) to the folder ``out``;
    ``progress``: a bar over the tables and figures as each is written (default: only on a
    terminal); ``timings``: a dict that receives the seconds spent on ``"figures"`` (drawn and
    saved) and on ``"tables and pages"`` (the CSVs, report.md and report.html).

    Raises :class:`~dbnslam.outputs.OutputError` (before writing anything) when ``out`` exists
    and is not a report folder the toolkit wrote, or cannot be written."""
    names = [*FIGURES, *(["monte_carlo"] if monte_carlo is not None else [])]

    spent = {"figures": 0.0}

    def fill(tmp: Path) -> None:
        written = []
        with progress_bar(
            1 + len(names), printable(f"report {cmp.data.name}"), progress, "file"
        ) as bar:
            cmp.summary.to_csv(tmp / "summary.csv")
            cmp.per_step.to_csv(tmp / "per_step.csv", index=False)
            cmp.landmarks.to_csv(tmp / "landmarks.csv", index=False)
            bar.update()
            for name in names:  # one figure at a time: drawn, saved, closed
                bar.set_postfix_str(name)
                started = time.perf_counter()
                if name == "monte_carlo":
                    figs = {name: _monte_carlo_figure(monte_carlo)}
                    monte_carlo.average.to_csv(tmp / "monte_carlo.csv", index=False)
                else:
                    figs = cmp.figures([name])
                try:
                    for shown, fig in figs.items():
                        save_png(fig, tmp / f"{shown}.png")
                        written.append(shown)
                finally:
                    for fig in figs.values():
                        plt.close(fig)
                spent["figures"] += time.perf_counter() - started
                bar.update()
        (tmp / "report.md").write_text(_markdown(cmp, written, monte_carlo), encoding="utf-8")
        (tmp / "report.html").write_text(html_report(cmp, cmp.notes), encoding="utf-8")
        (tmp / PLOTLY).write_text(plotly_js(), encoding="utf-8")  # the page's one copy

    started = time.perf_counter()
    folder = write_folder(out, fill, "report")
    if timings is not None:
        timings["figures"] = spent["figures"]
        timings["tables and pages"] = time.perf_counter() - started - spent["figures"]
    return folder


def _verdicts(cmp: Comparison) -> dict[str, str]:
    """``{estimator: "verdict (the tests behind it)"}`` for the page."""
    table = cmp.summary
    if "verdict" not in table:
        return {}
    return {
        str(name): f"{row['verdict']} ({row['verdict_reason']})"
        for name, row in table.iterrows()
        if isinstance(row["verdict"], str)
    }


def _monte_carlo_figure(monte_carlo):
    """The average pose NEES per step over the Monte Carlo runs, with the band for them."""
    fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
    frame = monte_carlo.average
    avg = {n: g["nees"].to_numpy() for n, g in frame.groupby("estimator", sort=False)}
    steps = range(len(next(iter(avg.values()))))
    plot_nees_on_axes(ax, steps, avg, runs=monte_carlo.runs, confidence=monte_carlo.confidence)
    ax.set_title(
        f"{figure_label(monte_carlo.world)}: average pose NEES over "
        f"{figure_label(monte_carlo.runs_phrase(), 80)}"
    )
    return fig


_LAB_GUIDE = {
    "nees": "Average pose NEES per step over the runs, with the band for that many runs (at "
    "the first grid point of a sweep): above the band, an estimator claims more certainty than "
    "its errors show.",
    "phase_diagram": "Share of steps whose average NEES is outside the band, against the swept "
    "noise, one line per estimator; bars: Monte Carlo standard error (bootstrap over runs).",
}


def write_consistency_report(lab, out: str | os.PathLike) -> Path:
    """Write a :class:`~dbnslam.compare.consistency.ConsistencyResult` to the folder ``out``:
    ``consistency.csv``, ``nees.png``, ``phase_diagram.png`` (with a sweep), ``report.md``;
    atomically, and only over a folder the toolkit wrote (like :func:`write_report`)."""

    def fill(tmp: Path) -> None:
        lab.table.to_csv(tmp / "consistency.csv", index=False)
        failed = [
            mc.failed_runs().drop(columns="traceback").assign(**{lab.sweep or "point": value})
            for value, mc in lab.results.items()
        ]
        pd.concat(failed, ignore_index=True).to_csv(tmp / "failed_runs.csv", index=False)
        figs = lab.figures()
        try:
            for name, fig in figs.items():
                save_png(fig, tmp / f"{name}.png")
        finally:
            for fig in figs.values():
                plt.close(fig)
        first = next(iter(lab.results.values()))
        lines = [
            f"# dbnslam consistency: {lab.world}",
            "",
            f"{first.runs} Monte Carlo runs per grid point (seed {first.seed}"
            f"{'; ' + lab.origin if lab.origin else ''}); band of the "
            f"average NEES [{first.band[0]:.2f}, {first.band[1]:.2f}] "
            f"({first.confidence:.0%}). Columns: `anees` the average pose NEES over steps and "
            "runs; `frac_outside` the share of steps whose average NEES leaves the band; `nci` "
            "and `inclination` Li & Zhao's non-credibility index and inclination indicator "
            "(dB; above 0: over-confident); `pos_rmse` (m), `heading_rmse` (rad), `runtime_s` "
            "per run; `failed_runs` the runs whose batch optimum failed its check (counted, not "
            "left out of the averages) or in which the estimator raised (counted, and left out "
            "of its averages: `failed_runs.csv` has the seed of each, to rerun it)"
            + (
                "; `error` why a grid point failed as a whole (the others are complete)."
                if lab.errors
                else "."
            ),
            "",
            *fenced(
                lab.table.drop(columns=["reason"], errors="ignore").to_string(
                    index=False, float_format=lambda v: f"{v:.4g}"
                )
            ),
            "",
            "Each verdict with the tests behind it (every step's ANEES against the band of the "
            "runs, Bonferroni over the steps, and the final map blocks' NEES: at most "
            "2 % false alarms):",
            "",
            *[
                f"- {md(r['estimator'])}"
                + (f" ({lab.sweep}={md(r[lab.sweep])})" if lab.sweep else "")
                + f": {r['verdict']} ({md(r['reason'])})"
                for _, r in lab.table.iterrows()
                if isinstance(r.get("reason"), str)
            ],
            "",
        ]
        lines += [
            "## The map",
            "",
            "Average landmark NEES (2 dof each) and NEES of the final map block (last pose and "
            "every landmark, `map_dof` degrees of freedom), with their bands; also "
            "`map.csv`.",
            "",
            *fenced(lab.map_table.to_string(index=False, float_format=lambda v: f"{v:.4g}")),
            "",
        ]
        lab.map_table.to_csv(tmp / "map.csv", index=False)
        runs = lab.run_table
        lines += [
            "## The runs",
            "",
            f"The average NEES of each run, over its steps: quantiles over the {first.runs} "
            "runs and the seeds of the three worst (rerun one with `datasets.simulate(world, "
            "seed=...)`). A heavy upper tail means a few runs carry the average; also "
            "`runs.csv`.",
            "",
            *fenced(runs.to_string(index=False, float_format=lambda v: f"{v:.4g}")),
            "",
        ]
        runs.to_csv(tmp / "runs.csv", index=False)
        for name in figs:
            lines += [f"## {name}", "", f"![{name}]({name}.png)", "", _LAB_GUIDE[name], ""]
        (tmp / "report.md").write_text("\n".join(lines), encoding="utf-8")

    return write_folder(out, fill, "consistency")
