"""Property test: any corruption of any line of the shipped text files loads, or is refused with
the toolkit's error naming the file (and the line when one line is at fault); never another
exception."""

from __future__ import annotations

import gzip
import re
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbnslam import datasets
from dbnslam.errors import DatasetError

# the first lines of each shipped format (a prefix keeps each example fast)
SOURCES = {
    "victoria_park.txt": (datasets.gtsam_data_file("victoria_park.txt"), {}),
    "victoriaPark_reduced_1k.g2o": (
        datasets.gtsam_data_file("victoriaPark_reduced_1k.g2o"),
        {"information": "sqrt-information"},
    ),
    "cityTrees10000.txt": (datasets.package_data_file("isam/cityTrees10000.txt.gz"), {}),
}
PREFIX = 60
_LINES = {
    name: gzip.decompress(path.read_bytes()).decode().splitlines()[:PREFIX]
    if path.suffix == ".gz"
    else path.read_text().splitlines()[:PREFIX]
    for name, (path, _) in SOURCES.items()
}
_TOKENS = ["nan", "inf", "-", "", "1_0", "１", "0x1F", "1e999", "-1", "9" * 30, "2.5.1", "é", "\t"]


@st.composite
def corrupted(draw):
    name = draw(st.sampled_from(sorted(SOURCES)))
    lines = list(_LINES[name])
    i = draw(st.integers(0, len(lines) - 1))
    fields = lines[i].split()
    kind = draw(st.sampled_from(["token", "drop", "duplicate", "swap", "text", "truncate"]))
    if kind == "token" and len(fields) > 1:
        j = draw(st.integers(1, len(fields) - 1))
        fields[j] = draw(st.sampled_from(_TOKENS))
    elif kind == "drop" and fields:
        del fields[draw(st.integers(0, len(fields) - 1))]
    elif kind == "duplicate" and fields:
        j = draw(st.integers(0, len(fields) - 1))
        fields.insert(j, fields[j])
    elif kind == "swap" and len(fields) > 2:
        j, k = draw(st.integers(1, len(fields) - 1)), draw(st.integers(1, len(fields) - 1))
        fields[j], fields[k] = fields[k], fields[j]
    elif kind == "text":
        fields = draw(st.text(min_size=0, max_size=30)).split()
    else:
        fields = fields[: draw(st.integers(0, max(len(fields) - 1, 0)))]
    lines[i] = " ".join(fields)
    return name, lines, i + 1


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(corrupted())
@pytest.mark.slow
def test_a_corrupted_line_loads_or_is_named(case):
    name, lines, lineno = case
    _, options = SOURCES[name]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        try:
            data = datasets.load(path, **options)
        except DatasetError as exc:
            message = str(exc)
            assert message.startswith(f"{path}"), message
            assert "\n" not in message
            named = re.match(rf"{re.escape(str(path))}:(\d+):", message)
            if named:
                assert 1 <= int(named.group(1)) <= len(lines)
        else:
            assert data.num_poses >= 1
