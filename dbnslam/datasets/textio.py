"""Reading and writing line-oriented dataset files: errors name the file and line.

Readers collect a whole file before building a :class:`~dbnslam.datasets.schema.Dataset`, so
nothing is half-loaded; writers go through a temporary file and :func:`os.replace`, so an
interrupted write never leaves a half-written file behind.
"""

from __future__ import annotations

import functools
import gzip
import os
import re
import stat
import tempfile
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..numerics import first_bad_covariance
from ..progress import progress_bar
from ..text import comment_text, printable, unescape_comment  # noqa: F401 - re-exported
from .validation import MAX_ID  # the one definition, beside the Dataset checks

__all__ = [
    "LineParser",
    "atomic_write_bytes",
    "atomic_write_text",
    "parse_float",
    "parse_int",
    "check_covariances",
    "covariance_from_information",
    "format_floats",
    "records",
]


#: Plain decimal or scientific notation, ASCII digits only (no ``1_0``, no full-width digits,
#: no ``nan``/``inf``): what a number in a data file may look like.
PLAIN_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
PLAIN_INT = re.compile(r"[+-]?[0-9]+", re.ASCII)
INT64_MAX = 2**63 - 1
#: Files with at least this many lines show a progress bar while they are read (on a terminal).
LONG_FILE_LINES = 20_000


def parse_float(text: str) -> float | None:
    """``text`` as a finite float if it is a plain number, else ``None``."""
    if not PLAIN_FLOAT.fullmatch(text):
        return None
    value = float(text)
    return value if np.isfinite(value) else None


def parse_int(text: str) -> int | None:
    """``text`` as an integer within int64 if it is a plain integer, else ``None``."""
    if not PLAIN_INT.fullmatch(text):
        return None
    value = int(text)
    return value if abs(value) <= INT64_MAX else None


