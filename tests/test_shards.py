"""One Monte Carlo experiment in shards (issue 39): shards seeded as the whole call, saved and
merged to the whole call's numbers bit for bit (aligned to the information's blocks or cut
through them, in any order), a lost run rerun alone and merged, different experiments and
overlapping runs refused; the information reduced to sums (memory that does not grow with the
runs) and the count-weighted bootstrap equal to resampling the runs' information by copy."""

from __future__ import annotations

import warnings

import misbehaving
import numpy as np
import pytest

from dbnslam import cli, compare
from dbnslam.compare import MonteCarloResult
from dbnslam.compare.efficiency import BOOTSTRAP, pcrb
from dbnslam.compare.information_sums import MAX_BLOCKS, InformationSums
from dbnslam.errors import DbnslamError

# more runs than MAX_BLOCKS: the information is summed in blocks of 2 runs
RUNS, SEED = 70, 11
WORLD = {"steps": 10}
ESTIMATORS = ("ekf", "batch")  # a filtering and a smoothed estimate: both bounds


def _mc(**kw):
    return compare.monte_carlo(
        "loop", runs=RUNS, seed=SEED, estimators=ESTIMATORS, executor="serial", progress=False,
        **WORLD, **kw,
    )  # fmt: skip


@pytest.fixture(scope="module")
def whole():
    return _mc()


def _same(a: MonteCarloResult, b: MonteCarloResult) -> None:
    """Every number but the runtimes (measured where each run ran) equal, bit for bit."""
    assert a.runs == b.runs and a.band == b.band
    assert np.array_equal(a.held_runs, b.held_runs)
    for field in ("nees", "errors", "maps", "reference_ok", "association"):
        for name in a.nees:
            x, y = getattr(a, field)[name], getattr(b, field)[name]
            assert np.array_equal(x, y, equal_nan=True), (field, name)
    for name in a.nees:
        assert np.array_equal(a.claimed_mean(name), b.claimed_mean(name), equal_nan=True)
    for kind in ("filtering", "smoothed"):
        sa, sb = a.information_sums(kind), b.information_sums(kind)
        assert sorted(sa.blocks) == sorted(sb.blocks) and sorted(sa.loose) == sorted(sb.loose)
        for key in sa.blocks:
            assert np.array_equal(sa.blocks[key], sb.blocks[key], equal_nan=True)
    credibility = [c for c in a.credibility().columns if c != "runtime_s"]
    assert a.credibility()[credibility].equals(b.credibility()[credibility])
    assert a.verdicts().equals(b.verdicts())
    assert a.map_credibility().equals(b.map_credibility())
    assert a.per_run().equals(b.per_run())
    assert a.failed_runs().equals(b.failed_runs())
    (sa, oa), (sb, ob) = a.efficiency(), b.efficiency()
    assert sa.equals(sb) and oa.equals(ob)


def test_the_whole_call_sums_its_information_in_blocks(whole):
    sums = whole.information_sums("filtering")
    assert sums.block_runs == 2 and len(sums.blocks) == 35 and not sums.loose
    assert whole.bound_information is None  # no run's (K + 1, d, d) kept
    assert whole.covs is None  # nor its claimed covariances: their sums
    for name in ESTIMATORS:
        assert len(whole.cov_sums[name].blocks) == 35
    assert MAX_BLOCKS * sums.block_runs >= RUNS


def test_shards_merge_to_the_whole_call_bit_for_bit(whole, tmp_path):
    # aligned with the blocks (3 shards of whole blocks), saved, merged in reverse order
    paths = []
    for i in range(3):
        part = _mc(shard=(i, 3))
        assert part.runs < RUNS and part.information_sums("filtering").loose == {}
        paths.append(part.save(tmp_path / f"part{i}.mc"))
    _same(MonteCarloResult.merge(paths[::-1]), whole)
    # cut through blocks: runs 0-32 and 33-69 (block 16 holds runs 32 and 33)
    a, b = _mc(run_range=range(0, 33)), _mc(run_range=range(33, RUNS))
    assert 32 in a.information_sums("filtering").loose
    _same(MonteCarloResult.merge([b, a]), whole)
    # a shard's runs are the whole call's: seeded by run number
    seeds = a.per_run().query("estimator == 'ekf'")["seed"].tolist()
    assert seeds == compare.run_seeds(SEED, RUNS)[:33]


