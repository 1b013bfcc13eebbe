"""What scoring data association adds to ``compare``, and how long JCBB's worst step takes.

1. Victoria Park with its ids hidden (``without_association``: the file's ids become the
   reference association): ``compare`` with the EKF (JCBB), iSAM2 and batch, timed end to end
   in one run; then, on the same comparison, the scoring alone - the correspondence of every
   estimate and the outcome of every measurement (``estimates.correspondence`` and
   ``compare.association``).  Printed: the ratio scoring / compare (the target is under 10 %).
2. JCBB on the twins world (seeds 0-9): the worst step's association time and the most joint
   compatibility tests one step made, against the default cap ``EKFOptions.jcbb_max_nodes``.

``python benchmarks/association_scoring.py``.
"""

from __future__ import annotations

import time

from threadpoolctl import threadpool_limits

from dbnslam import compare, datasets, ekf
from dbnslam.compare.association import association_outcomes, association_summary
from dbnslam.ekf import association as assoc
from dbnslam.estimates import correspondence


def scoring_share() -> None:
    data = datasets.load("victoria-park").without_association()
    started = time.perf_counter()
    cmp = compare.compare(data, estimators=("ekf", "isam2", "batch"), progress=False)
    total = time.perf_counter() - started
    started = time.perf_counter()
    for est in cmp.estimates.values():
        match = correspondence(est, data, cmp.association)
        association_summary(association_outcomes(est, data, match), match)
    scoring = time.perf_counter() - started
    print(
        f"victoria-park without ids: compare {total:.2f} s, scoring {scoring:.3f} s of it "
        f"({len(cmp.estimates)} estimates, {data.num_measurements} measurements): "
        f"ratio {scoring / total:.4f} (target < 0.10)"
    )


def jcbb_worst_step() -> None:
    joint, search = assoc._joint_d2, assoc._jcbb
    tests, steps = [0], []  # joint tests of the current step; (seconds, tests) of each step

    def counted(*args, **kwargs):
        tests[0] += 1
        return joint(*args, **kwargs)

    def timed(*args, **kwargs):
        tests[0] = 0
        t = time.perf_counter()
        out = search(*args, **kwargs)
        steps.append((time.perf_counter() - t, tests[0]))
        return out

    assoc._joint_d2, assoc._jcbb = counted, timed
    try:
        for seed in range(10):
            ekf.run(datasets.simulate("twins", seed=seed), ekf.VARIANTS["ekf-jcbb"], progress=False)
    finally:
        assoc._joint_d2, assoc._jcbb = joint, search
    worst_s, worst_tests = max(s for s, _ in steps), max(n for _, n in steps)
    cap = ekf.EKFOptions().jcbb_max_nodes
    print(
        f"twins, JCBB, 10 seeds: worst step {1e3 * worst_s:.0f} ms, at most {worst_tests} joint "
        f"tests in one step (cap {cap}: {worst_tests / cap:.3f} of it)"
    )


if __name__ == "__main__":
    with threadpool_limits(1):  # mid-size LAPACK under load: one thread is the stable floor
        scoring_share()
        jcbb_worst_step()
