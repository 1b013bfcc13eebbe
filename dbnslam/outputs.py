"""Output folders the toolkit owns: never replace anything else, never leave a half-written one.

Every folder the toolkit writes (a comparison report, the DBN figures) carries a small manifest
file, :data:`MANIFEST`, listing every file it wrote there with its size and SHA-256.  A writer

* refuses a target that exists and is not such a folder *exactly*: its files must be the
  manifest's list, byte for byte (a file the user added, changed or removed, a nested folder,
  or a manifest that lists nothing it describes - a forged one - makes it refuse, naming the
  first difference), and of the same kind (a report never replaces a saved comparison); it
  also checks that the target's parent is writable, *before* any computation
  (:func:`check_target`);
* fills a fresh temporary folder beside the target, then swaps it in: on Linux with one atomic
  ``renameat2(RENAME_EXCHANGE)``, so the previous report is never absent; elsewhere with two
  renames (:func:`write_folder`);
* cleans up its temporaries on any exception, Ctrl-C or SIGTERM, and sweeps the temporaries
  that a killed run of its own left behind: named with its pid and a random token, holding an
  owner file with that token, and the pid no longer alive (a user's folder that merely has
  such a name is left alone).

Folders get the mode a plain ``mkdir`` would give them (the umask is respected).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import hashlib
import json
import os
import secrets
import shutil
import stat
from collections.abc import Callable
from pathlib import Path

from .errors import DbnslamError

__all__ = [
    "MANIFEST",
    "OutputError",
    "check_target",
    "ownership_problem",
    "read_regular",
    "sweep_stale",
    "write_folder",
]

#: The file inside every folder the toolkit wrote.
MANIFEST = ".dbnslam-output.json"
_TMP = ".dbnslam-tmp"
_OWNER = ".dbnslam-tmp-owner"  # inside a temporary: its token


class OutputError(DbnslamError, OSError):
    """An output the toolkit refuses to write, or cannot."""


def read_regular(path: Path, limit: int | None = None) -> bytes:
    """The bytes of ``path`` when it is a regular file (not through a symbolic link), else
    :class:`OSError`: a FIFO, a device or a socket planted under any name is never opened
    for reading (it could block forever or never end).  ``limit``: refuse a larger file."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    fd = os.open(path, flags)  # non-blocking: opening a FIFO never waits for a writer
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise OSError(errno.EINVAL, "not a regular file", os.fspath(path))
        if limit is not None and info.st_size > limit:
            raise OSError(errno.EFBIG, f"larger than {limit} bytes", os.fspath(path))
        chunks = []
        while chunk := os.read(fd, 1 << 20):
            chunks.append(chunk)
        return b"".join(chunks)
    finally:
        os.close(fd)


def _digest(path: Path) -> str:
    return hashlib.sha256(read_regular(path)).hexdigest()


def _contents(folder: Path) -> dict[str, tuple[int, str]] | str:
    """``{relative path: (size, sha256)}`` of every file below ``folder`` (the manifest
    excluded), or why it cannot be listed (a symlink, a FIFO, an unreadable entry)."""
    out = {}
    for entry in sorted(folder.rglob("*")):
        rel = entry.relative_to(folder).as_posix()
        if rel == MANIFEST:
            continue
        if entry.is_symlink():
            return f"{rel} is a symbolic link"
        if entry.is_dir():
            continue
        if not entry.is_file():
            return f"{rel} is not a regular file"
        try:
            out[rel] = (entry.stat().st_size, _digest(entry))
        except OSError as exc:
            return f"{rel} cannot be read ({exc.strerror or exc})"
    return out