def test_a_saved_result_loads_equal_and_a_bad_file_is_refused(whole, tmp_path):
    path = whole.save(tmp_path / "whole.mc")
    _same(MonteCarloResult.load(path), whole)
    with pytest.raises(DbnslamError, match="refusing to write"):
        whole.save(path.with_name("x.txt"))
    mine = tmp_path / "mine.mc"
    mine.write_text("a user's file")
    with pytest.raises(DbnslamError, match="not a file dbnslam wrote"):
        whole.save(mine)
    with pytest.raises(DbnslamError, match="not a Monte Carlo result written by dbnslam"):
        MonteCarloResult.load(mine)
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    (tmp_path / "other.npz").rename(tmp_path / "other.mc")
    with pytest.raises(DbnslamError, match="not a Monte Carlo result"):
        MonteCarloResult.load(tmp_path / "other.mc")


def test_merging_refuses_other_experiments_and_overlapping_runs():
    a = _mc(run_range=range(0, 10))
    with pytest.raises(DbnslamError, match=r"run 5 is in both part 1 and part 2"):
        MonteCarloResult.merge([a, _mc(run_range=range(5, 12))])
    other = compare.monte_carlo(
        "loop", runs=RUNS, seed=SEED + 1, estimators=ESTIMATORS, executor="serial",
        progress=False, run_range=range(10, 12), **WORLD,
    )  # fmt: skip
    with pytest.raises(DbnslamError, match=r"another experiment .* differ in seed"):
        MonteCarloResult.merge([a, other])
    noisier = compare.monte_carlo(
        "loop", runs=RUNS, seed=SEED, estimators=ESTIMATORS, executor="serial",
        progress=False, run_range=range(10, 12), odometry_sigma=(0.2, 0.2, 0.02), **WORLD,
    )  # fmt: skip
    with pytest.raises(DbnslamError, match=r"differ in world_options"):
        MonteCarloResult.merge([a, noisier])


def test_a_lost_run_is_rerun_alone_and_merged(monkeypatch):
    kw = dict(runs=8, seed=3, estimators=("ekf",), progress=False, **WORLD)
    external = {"mine": misbehaving.filter_on}
    clean = compare.monte_carlo("loop", external=external, **kw)
    lost = compare.run_seeds(3, 8)[5]
    monkeypatch.setitem(misbehaving.PLAN, lost, "os._exit")  # the worker dies on run 5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        broken = compare.monte_carlo("loop", external=external, **kw)
    assert broken.lost_runs == {5}
    assert broken.failed_runs().query("run == 5")["kind"].eq("died").all()
    monkeypatch.delitem(misbehaving.PLAN, lost)
    rerun = compare.monte_carlo("loop", external=external, run_range=range(5, 6), **kw)
    merged = MonteCarloResult.merge([broken, rerun])
    assert not merged.lost_runs and merged.failed_runs().empty
    for name in clean.nees:
        assert np.array_equal(merged.nees[name], clean.nees[name], equal_nan=True)
    assert merged.efficiency()[1].equals(clean.efficiency()[1])


def test_shard_and_run_range_are_checked():
    for bad, message in [
        ({"shard": (3, 3)}, "0 <= i < S"),
        ({"shard": (0, 80)}, "at most one shard a run"),
        ({"shard": "1/3"}, "two whole numbers"),
        ({"run_range": range(60, 80)}, "not within the experiment's runs 0-69"),
        ({"shard": (0, 2), "run_range": range(3)}, "not both"),
    ]:
        with pytest.raises(DbnslamError, match=message):
            _mc(**bad)


