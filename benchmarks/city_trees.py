"""city-trees-10k (iSAM's cityTrees10000, 10000 poses, 100 landmarks): where the time of
``dbnslam compare --dataset city-trees-10k`` goes, and whether the per-step cost of the EKF and
of iSAM2 stays flat over the 10000 steps or grows.

Prints, in one run: the end-to-end split (load, EKF, iSAM2, batch, tables, figures and files);
then the mean per-step cost of each estimator in each tenth of the run, and the ratio of the
last tenth to the first (flat: about 1).  The EKF's state stops growing once the 100 landmarks
are seen, so its O(n^2) update settles; iSAM2's cost per step follows the size of the cliques
it re-eliminates, which grows with the loops the robot closes; "marginal" is the time iSAM2
takes after each update to give the filtering marginal of the current pose (what ``compare``
reports for a filter), measured apart.

``--steps N`` runs a prefix.
"""

from __future__ import annotations

import argparse

import matplotlib
import numpy as np

matplotlib.use("Agg")

from graph_victoria_park import end_to_end  # noqa: E402 (benchmarks/ is on sys.path)

from dbnslam import datasets, ekf, graph  # noqa: E402


def per_step(data) -> None:
    filt = ekf.run(data, progress=False)
    smooth = graph.smooth(data, "isam2", pose_marginals=False, progress=False)
    costs = {
        "ekf": filt.stage_seconds.sum(axis=1),
        "isam2": smooth.step_seconds,
        "marginal": smooth.filter_seconds,  # iSAM2's filtering pose marginal after each step
    }
    tenths = np.array_split(np.arange(data.num_poses), 10)
    seen = np.array(
        [len(np.unique(data.measurement_landmark[data.measurement_step <= k[-1]])) for k in tenths]
    )
    print("per-step cost (ms), mean over each tenth of the run")
    print(f"  {'steps':>13} {'landmarks':>9} " + " ".join(f"{n:>9}" for n in costs))
    for chunk, n in zip(tenths, seen, strict=True):
        row = " ".join(f"{1e3 * c[chunk].mean():9.3f}" for c in costs.values())
        print(f"  {chunk[0]:>6}-{chunk[-1]:<6} {n:>9} {row}")
    for name, c in costs.items():
        first, last = c[tenths[0]].mean(), c[tenths[-1]].mean()
        print(f"  {name}: last tenth / first tenth = {last / first:.2f}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=None, help="run only a prefix")
    args = parser.parse_args(argv)
    data = datasets.load("city-trees-10k")
    if args.steps is not None:
        data = data.prefix(args.steps)
    print(
        f"city-trees-10k: {data.num_steps} steps, {data.num_measurements} sightings, "
        f"{data.num_landmarks} landmarks"
    )
    end_to_end("city-trees-10k", args.steps, goal="")
    per_step(data)


if __name__ == "__main__":
    main()
