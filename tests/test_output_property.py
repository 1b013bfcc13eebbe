"""A property test of the output rule (hypothesis): random trees of a user's files and folders
around and inside the target, random forged manifests, random kill points.  After every run
each file the user made is present and byte-identical, and the target holds the complete old
output or the complete new one (or, when there was none, nothing or the complete new one).

A kill is modelled in-process: at the chosen side effect (a file the fill writes, a rename, a
removal) a ``_Killed`` exception is raised and from then on every removal and rename is a
no-op, as if the process had died there (no clean-up runs).  A kill inside a removal is the
real-process test's (``test_outputs``) to find.  A later run's sweep is modelled
by declaring this process dead (``_alive``) and calling :func:`outputs.sweep_stale`.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from contextlib import ExitStack
from pathlib import Path
from unittest import mock

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbnslam import outputs

NAMES = st.sampled_from(["a.txt", "notes.md", "x", "per_step.csv", "fig.png", "sub/n.txt"])
CONTENT = st.binary(min_size=0, max_size=40)
TARGET_STATES = (
    "absent",
    "old-output",
    "old-output-plus-user-file",
    "old-output-edited",
    "old-output-other-kind",
    "user-folder",
    "user-file",
    "forged-manifest",
)


class _Killed(BaseException):
    """The process died here (nothing after it runs)."""


class _Kill:
    """Counts side effects; raises :class:`_Killed` at the ``at``-th and turns every later
    removal or rename into a no-op."""

    def __init__(self, at: int | None):
        self.at, self.count, self.dead = at, 0, False

    def tick(self) -> None:
        if self.dead:
            raise _Killed
        self.count += 1
        if self.at is not None and self.count == self.at:
            self.dead = True
            raise _Killed

    def wrap(self, fn):
        def wrapped(*args, **kwargs):
            if self.dead:
                return True  # a dead process removes and renames nothing
            self.tick()
            return fn(*args, **kwargs)

        return wrapped


def _tree(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.is_symlink()
    }


def _write(root: Path, files: dict[str, bytes]) -> None:
    for rel, raw in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(raw)


def _output_of(files: dict[str, bytes]) -> dict[str, bytes]:
    return {k: v for k, v in files.items() if k != outputs.MANIFEST}


def _output(folder: Path) -> dict[str, bytes] | None:
    """The files of the output at ``folder`` (manifest aside), ``None`` if there is none."""
    return _output_of(_tree(folder)) if folder.is_dir() else None


def _fill_with(files: dict[str, bytes], kill: _Kill | None = None):
    def fill(tmp: Path) -> None:
        for rel, raw in files.items():
            if kill is not None:
                kill.tick()
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(raw)

    return fill


def _forged(files: dict[str, bytes], listed: list[str], honest: list[bool], kind: str) -> str:
    entries = {}
    for rel, ok in zip(listed, honest, strict=False):
        raw = files.get(rel, b"?")
        size, digest = len(raw), hashlib.sha256(raw).hexdigest()
        entries[rel] = [size, digest] if ok else [size + 1, digest]
    return json.dumps({"written_by": "dbnslam", "kind": kind, "files": entries})


@settings(
    max_examples=200,
    deadline=None,
    derandomize=bool(os.environ.get("CI")),  # CI replays one fixed set; locally, new draws
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    around=st.dictionaries(NAMES, CONTENT, max_size=4),
    inside=st.dictionaries(NAMES, CONTENT, max_size=4),
    old=st.dictionaries(NAMES, CONTENT, min_size=1, max_size=4),
    new=st.dictionaries(NAMES, CONTENT, min_size=1, max_size=4),
    state=st.sampled_from(TARGET_STATES),
    listed=st.lists(NAMES, max_size=5, unique=True),
    honest=st.lists(st.booleans(), min_size=5, max_size=5),
    lookalike=st.booleans(),
    kill_at=st.none() | st.integers(min_value=1, max_value=14),
    exchange=st.booleans(),
)
def test_user_files_survive_and_the_target_is_a_whole_output(
    around, inside, old, new, state, listed, honest, lookalike, kill_at, exchange
):
    with tempfile.TemporaryDirectory() as top:
        parent = Path(top)
        out = parent / "rep"
        _write(parent / "mine", around)  # a user's folder beside the target
        if lookalike:  # a user's folder named like a dead run's temporary, owner file and all
            fake = parent / f".rep{outputs._TMP}-new-{os.getpid()}-mine"
            _write(fake, {"keep.txt": b"mine", outputs._OWNER: b"not-the-token"})
        previous: dict[str, bytes] | None = None
        if state.startswith("old-output"):
            kind = "comparison" if state == "old-output-other-kind" else "report"
            outputs.write_folder(out, _fill_with(old), kind)
            if state == "old-output":
                previous = _tree(out)
            elif state == "old-output-plus-user-file":
                _write(out, {"my_own_note.md": b"do not lose me"})
            elif state == "old-output-edited":
                first = sorted(old)[0]
                (out / first).write_bytes((out / first).read_bytes() + b"!")
        elif state == "user-folder":
            _write(out, inside or {"notes.txt": b"thesis"})
        elif state == "user-file":
            out.write_bytes(b"a user's file")
        elif state == "forged-manifest":
            out.mkdir()
            _write(out, inside)
            manifest = _forged(inside, listed, honest, "report")
            (out / outputs.MANIFEST).write_text(manifest, encoding="utf-8")
            if outputs.ownership_problem(out, "report") is None:
                previous = _tree(out)  # it describes exactly what is there: replaceable
        users = {k: v for k, v in _tree(parent).items() if not k.startswith("rep/")}
        if out.is_file():
            users["rep"] = out.read_bytes()
        elif previous is None and out.is_dir():  # a folder of the user's at the target
            users.update({f"rep/{k}": v for k, v in _tree(out).items()})

        kill = _Kill(kill_at)
        with ExitStack() as stack:
            stack.enter_context(
                mock.patch.object(outputs.shutil, "rmtree", kill.wrap(outputs.shutil.rmtree))
            )
            removal = kill.wrap(outputs._remove_temporary)  # a dead process removes nothing
            stack.enter_context(mock.patch.object(outputs, "_remove_temporary", removal))
            stack.enter_context(
                mock.patch.object(outputs.os, "replace", kill.wrap(outputs.os.replace))
            )
            renameat2 = outputs._renameat2 if exchange else (lambda a, b, flags: False)
            stack.enter_context(mock.patch.object(outputs, "_renameat2", kill.wrap(renameat2)))
            try:
                outputs.write_folder(out, _fill_with(new, kill), "report")
            except (_Killed, outputs.OutputError):
                pass

        after = _tree(parent)
        for rel, raw in users.items():  # every file of the user's, byte for byte
            assert after.get(rel) == raw, f"user file {rel} lost or changed ({state})"
        if previous is not None or state == "absent":  # the target was the toolkit's
            wrote = _output(out)
            whole = [new, None if previous is None else _output_of(previous)]
            if exchange or kill_at is None:
                assert wrote in whole, f"the target is not a whole output ({state})"
            else:  # two renames: killed between them, the old output waits beside the target
                moved = [_output(p) for p in parent.iterdir() if "-old-" in p.name]
                assert wrote in whole or (wrote is None and whole[1] in moved), state
        # a later run sweeps what this one left behind when it was killed, and only that
        with mock.patch.object(outputs, "_alive", lambda pid: False):
            outputs.sweep_stale(out)
        for rel, raw in users.items():
            assert _tree(parent).get(rel) == raw, f"the sweep removed the user's {rel}"
        leftovers = [
            p.name
            for p in parent.iterdir()
            if outputs._TMP in p.name and not (lookalike and p.name.endswith("-mine"))
        ]
        assert not leftovers, leftovers
