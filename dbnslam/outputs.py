"""Output folders the toolkit owns: never replace anything else, never leave a half-written one.

Every folder the toolkit writes (a comparison report, the DBN figures) carries a small manifest
file, :data:`MANIFEST`.  A writer

* refuses a target that exists and is not such a folder (a user's file or folder is never
  touched) and checks that the target's parent is writable, *before* any computation
  (:func:`check_target`);
* fills a fresh temporary folder beside the target, then swaps it in: on Linux with one atomic
  ``renameat2(RENAME_EXCHANGE)``, so the previous report is never absent; elsewhere with two
  renames (:func:`write_folder`);
* cleans up its temporaries on any exception, Ctrl-C or SIGTERM, and sweeps the temporaries
  that a killed run of its own left behind (their owner process no longer exists).

Folders get the mode a plain ``mkdir`` would give them (the umask is respected).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from .errors import DbnslamError

__all__ = ["MANIFEST", "OutputError", "check_target", "sweep_stale", "write_folder"]

#: The file inside every folder the toolkit wrote.
MANIFEST = ".dbnslam-output.json"
_TMP = ".dbnslam-tmp"


class OutputError(DbnslamError, OSError):
    """An output the toolkit refuses to write, or cannot."""


def _is_ours(path: Path) -> bool:
    try:
        meta = json.loads((path / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("written_by") == "dbnslam"


def check_target(out: str | os.PathLike) -> Path:
    """``out`` as a path the toolkit may write a folder to, or :class:`OutputError` saying
    why not: it exists and is not a folder the toolkit wrote, or its parent is missing or not
    writable.  Call it before the computation."""
    out = Path(out)
    text = os.fspath(out)
    if not text or text.strip() != text:
        raise OutputError(f"{text!r}: not a usable folder name")
    try:
        is_link, exists, is_dir = out.is_symlink(), out.exists(), out.is_dir()
    except OSError as exc:  # e.g. a name longer than the file system allows
        raise OutputError(f"{text[:60]}...: cannot be written ({exc.strerror or exc})") from None
    if is_link or (exists and not is_dir):
        raise OutputError(f"{out}: exists and is not a folder; refusing to replace it")
    if is_dir and not _is_ours(out):
        raise OutputError(
            f"{out}: is a folder dbnslam did not write (no {MANIFEST} inside); refusing to "
            "replace it; choose another --out or remove it first"
        )
    parent = out.resolve().parent
    if not parent.is_dir():
        raise OutputError(f"{out}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: folder {parent} is not writable")
    try:  # a name the file system accepts (length, characters), tried for real
        # named like every temporary (with our pid), so that a kill right here is swept too
        probe = Path(tempfile.mkdtemp(prefix=f".{out.name}{_TMP}-probe-{os.getpid()}-", dir=parent))
        probe.rmdir()
    except OSError as exc:
        raise OutputError(f"{out}: cannot be written ({exc.strerror or exc})") from None
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale(out: str | os.PathLike) -> list[Path]:
    """Remove the temporaries beside ``out`` that a run of the toolkit left behind when it was
    killed (their owner process is gone); returns what was removed."""
    out = Path(out)
    parent = out.resolve().parent
    removed = []
    prefix = f".{out.name}{_TMP}-"
    try:
        entries = list(parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(prefix) or not entry.is_dir():
            continue
        parts = entry.name[len(prefix) :].split("-")
        if len(parts) < 2 or not parts[1].isdigit() or _alive(int(parts[1])):
            continue
        shutil.rmtree(entry, ignore_errors=True)
        removed.append(entry)
    return removed


def _plain_dir_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o777 & ~mask


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` atomically (Linux ``renameat2``); ``False`` where unsupported."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_uint,
    ]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), os.fspath(b))


def write_folder(out: str | os.PathLike, fill: Callable[[Path], None], kind: str) -> Path:
    """Write the folder ``out``: ``fill(tmp)`` writes the files into a fresh temporary folder,
    then the manifest is added and the folder swapped in for the previous one (see the module
    docstring).  ``kind`` is recorded in the manifest (``"report"``, ``"dbn-figures"``)."""
    out = check_target(out)
    sweep_stale(out)
    parent = out.resolve().parent
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}{_TMP}-new-{os.getpid()}-", dir=parent))
    try:
        os.chmod(tmp, _plain_dir_mode())
        try:
            fill(tmp)
        except DbnslamError as exc:  # name the user's folder, never the toolkit's temporary
            message = str(exc).replace(str(tmp), str(out))
            raise type(exc)(message) if message != str(exc) else exc from None
        files = sorted(p.name for p in tmp.iterdir())
        meta = {"written_by": "dbnslam", "kind": kind, "files": files}
        (tmp / MANIFEST).write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
        if out.exists():
            if _exchange(tmp, out):  # tmp now holds the previous report
                shutil.rmtree(tmp, ignore_errors=True)
                return out
            old = parent / f".{out.name}{_TMP}-old-{os.getpid()}-{os.urandom(4).hex()}"
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
