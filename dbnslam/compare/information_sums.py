"""The Monte Carlo bound's information reduced on the fly: memory that does not grow with runs.

Each run's Fisher information over ``(x_k, map)`` at the truth is ``(K + 1, d, d)`` (3.5 MB on
the esde preset).  The bound needs only their average, and its bootstrap only the average over
resampled runs, so the runs are summed as they come, in *blocks* of consecutive run numbers:
run ``r`` of an experiment of ``N`` runs is in block ``r // B`` with ``B = ceil(N /``
:data:`MAX_BLOCKS` ``)``, so at most :data:`MAX_BLOCKS` sums are held whatever ``N``.  Up to
:data:`MAX_BLOCKS` runs a block is one run: the bootstrap is over runs exactly as before.

Sums of floating-point numbers depend on their order, and shards of one experiment must merge
to the numbers of one call bit for bit.  So a block is summed only when all its runs are in
hand and every estimator ran in each (they are then added in run order, wherever they ran); the
runs of a block that is not whole (a shard's edge, a failed run, a run still to come) are kept
one by one (*loose*) until the block is, here or when shards merge.  The state is therefore a
function of the set of runs only: the same for one call, for shards merged in any order, and
for a failed run rerun alone and merged in.  Loose runs are what memory grows with: the runs of
blocks some estimator failed in.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import numpy as np

__all__ = ["MAX_BLOCKS", "InformationSums"]

#: The most block sums one experiment's information is reduced to.
MAX_BLOCKS = 64


class InformationSums:
    """The runs' information of one experiment of ``runs_total`` runs (module docstring):
    ``blocks`` ``{block: sum over its runs}`` and ``loose`` ``{run: information}``, and
    ``failed`` the runs some estimator failed in (their information is kept loose, so an
    estimator's bound can leave out the runs it failed)."""

    def __init__(
        self, runs_total: int, shape: tuple[int, ...] | None = None, block_runs: int | None = None
    ):
        self.runs_total = int(runs_total)
        self.block_runs = block_runs or max(1, math.ceil(self.runs_total / MAX_BLOCKS))
        self.shape = shape
        self.blocks: dict[int, np.ndarray] = {}
        self.loose: dict[int, np.ndarray] = {}
        self.failed: set[int] = set()

    def __repr__(self) -> str:
        return (
            f"InformationSums(runs_total={self.runs_total}, block_runs={self.block_runs}, "
            f"blocks={len(self.blocks)}, loose={len(self.loose)})"
        )

    def block_of(self, run: int) -> range:
        """The run numbers of the block run ``run`` is in."""
        b = run // self.block_runs
        return range(b * self.block_runs, min((b + 1) * self.block_runs, self.runs_total))

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (*self.blocks.values(), *self.loose.values()))

    def add(self, run: int, information: np.ndarray, failed: bool = False) -> None:
        """Take run ``run``'s information ``(K + 1, d, d)``; ``failed`` when an estimator failed
        in it.  Its block is summed once it is whole."""
        if self.shape is None:
            self.shape = information.shape
        elif information.shape != self.shape:
            raise ValueError(f"run {run}: information {information.shape}, not {self.shape}")
        self.loose[int(run)] = information
        if failed:
            self.failed.add(int(run))
        self._fold(run // self.block_runs)

    def _fold(self, b: int) -> None:
        runs = self.block_of(b * self.block_runs)
        if b in self.blocks or any(r not in self.loose or r in self.failed for r in runs):
            return
        total = self.loose.pop(runs[0]).copy()
        for r in runs[1:]:  # in run order, wherever the runs were computed
            total += self.loose.pop(r)
        self.blocks[b] = total

    def runs_held(self) -> set[int]:
        held = set(self.loose)
        for b in self.blocks:
            held.update(self.block_of(b * self.block_runs))
        return held

    def units(self, leave_out: Iterable[int] = ()) -> Iterator[tuple[np.ndarray, range]]:
        """``(sum, its run numbers)`` of each block and each loose run not in ``leave_out``, in
        run order: what the bound averages and its bootstrap resamples."""
        skip = set(leave_out)
        starts = {b * self.block_runs: ("block", b) for b in self.blocks}
        starts.update({r: ("run", r) for r in self.loose if r not in skip})
        for first in sorted(starts):
            kind, key = starts[first]
            if kind == "block":
                yield self.blocks[key], self.block_of(first)
            else:
                yield self.loose[key], range(key, key + 1)

    @classmethod
    def merged(cls, parts: list[InformationSums]) -> InformationSums:
        """One experiment's sums from its shards' (disjoint runs; :meth:`add`'s rules)."""
        out = cls(parts[0].runs_total, parts[0].shape, parts[0].block_runs)
        for part in parts:
            out.blocks.update(part.blocks)
            out.failed.update(part.failed)
        for part in parts:
            for r, info in part.loose.items():
                out.loose[r] = info
        for b in sorted({r // out.block_runs for r in out.loose}):
            out._fold(b)
        return out

    @classmethod
    def of_runs(
        cls, information: np.ndarray, run_ids: np.ndarray, failed: Iterable[int] = ()
    ) -> InformationSums:
        """The sums of per-run information ``(runs, K + 1, d, d)`` (NaN for a run that gave
        none) of runs ``run_ids``, one run a block: the bootstrap resamples the runs themselves
        (per-run information is at hand: ``monte_carlo(keep_runs=True)``, or made by hand)."""
        total = int(max(run_ids) + 1) if len(run_ids) else 0
        out = cls(max(total, len(run_ids)), information.shape[1:], block_runs=1)
        bad = set(int(r) for r in failed)
        for r, info in zip(run_ids, information, strict=True):
            if not np.all(np.isnan(info)):  # a run that gave none is NaN throughout
                out.add(int(r), info, int(r) in bad)
        return out

    # ------------------------------------------------------------------ saved as arrays
    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        blocks = sorted(self.blocks)
        loose = sorted(self.loose)
        shape = self.shape or (0,)
        return {
            f"{prefix}_meta": np.array([self.runs_total, self.block_runs, *shape], np.int64),
            f"{prefix}_block_ids": np.array(blocks, dtype=np.int64),
            f"{prefix}_blocks": np.stack([self.blocks[b] for b in blocks])
            if blocks
            else np.zeros((0, *shape)),
            f"{prefix}_loose_ids": np.array(loose, dtype=np.int64),
            f"{prefix}_loose": np.stack([self.loose[r] for r in loose])
            if loose
            else np.zeros((0, *shape)),
            f"{prefix}_failed": np.array(sorted(self.failed), dtype=np.int64),
        }

    @classmethod
    def from_arrays(cls, arrays, prefix: str) -> InformationSums:
        meta = [int(v) for v in arrays[f"{prefix}_meta"]]
        out = cls(meta[0], tuple(meta[2:]), block_runs=meta[1])
        blocks, loose = arrays[f"{prefix}_block_ids"].tolist(), arrays[f"{prefix}_loose_ids"]
        out.blocks = dict(zip(blocks, arrays[f"{prefix}_blocks"], strict=True))
        out.loose = dict(zip(loose.tolist(), arrays[f"{prefix}_loose"], strict=True))
        out.failed = set(arrays[f"{prefix}_failed"].tolist())
        return out