def ownership_problem(path: Path, kind: str | None = None) -> str | None:
    """``None`` when the folder ``path`` is exactly what the toolkit wrote there (of ``kind``,
    when given), else the first reason it is not."""
    try:
        meta = json.loads(read_regular(path / MANIFEST, 1 << 24).decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return f"no readable {MANIFEST} inside"
    if not isinstance(meta, dict) or meta.get("written_by") != "dbnslam":
        return f"its {MANIFEST} is not the toolkit's"
    listed = meta.get("files")
    if not isinstance(listed, dict) or not all(
        isinstance(v, list) and len(v) == 2 for v in listed.values()
    ):
        return f"its {MANIFEST} does not list the files with their sizes and hashes"
    if kind is not None and meta.get("kind") != kind:
        return f"it is a dbnslam {meta.get('kind')!r}, not a {kind!r}"
    found = _contents(path)
    if isinstance(found, str):
        return found
    for rel in sorted(set(found) | set(listed)):
        if rel not in listed:
            return f"{rel} is not one of the files dbnslam wrote there"
        if rel not in found:
            return f"{rel}, which dbnslam wrote, is missing"
        if list(found[rel]) != list(listed[rel]):
            return f"{rel} was changed since dbnslam wrote it"
    return None


def check_target(out: str | os.PathLike, kind: str | None = None) -> Path:
    """``out`` as a path the toolkit may write a folder (of ``kind``) to, or
    :class:`OutputError` saying why not: it exists and is not exactly a folder of that kind the
    toolkit wrote (:func:`ownership_problem`), or its parent is missing or not writable.  Call
    it before the computation."""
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
    if is_dir and (why := ownership_problem(out, kind)) is not None:
        raise OutputError(
            f"{out}: refusing to replace this folder ({why}); choose another --out, or move "
            "what you keep there and remove it first"
        )
    parent = out.resolve().parent
    if not parent.is_dir():
        raise OutputError(f"{out}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: folder {parent} is not writable")
    try:  # a name the file system accepts (length, characters), tried for real
        # named like every temporary (with our pid), so that a kill right here is swept too
        probe = _temporary(out, parent, "probe")
        _remove_temporary(probe)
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


def _temporary(out: Path, parent: Path, role: str) -> Path:
    """A fresh temporary folder beside ``out``, named ``.<name>.dbnslam-tmp-<role>-<pid>-<token>``
    and holding an owner file with that token: only such a folder is ever swept."""
    token = secrets.token_hex(8)
    tmp = parent / f".{out.name}{_TMP}-{role}-{os.getpid()}-{token}"
    tmp.mkdir()
    (tmp / _OWNER).write_text(token, encoding="utf-8")
    return tmp


def sweep_stale(out: str | os.PathLike) -> list[Path]:
    """Remove the temporaries beside ``out`` that a run of the toolkit left behind when it was
    killed: named like one (role, pid, token), holding its owner file with that token, and
    the pid no longer alive.  Returns what was removed."""
    out = Path(out)
    parent = out.resolve().parent
    removed = []
    prefix = f".{out.name}{_TMP}-"
    try:
        entries = list(parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(prefix) or entry.is_symlink() or not entry.is_dir():
            continue
        parts = entry.name[len(prefix) :].split("-")
        if len(parts) != 3 or not parts[1].isdigit() or _alive(int(parts[1])):
            continue
        if not _made_by_us(entry):
            continue  # not a temporary of ours: a user's folder named like one
        _remove_temporary(entry)
        removed.append(entry)
    return removed


def _token(folder: Path) -> str:
    """The random token a temporary's name ends in (``...-<pid>-<token>``)."""
    return folder.name.rsplit("-", 1)[-1]


def _made_by_us(entry: Path) -> bool:
    """Whether the folder ``entry``, named like a temporary (:func:`_token`), is provably the
    toolkit's: its owner file holds the token (being filled or being removed, see
    :func:`_remove_temporary`), or it is exactly an output the toolkit wrote, every file as its
    manifest lists it (filled and not yet swapped in, or the previous output swapped or moved
    aside), or it holds nothing but possibly an owner file (killed while it was made)."""
    try:
        if read_regular(entry / _OWNER, 1024).decode("utf-8") == _token(entry):
            return True
    except (OSError, UnicodeDecodeError):
        pass
    try:
        if {p.name for p in entry.iterdir()} <= {_OWNER}:
            owner = entry / _OWNER
            # absent, or a regular file: never a FIFO someone planted (writing one blocks)
            return not owner.is_symlink() and (not owner.exists() or owner.is_file())
    except OSError:
        return False
    return ownership_problem(entry) is None


def _remove_temporary(folder: Path) -> None:
    """Remove a temporary of ours (or a previous output swapped into one) so that a kill at any
    point leaves it provably ours for the next run's sweep: the owner file with the name's
    token is written first and removed last."""
    try:
        owner = folder / _OWNER
        owner.write_text(_token(folder), encoding="utf-8")
        for entry in folder.iterdir():
            if entry.name == _OWNER:
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
        owner.unlink()
        folder.rmdir()
    except OSError:
        shutil.rmtree(folder, ignore_errors=True)


def _plain_dir_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o777 & ~mask


_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2(a: Path, b: Path, flags: int) -> bool:
    """Linux ``renameat2(a, b, flags)``: ``True`` when done, ``False`` where unsupported;
    any other failure (``EEXIST`` for ``RENAME_NOREPLACE``) raises :class:`OSError`."""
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
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), os.fspath(b))


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` atomically (Linux ``renameat2``); ``False`` where unsupported."""
    return _renameat2(a, b, _RENAME_EXCHANGE)


def write_folder(out: str | os.PathLike, fill: Callable[[Path], None], kind: str) -> Path:
    """Write the folder ``out``: ``fill(tmp)`` writes the files into a fresh temporary folder,
    then the manifest is added and the folder swapped in for the previous one (see the module
    docstring).  ``kind`` is recorded in the manifest (``"report"``, ``"dbn-figures"``)."""
    out = check_target(out, kind)
    sweep_stale(out)
    parent = out.resolve().parent
    tmp = _temporary(out, parent, "new")
    try:
        os.chmod(tmp, _plain_dir_mode())
        try:
            fill(tmp)
        except DbnslamError as exc:  # name the user's folder, never the toolkit's temporary
            message = str(exc).replace(str(tmp), str(out))
            raise type(exc)(message) if message != str(exc) else exc from None
        contents = _contents(tmp)
        if isinstance(contents, str):
            raise OutputError(f"{out}: {contents}")
        contents.pop(_OWNER, None)
        meta = {
            "written_by": "dbnslam",
            "kind": kind,
            "files": {rel: list(v) for rel, v in contents.items()},
        }
        (tmp / MANIFEST).write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
        (tmp / _OWNER).unlink()
        if out.exists():
            if (why := ownership_problem(out, kind)) is not None:  # changed while we worked
                raise OutputError(f"{out}: refusing to replace this folder ({why})")
            if _exchange(tmp, out):  # tmp now holds what was at out
                if (why := ownership_problem(tmp, kind)) is not None:  # replaced meanwhile
                    _exchange(tmp, out)  # give it back, untouched
                    raise OutputError(f"{out}: refusing to replace this folder ({why})")
                _remove_temporary(tmp)  # the previous output, checked just now
                return out
            old = parent / f".{out.name}{_TMP}-old-{os.getpid()}-{secrets.token_hex(8)}"
            os.replace(out, old)
            os.replace(tmp, out)
            _remove_temporary(old)
        else:
            try:  # never over something that appeared at out while the folder was filled
                done = _renameat2(tmp, out, _RENAME_NOREPLACE)
            except FileExistsError:
                raise OutputError(
                    f"{out}: appeared while the output was written; refusing to replace it"
                ) from None
            if not done:
                os.replace(tmp, out)
    except BaseException:
        if _made_by_us(tmp):  # never a folder swapped in and not returned
            _remove_temporary(tmp)
        raise
    return out