def test_the_count_weighted_bootstrap_equals_resampling_the_runs_by_copy():
    # the bootstrap before the sums: each resample's information the mean of the drawn runs'
    mc = compare.monte_carlo(
        "loop", runs=12, seed=2, estimators=("ekf",), executor="serial", progress=False,
        keep_runs=True, **WORLD,
    )  # fmt: skip
    info = mc.bound_information
    assert info.shape[0] == 12
    draws = np.random.default_rng(0).integers(0, 12, size=(BOOTSTRAP, 12))
    boot = np.stack([pcrb(info[r]) for r in draws])
    trace = boot[..., 0, 0] + boot[..., 1, 1]
    sq = np.sum(mc.errors["ekf"][..., :2] ** 2, axis=-1)
    eff = np.stack([sq[r].mean(axis=0) for r in draws]) / trace
    per_step, _ = mc.efficiency()
    steps = per_step["step"].to_numpy() >= 1
    np.testing.assert_allclose(per_step["bound_se"][steps], trace.std(0, ddof=1)[1:], rtol=1e-10)
    np.testing.assert_allclose(per_step["efficiency_se"][steps], eff.std(0, ddof=1)[1:], rtol=1e-10)
    # and the sums of the same runs (no run kept) give the same numbers
    reduced = compare.monte_carlo(
        "loop", runs=12, seed=2, estimators=("ekf",), executor="serial", progress=False, **WORLD
    )
    assert reduced.bound_information is None
    assert reduced.efficiency()[0].equals(per_step)


def test_sums_fold_a_block_only_when_it_is_whole_and_every_estimator_ran():
    sums = InformationSums(200)  # blocks of 4 runs
    assert sums.block_runs == 4
    x = [np.full((2, 3, 3), float(r)) for r in range(8)]
    for r in (0, 1, 2):
        sums.add(r, x[r])
    assert not sums.blocks and sorted(sums.loose) == [0, 1, 2]
    sums.add(3, x[3])
    assert list(sums.blocks) == [0] and not sums.loose
    np.testing.assert_array_equal(sums.blocks[0], x[0] + x[1] + x[2] + x[3])
    for r in (4, 5, 6, 7):
        sums.add(r, x[r], failed=r == 6)  # an estimator failed in run 6: the block stays loose
    assert list(sums.blocks) == [0] and sorted(sums.loose) == [4, 5, 6, 7]
    units = [(float(S[0, 0, 0]), list(runs)) for S, runs in sums.units(leave_out=[6])]
    assert units == [(6.0, [0, 1, 2, 3]), (4.0, [4]), (5.0, [5]), (7.0, [7])]


def test_the_command_line_runs_shards_and_merges_them(tmp_path, capsys):
    base = ["consistency", "--world", "loop", "--runs", "6", "--estimators", "ekf",
            "--no-progress", "--executor", "serial"]  # fmt: skip
    for i in (1, 2):
        part = str(tmp_path / f"p{i}.mc")
        assert cli.main([*base, "--shard", f"{i}/2", "--save", part]) == 0
    out = tmp_path / "merged"
    assert cli.main(["merge", str(tmp_path / "p1.mc"), str(tmp_path / "p2.mc"), "--out",
                     str(out)]) == 0  # fmt: skip
    assert "(seed 0; merged from 2 shards: p1.mc, p2.mc)" in (out / "report.md").read_text()
    assert cli.main([*base, "--out", str(tmp_path / "whole")]) == 0
    merged = (out / "consistency.csv").read_text().splitlines()
    direct = (tmp_path / "whole" / "consistency.csv").read_text().splitlines()
    header = merged[0].split(",")
    keep = [i for i, c in enumerate(header) if c != "runtime_s"]
    assert [[r.split(",")[i] for i in keep] for r in merged] == [
        [r.split(",")[i] for i in keep] for r in direct
    ]
    capsys.readouterr()
    assert cli.main(["merge", str(tmp_path / "p1.mc"), "--out", str(tmp_path / "half")]) == 1
    assert "hold 3 of the experiment's 6 runs (missing 3-5)" in capsys.readouterr().err
    assert not (tmp_path / "half").exists()
    assert cli.main([*base, "--shard", "3/2", "--save", str(tmp_path / "x.mc")]) == 2
    assert cli.main([*base, "--shard", "1/2"]) == 2  # no --save
    assert "need --save" in capsys.readouterr().err
