"""iSAM's 2-D text format (Kaess et al.), read into a relative-position :class:`Dataset`.

One measurement a line, in the order the robot obtained them (``sqrtinf`` is the
upper-triangular square root ``U`` of the information matrix ``Lambda = U^T U``, row first)::

    EDGE2    i j dx dy dtheta  sxx sxy sxt syy syt stt   odometry from pose i to pose j,
                                                         in the frame of pose i
    LANDMARK i l dx dy         sxx sxy syy               landmark l seen from pose i as a
                                                         relative position (x forward, y left)

Landmark ids are a number space of their own (``LANDMARK 5 11`` names landmark 11 while pose 11
exists too), so the reader keeps pose and landmark ids apart.  Pose ``i`` of the first line is
the origin (prior mean zero, covariance zero unless given).  Like the other readers, an edge that
does not extend the odometry chain (a loop closure between poses) is rejected with its line.
"""

from __future__ import annotations

import gzip
import os
import zlib
from pathlib import Path

from ..errors import DatasetError
from .chain import ChainBuilder
from .schema import Dataset
from .textio import LineParser, covariance_from_information, records, require_regular_file

__all__ = ["is_isam_file", "read_isam"]

_S3 = {f"s{n}": "float" for n in ("xx", "xy", "xt", "yy", "yt", "tt")}
_S2 = {f"s{n}": "float" for n in ("xx", "xy", "yy")}
_EDGE2 = {"i": "int", "j": "int", "dx": "float", "dy": "float", "dtheta": "float", **_S3}
_LANDMARK = {"i": "int", "l": "int", "dx": "float", "dy": "float", **_S2}


def is_isam_file(path: str | os.PathLike) -> bool:
    """Whether the first record of ``path`` is an iSAM ``EDGE2`` line (a ``.txt`` file can
    also be a Victoria Park file, whose odometry tag is ``ODOMETRY``)."""
    path = Path(path)
    require_regular_file(path)
    opener = gzip.open if path.suffix == ".gz" else open
    try:  # only the first record: the reader then reads (and checks) the whole file once
        with opener(path, "rt", encoding="utf-8-sig", errors="replace") as fh:
            for line in fh:
                fields = line.split()
                if fields and not fields[0].startswith("#"):
                    return fields[0] == "EDGE2"
    except (OSError, EOFError, zlib.error):
        return False  # the reader names the problem
    return False


def read_isam(
    path: str | os.PathLike,
    name: str | None = None,
    prior_mean=None,
    prior_cov=None,
    metadata: dict | None = None,
) -> Dataset:
    """Read an iSAM 2-D file with landmarks (``.txt``, or ``.txt.gz``).

    Raises :class:`~dbnslam.errors.DatasetError` naming the file and line of the first
    malformed line; nothing is returned half-loaded.
    """
    path = Path(path)
    chain = ChainBuilder(path)
    for lineno, fields in records(path):
        tag = fields[0]
        if tag == "EDGE2":
            p = LineParser(path, lineno, fields, _EDGE2)
            i, j, *rest = p.values()
            chain.odometry(p, i, j, rest[:3], covariance_from_information(p, rest[3:], 3, _SQRT))
        elif tag == "LANDMARK":
            p = LineParser(path, lineno, fields, _LANDMARK)
            i, lm, *rest = p.values()
            chain.start(i)
            R = covariance_from_information(p, rest[2:], 2, _SQRT)
            chain.sighting(p, i, lm, rest[:2], R, shared_ids=False)
        else:
            raise DatasetError(f"{path}:{lineno}: unknown tag {tag!r}, expected EDGE2 or LANDMARK")
    if not chain.poses:
        raise DatasetError(f"{path}: no EDGE2 or LANDMARK lines")
    return chain.dataset(
        tags=("EDGE2", "LANDMARK"),
        name=name,
        prior_mean=prior_mean,
        prior_cov=prior_cov,
        metadata={"source": str(path), "format": "isam", **(metadata or {})},
    )


_SQRT = "sqrt-information"
