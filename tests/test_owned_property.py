"""A property test of the single-file rule (hypothesis, :mod:`dbnslam.owned`): random user files
(some carrying the old ``# run:`` marker, some copies of a toolkit file, some edited toolkit
files, some FIFOs) under random names, then random toolkit writes of single files and pairs.
After every sequence each file the user made or changed is byte-identical, each write either
landed whole (every file of its unit) or wrote nothing, and what the record vouches for is
exactly what is on disk."""

from __future__ import annotations

import hashlib
import json
import os
import stat
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbnslam import owned
from dbnslam.outputs import OutputError

NAMES = st.sampled_from(["e.tum", "e.tum.cov.csv", "t.txt", "run.sh", "p.html", "m.g2o", "x.csv"])
KINDS = {"e.tum": "tum", "t.txt": "tum", "m.g2o": "g2o", "p.html": "explorer", "x.csv": "estimate",
         "e.tum.cov.csv": "covariance", "run.sh": "tum"}  # fmt: skip
CONTENT = st.binary(min_size=0, max_size=30)
USER = st.tuples(NAMES, st.sampled_from(["plain", "marker", "fifo"]), CONTENT)
WRITE = st.tuples(st.sampled_from(["single", "pair", "edit"]), NAMES, CONTENT)


def _snapshot(folder: Path) -> dict[str, bytes | str]:
    out = {}
    for p in folder.iterdir():
        mode = os.lstat(p).st_mode
        out[p.name] = p.read_bytes() if stat.S_ISREG(mode) else "special"
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(users=st.lists(USER, max_size=4), writes=st.lists(WRITE, min_size=1, max_size=6))
def test_user_files_survive_and_units_land_whole(users, writes):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        theirs: dict[str, bytes | str] = {}
        for name, how, content in users:
            path = folder / name
            if path.exists() or path.is_symlink():
                continue
            if how == "fifo":
                os.mkfifo(path)
                theirs[name] = "special"
            else:
                data = (b"# run: 0123456789abcdef\n" if how == "marker" else b"") + content
                path.write_bytes(data)
                theirs[name] = data
        for how, name, content in writes:
            if how == "edit":  # the user edits a file: from now on it is theirs
                path = folder / name
                if path.is_file() and not path.is_symlink() and name != owned.RECORD:
                    path.write_bytes(path.read_bytes() + b"#edit\n")
                    theirs[name] = path.read_bytes()
                continue
            unit = [(folder / name, content, KINDS[name])]
            if how == "pair" and name == "e.tum":
                unit.append((folder / "e.tum.cov.csv", content + b"cov", "covariance"))
            before = _snapshot(folder)
            try:
                owned.write_unit(unit)
            except OutputError:
                after = _snapshot(folder)
                assert {k: v for k, v in after.items() if k != owned.RECORD} == {
                    k: v for k, v in before.items() if k != owned.RECORD
                }  # refused: nothing written
                continue
            for path, data, _ in unit:  # landed whole
                assert path.read_bytes() == data
                theirs.pop(path.name, None)  # ours now (it was ours before, or absent)
        now = _snapshot(folder)
        for name, data in theirs.items():
            assert now.get(name) == data, name  # every user's file as the user left it
        record = json.loads((folder / owned.RECORD).read_text())["files"] if (
            folder / owned.RECORD).is_file() else {}  # fmt: skip
        for name, entry in record.items():
            path = folder / name
            if owned.owned(path) is not None:
                assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]
            else:  # a stale entry (the user changed the file): it vouches for nothing
                assert name in theirs or not path.is_file()
