"""A CSV table read whole, with ``file:line:`` errors: the header, comments, typed cells."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from ..errors import DatasetError
from .textio import (
    PLAIN_FLOAT,
    PLAIN_INT,
    parse_float,
    parse_int,
    read_text_bytes,
    require_regular_file,
)

__all__ = ["CsvTable"]


class CsvTable:
    """The header and data rows of one CSV file, with ``file:line`` errors of class ``error``.

    Lines starting with ``#`` before the header are comments ``# key: value`` (kept in
    ``comments``); blank lines are skipped; the header must hold every ``required`` column and
    no column outside ``required + optional``.  A UTF-8 byte-order mark is accepted.
    """

    def __init__(
        self, path: Path, required: tuple, optional: tuple = (), error: type = DatasetError
    ):
        self.path = Path(path)
        self.error = error
        require_regular_file(self.path, error)
        try:
            raw = read_text_bytes(self.path)  # capped: a sparse or huge file is refused
        except DatasetError as exc:
            raise self.error(str(exc)) from None
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            line = raw[: exc.start].count(b"\n") + 1
            raise self.error(f"{self.path}:{line}: not UTF-8 text ({exc.reason})") from None
        self.comments: dict[str, str] = {}
        self.rows: list[tuple[int, dict[str, str]]] = []
        header = None
        try:
            lines = list(enumerate(csv.reader(io.StringIO(text, newline="")), start=1))
        except csv.Error as exc:
            raise self.error(f"{self.path}: not a CSV file ({exc})") from None
        for lineno, fields in lines:
            if not fields or all(not f.strip() for f in fields):
                continue
            if fields[0].lstrip().startswith("#"):
                if header is None:
                    key, _, value = ",".join(fields).lstrip("# ").partition(":")
                    self.comments[key.strip()] = value.strip()
                continue
            fields = [f.strip() for f in fields]
            if header is None:
                header = fields
                self._check_header(lineno, header, required, optional)
                continue
            if len(fields) != len(header):
                raise self.error(
                    f"{self.path}:{lineno}: {len(fields)} fields, the header has {len(header)}"
                )
            self.rows.append((lineno, dict(zip(header, fields, strict=True))))
        self.lines = [lineno for lineno, _ in self.rows]
        if header is None:
            raise self.error(f"{self.path}: no header line (expected {','.join(required)})")
        self.header = header

    def _check_header(self, lineno, header, required, optional) -> None:
        if len(set(header)) != len(header):
            dup = next(h for h in header if header.count(h) > 1)
            raise self.error(f"{self.path}:{lineno}: column {dup!r} appears twice")
        if missing := [c for c in required if c not in header]:
            raise self.error(
                f"{self.path}:{lineno}: missing column {missing[0]!r} (the columns are "
                f"{','.join(required)}"
                + (f", optionally {','.join(optional)})" if optional else ")")
            )
        if unknown := [c for c in header if c not in required + optional]:
            raise self.error(f"{self.path}:{lineno}: unknown column {unknown[0]!r}")

    def number(self, lineno: int, row: dict, column: str, empty_ok: bool = False) -> float:
        text = row[column]
        if empty_ok and text == "":
            return float("nan")
        if (value := parse_float(text)) is None:
            problem = "out of range" if PLAIN_FLOAT.fullmatch(text) else "expected a number"
            shown = text if problem == "out of range" else repr(text)
            raise self.error(f"{self.path}:{lineno}: column {column} is {shown}, {problem}")
        return value

    def integer(self, lineno: int, row: dict, column: str) -> int:
        text = row[column]
        if (value := parse_int(text)) is None:
            problem = "out of range" if PLAIN_INT.fullmatch(text) else "expected an integer"
            shown = text if problem == "out of range" else repr(text)
            raise self.error(f"{self.path}:{lineno}: column {column} is {shown}, {problem}")
        return value