def require_regular_file(path, error: type = DatasetError) -> None:
    """Refuse at once anything but a regular file at ``path`` - a FIFO (which would block the
    read forever), a device (``/dev/zero``: endless), a folder - or a missing one, with
    ``error`` naming the path."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device"
        raise error(f"{path}: is {kind}, not a regular file; refusing to read it")


#: The largest text input read (bytes, after decompression): a sparse file or a small
#: ``.gz`` that inflates without end is refused before it fills the memory.
MAX_TEXT_BYTES = 2**30


def read_text_bytes(path) -> bytes:
    """The bytes of the text file ``path`` (a ``.gz`` decompressed), at most
    :data:`MAX_TEXT_BYTES` of them, else :class:`DatasetError` naming the file and the cap."""
    require_regular_file(path)
    path = Path(path)
    cap = f"{MAX_TEXT_BYTES // 2**20} MiB"
    try:
        if path.stat().st_size > MAX_TEXT_BYTES:
            raise DatasetError(f"{path}: larger than {cap}; refusing to read it")
        if path.suffix != ".gz":
            return path.read_bytes()
        with gzip.open(path, "rb") as fh:
            raw = fh.read(MAX_TEXT_BYTES + 1)
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file") from None
    except (OSError, EOFError, zlib.error) as exc:
        raise DatasetError(
            f"{path}: cannot be read ({getattr(exc, 'strerror', None) or exc})"
        ) from None
    if len(raw) > MAX_TEXT_BYTES:
        raise DatasetError(f"{path}: decompresses to more than {cap}; refusing to read it")
    return raw


def records(path: Path) -> Iterator[tuple[int, list[str]]]:
    """``(line number, fields)`` of every non-blank, non-comment (``#``) line of ``path``.

    The whole file is read and decoded first (UTF-8, a byte-order mark at the start allowed;
    a ``.gz`` file is decompressed), so a decoding error names its line before any record is
    parsed."""
    raw = read_text_bytes(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DatasetError(f"{path}:{line}: not UTF-8 text ({exc.reason})") from None
    lines = text.splitlines()
    show = None if len(lines) >= LONG_FILE_LINES else False  # a bar for long files, on a tty
    with progress_bar(len(lines), f"reading {Path(path).name}", show, "line") as bar:
        for lineno, line in enumerate(lines, start=1):
            fields = line.split()
            if fields and not fields[0].startswith("#"):
                yield lineno, fields
            if lineno % 2048 == 0:
                bar.update(2048)
        bar.update(len(lines) % 2048)


class LineParser:
    """Field conversion for one line, with ``file:line:`` errors."""

    def __init__(self, path: Path, lineno: int, fields: list[str], layout: dict[str, str]):
        self.lineno = lineno
        self.where = f"{path}:{lineno}"
        self.tag = fields[0]
        self.fields = fields[1:]
        if len(self.fields) != len(layout):
            names = " ".join(layout)
            raise DatasetError(
                f"{self.where}: {self.tag} expects {len(layout)} fields ({names}), "
                f"got {len(self.fields)}"
            )
        self.layout = list(layout.items())

    def error(self, what: str) -> DatasetError:
        return DatasetError(f"{self.where}: {self.tag}: {what}")

    def values(self) -> list:
        """Fields in layout order: ``"int"`` ones as ids, ``"float"`` ones as finite floats."""
        out = []
        for text, (name, kind) in zip(self.fields, self.layout, strict=True):
            if kind == "int":
                if not PLAIN_INT.fullmatch(text):
                    raise self.error(f"field {name} is {text!r}, expected an integer id")
                value = int(text)
                if value < 0:
                    raise self.error(f"field {name} is {value}, expected a non-negative id")
                if value > MAX_ID:
                    raise self.error(
                        f"field {name} is {text}, above the largest id a GTSAM key holds ({MAX_ID})"
                    )
            else:
                if not PLAIN_FLOAT.fullmatch(text):
                    if text.lower().lstrip("+-") in ("inf", "infinity", "nan"):
                        raise self.error(f"field {name} is {text}, expected a finite number")
                    raise self.error(f"field {name} is {text!r}, expected a number")
                value = float(text)
                if not np.isfinite(value):
                    raise self.error(f"field {name} is {text}, expected a finite number")
            out.append(value)
        return out


@functools.cache
def _upper(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(dim)``, computed once per size (a reader asks for it on every line)."""
    return np.triu_indices(dim)


def upper_triangle_to_matrix(entries, dim: int) -> np.ndarray:
    """Symmetric ``(dim, dim)`` matrix from its upper triangle listed row by row."""
    M = np.zeros((dim, dim))
    M[_upper(dim)] = entries
    return M + np.triu(M, 1).T


def matrix_to_upper_triangle(M: np.ndarray) -> np.ndarray:
    """Row-by-row upper triangle of a square matrix."""
    return M[_upper(M.shape[0])]


def covariance_from_information(p: LineParser, entries, dim: int, kind: str) -> np.ndarray:
    """Covariance ``(dim, dim)`` from a line's matrix entries (upper triangle, row first):
    ``kind`` ``"information"`` (the entries are ``Lambda``) or ``"sqrt-information"`` (they are
    the upper-triangular ``U`` of ``Lambda = U^T U``, as in iSAM's files).  Raises naming the
    line when ``Lambda`` is not positive definite."""
    if kind == "information":
        info = upper_triangle_to_matrix(entries, dim)
    else:
        U = np.zeros((dim, dim))
        U[_upper(dim)] = entries
        info = U.T @ U
    w = np.linalg.eigvalsh(info)
    if w[0] <= 1e-12 * max(w[-1], 1e-300):
        raise p.error(f"{kind} matrix is not positive definite")
    return np.linalg.inv(info)


def check_covariances(path: Path, stack: np.ndarray, linenos: list[int], tag: str) -> None:
    """Raise naming the line of the first matrix in ``stack`` that is not symmetric PSD."""
    if (bad := first_bad_covariance(stack)) is not None:
        i, why = bad
        raise DatasetError(f"{path}:{linenos[i]}: {tag}: covariance {why}")


def format_floats(values) -> str:
    """Shortest text that reads back to the same doubles (``0`` rather than ``0.0``)."""
    texts = (repr(float(v)) for v in values)
    return " ".join(t[:-2] if t.endswith(".0") else t for t in texts)


def _plain_file_mode() -> int:
    """The mode a plain ``open(path, "w")`` gives a new file under the current umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder, then
    :func:`os.replace`; the file gets the mode a plain ``open()`` would give it."""
    path = Path(path)
    if not path.parent.is_dir():
        raise DatasetError(f"{path}: folder {path.parent} does not exist")
    if path.is_dir():
        raise DatasetError(f"{path}: is a folder; refusing to replace it with a file")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, _plain_file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, as :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"))
