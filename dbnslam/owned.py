"""Single files the toolkit owns (exports, estimates, the explorer page): proved by a record,
never guessed from what a file contains.

Every folder the toolkit writes a single file to holds a small record, :data:`RECORD`
(``.dbnslam-files.json``), listing each file it wrote there with its kind, size, SHA-256 and
the random token of the unit it was written with.  A file is the toolkit's - and may be
replaced by another of its writes - only when the record lists it and its bytes still hash to
what the record says; a user's file (whatever it contains: a ``# run:`` line copied from an
export proves nothing), a file the user edited since, or anything that is not a regular file
is refused.  Writers also refuse

* a name whose suffix is not one the kind is written as (:data:`SUFFIXES`: an export is never
  written to ``train.sh``, the explorer page only to ``.html``);
* any file inside a folder the toolkit wrote as a whole (a report, a lab: it carries
  :data:`~dbnslam.outputs.MANIFEST`): its files are replaced only by writing that folder again.

A unit (a TUM file and its covariance sidecar, a CSV estimate and its landmarks file) is written
as one: every temporary first, then the renames, then the record, last.  An interrupted unit
leaves files the record does not vouch for, which the next write refuses rather than guesses.
FIFOs, devices and sockets are never opened (:func:`~dbnslam.outputs.read_regular`).
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import stat
import tempfile
from collections.abc import Sequence
from pathlib import Path

from .errors import DbnslamError
from .outputs import MANIFEST, OutputError, read_regular

__all__ = ["RECORD", "SUFFIXES", "file_problem", "owned", "remove_owned", "write_unit"]

#: The record of the single files the toolkit wrote in a folder.
RECORD = ".dbnslam-files.json"
#: The suffixes each kind of file is written as.
SUFFIXES = {
    "tum": (".tum", ".txt"),
    "kitti": (".kitti", ".txt"),
    "g2o": (".g2o",),
    "covariance": (".csv",),
    "estimate": (".npz", ".csv"),
    "landmarks": (".csv",),
    "explorer": (".html", ".htm"),
    "montecarlo": (".mc",),
}
_RECORD_LIMIT = 1 << 24  # bytes: a record is small; a huge one is not ours


def _record(folder: Path) -> dict:
    """The folder's record ``{name: {"kind", "size", "sha256", "token"}}`` (empty when there is
    none or it is not readable as one)."""
    try:
        meta = json.loads(read_regular(folder / RECORD, _RECORD_LIMIT).decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return {}
    if not isinstance(meta, dict) or meta.get("written_by") != "dbnslam":
        return {}
    files = meta.get("files")
    return files if isinstance(files, dict) else {}


def _entry(path: Path) -> dict | None:
    entry = _record(path.parent).get(path.name)
    return entry if isinstance(entry, dict) else None


def owned(path: str | os.PathLike) -> dict | None:
    """The record's entry for ``path`` when the file there is exactly one the toolkit wrote
    (a regular file, its size and SHA-256 as recorded), else ``None``."""
    path = Path(path)
    entry = _entry(path)
    if entry is None:
        return None
    try:
        data = read_regular(path)
    except OSError:
        return None
    if entry.get("size") != len(data) or entry.get("sha256") != hashlib.sha256(data).hexdigest():
        return None
    return entry


def file_problem(path: str | os.PathLike, kind: str) -> str | None:
    """Why a single file of ``kind`` must not be written to ``path``, or ``None`` (module
    docstring): a suffix the kind is not written as, a folder the toolkit wrote as a whole, or
    an existing entry that is not a file the record vouches for."""
    path = Path(path)
    allowed = SUFFIXES[kind]
    name = path.name.lower()
    if not name.endswith(allowed):
        given = path.suffix or "no suffix"
        return f"a {kind} file is written as {' or '.join(allowed)}, not {given}"
    try:
        inside = (path.parent / MANIFEST).exists() or (path.parent / MANIFEST).is_symlink()
    except OSError:
        inside = False
    if inside:
        return (
            "is inside a folder dbnslam wrote as a whole (a report); its files are replaced only "
            "by writing that folder again"
        )
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"cannot be inspected ({exc.strerror or exc})"
    if not stat.S_ISREG(mode):
        return "exists and is not a regular file"
    if owned(path) is None:
        return "exists and is not a file dbnslam wrote (its record does not list it as it is now)"
    return None


def _write_record(folder: Path, update: dict, drop: Sequence[str] = ()) -> None:
    files = {
        name: entry
        for name, entry in _record(folder).items()
        if name not in drop and (folder / name).is_file()
    }
    files.update(update)
    text = json.dumps({"written_by": "dbnslam", "files": files}, indent=1, sort_keys=True)
    _replace_with(folder / RECORD, (text + "\n").encode("utf-8"))


def _replace_with(path: Path, data: bytes) -> None:
    tmp = _temporary(path, data)
    try:
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _plain_file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _temporary(path: Path, data: bytes) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, _plain_file_mode())
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def write_unit(
    files: Sequence[tuple[str | os.PathLike, bytes | str, str]],
    error: type[DbnslamError] = OutputError,
    overwrite: bool = False,
) -> list[Path]:
    """Write ``[(path, content, kind)]`` as one unit (module docstring) and record them;
    returns the paths.  Every target is checked first (:func:`file_problem`; ``overwrite``
    lets a user's existing regular file be replaced, nothing else); nothing is written when
    one is refused, which raises ``error`` naming it."""
    targets = []
    for path, content, kind in files:
        path = Path(path)
        if not path.parent.is_dir():
            raise error(f"{path}: folder {path.parent} does not exist")
        why = file_problem(path, kind)
        if why is not None and overwrite and why.startswith("exists and is not a file dbnslam"):
            why = None
        if why is not None:
            raise error(f"{path}: {why}; refusing to write it (choose another name)")
        data = content.encode("utf-8") if isinstance(content, str) else bytes(content)
        targets.append((path, data, kind))
    token = secrets.token_hex(8)
    temporaries: list[Path] = []
    try:
        try:
            for path, data, _ in targets:  # every temporary first
                temporaries.append(_temporary(path, data))
        except OSError as exc:
            raise error(f"{targets[len(temporaries)][0]}: cannot be written "
                        f"({exc.strerror or exc})") from None  # fmt: skip
        for tmp, (path, _, _) in zip(temporaries, targets, strict=True):  # then the renames
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise error(f"{path}: cannot be written ({exc.strerror or exc})") from None
    except BaseException:
        for tmp in temporaries:
            tmp.unlink(missing_ok=True)
        raise
    by_folder: dict[Path, dict] = {}
    for path, data, kind in targets:  # the record last
        by_folder.setdefault(path.parent, {})[path.name] = {
            "kind": kind,
            "size": len(data),
            "sha256": hashlib.sha256(data).hexdigest(),
            "token": token,
        }
    for folder, update in by_folder.items():
        try:
            _write_record(folder, update)
        except OSError as exc:  # the files are written; unrecorded, they are not ours later
            raise error(
                f"{folder / RECORD}: cannot be written ({exc.strerror or exc}); the files "
                "beside it were written but will not be replaced later"
            ) from None
    return [path for path, _, _ in targets]


def remove_owned(path: str | os.PathLike) -> bool:
    """Remove ``path`` when it is a file the toolkit wrote (:func:`owned`), and its entry from
    the record; ``False`` (nothing touched) otherwise."""
    path = Path(path)
    if owned(path) is None:
        return False
    path.unlink()
    _write_record(path.parent, {}, drop=[path.name])
    return True
