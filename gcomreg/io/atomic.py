"""Atomic outputs: write a temporary file beside the target, make it durable, rename it.

Three guarantees (docs/formats.md, "Writing outputs"):

* **No half-written file.** Every writer goes through :func:`atomic_path` (or
  :func:`atomic_folder`): the data go to ``.NAME.<random>.tmp<suffix>`` beside ``NAME``, are
  flushed to disk (``fsync``), and the temporary is renamed onto ``NAME``; the folder is then
  synced so the rename itself survives a power cut. On an error the temporary is removed and
  ``NAME`` is left as it was.
* **All or nothing for a command's outputs.** Inside :func:`output_transaction` the renames
  are held back: each writer's finished temporary is *staged*, and only when the whole block
  succeeds are all of them renamed into place (an earlier file of the same name is kept as a
  hard-link backup until every rename has succeeded, and put back if one fails). The
  transaction checks up front that every output location is writable, so a bad path fails
  before the computation, not after it.
* **Normal permissions, no umask games.** Temporary files are created with
  ``os.open(..., 0o666)`` and folders with ``os.mkdir(..., 0o777)``, so the kernel applies the
  process umask exactly as for a plain ``open()``; the umask is never changed (changing it is
  process-wide and races with other threads, e.g. Dask workers).

The transaction is held in a :mod:`contextvars` variable: it is seen by the writers called in
the same thread (or task) that opened it, and by no other.

Signals (:mod:`gcomreg._helpers`): SIGINT, SIGTERM and SIGHUP become an exception, which removes
the temporaries like any other failure. Making a temporary and renaming finished outputs into
place are critical sections: a signal arriving there waits until the section ends, so a
temporary is always known to its clean-up and a commit is never cut half-way.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import os
import secrets
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from gcomreg._helpers import critical
from gcomreg.errors import InputError

__all__ = [
    "OutputTransaction",
    "atomic_folder",
    "atomic_path",
    "atomic_write_text",
    "check_writable",
    "fsync_dir",
    "full_suffix",
    "output_transaction",
]


def full_suffix(path: Path) -> str:
    """``.nii.gz`` for ``a.nii.gz``, ``.json`` for ``a.json``: every suffix after the stem."""
    name = path.name
    for multi in (".nii.gz", ".tar.gz"):
        if name.lower().endswith(multi):
            return name[-len(multi) :]
    return path.suffix


# ----------------------------------------------------------------------------- durability
def _fsync(path: Path, flags: int) -> None:
    """``fsync`` the file or folder at ``path`` opened with ``flags``; silent where unsupported."""
    try:
        fd = os.open(path, flags)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    """Flush a written file's data to the disk (``fsync``); a no-op where it is unsupported."""
    _fsync(path, os.O_RDONLY)


def fsync_dir(path: Path) -> None:
    """Make renames and creations inside folder ``path`` durable (POSIX; a no-op elsewhere)."""
    _fsync(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))


def _fsync_tree(folder: Path) -> None:
    for root, _, files in os.walk(folder):
        for f in files:
            fsync_file(Path(root) / f)
        fsync_dir(Path(root))


# ----------------------------------------------------------------------------- creation
def _temp_name(final: Path, suffix: str) -> Path:
    return final.with_name(f".{final.name}.{secrets.token_hex(4)}.tmp{suffix}")


def _new_temp_file(final: Path) -> Path:
    """Create an empty temporary file beside ``final`` with the umask's permissions."""
    suffix = full_suffix(final)
    for _ in range(100):
        tmp = _temp_name(final, suffix)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(final))


def _new_temp_dir(final: Path) -> Path:
    """Create an empty temporary folder beside ``final`` with the umask's permissions."""
    for _ in range(100):
        tmp = _temp_name(final, "")
        try:
            os.mkdir(tmp, 0o777)
        except FileExistsError:
            continue
        return tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(final))


def _make_parents(folder: Path) -> list[Path]:
    """``mkdir -p`` (umask permissions); returns the folders created, outermost first."""
    missing: list[Path] = []
    p = folder
    while not p.exists():
        missing.append(p)
        if p.parent == p:
            break
        p = p.parent
    created = []
    for d in reversed(missing):
        try:
            os.mkdir(d, 0o777)
            created.append(d)
        except FileExistsError:
            pass
    return created


# ----------------------------------------------------------------------------- prechecks
def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p.parent != p:
        p = p.parent
    return p


def check_writable(path: str | os.PathLike[str], *, folder: bool = False) -> None:
    """Refuse (``InputError``) an output path that cannot be written, before any work is done.

    The path must not be an existing folder (for a file output) or file (for a ``folder``
    output); its folder must exist or be creatable, i.e. the nearest existing ancestor is a
    writable folder.
    """
    p = Path(path)
    if p.exists() or p.is_symlink():
        if folder and not p.is_dir():
            raise InputError(f"{p}: exists and is not a folder; give a new folder for the output")
        if not folder and p.is_dir():
            raise InputError(f"{p}: is a folder; give a file name for the output")
    parent = p.absolute().parent
    anc = _nearest_existing(parent)
    if not anc.is_dir():
        raise InputError(f"{p}: cannot create the output folder ({anc} is not a folder)")
    where = "folder" if anc == parent else "nearest existing folder"
    if not os.access(anc, os.W_OK | os.X_OK):
        raise InputError(f"{p}: cannot write here (the {where} {anc} is not writable)")
    # os.access says yes to root and knows nothing of read-only mounts: try it for real
    probe = anc / f".gcomreg-probe.{secrets.token_hex(4)}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise InputError(f"{p}: cannot write here (the {where} {anc}: {exc.strerror or exc})") from exc
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)


# ----------------------------------------------------------------------------- transactions
@dataclass
class _Staged:
    tmp: Path
    final: Path
    folder: bool
    replace_old: bool = True  # False: an earlier file was replaced without a backup


@dataclass
class OutputTransaction:
    """Outputs staged as finished temporaries, renamed into place together by :meth:`commit`."""

    staged: list[_Staged] = field(default_factory=list)
    created_dirs: list[Path] = field(default_factory=list)

    def stage(self, tmp: Path, final: Path, *, folder: bool = False) -> None:
        # a later write of the same target supersedes the earlier one
        for s in [s for s in self.staged if s.final == final]:
            _remove_temp(s)
            self.staged.remove(s)
        self.staged.append(_Staged(tmp, final, folder))

    def commit(self) -> None:
        """Rename every staged temporary onto its target; on a failure, undo what was done.
        A signal waits until the renames (or their undoing) are done."""
        with critical():
            self._commit()

    def _commit(self) -> None:
        done: list[tuple[_Staged, Path | None]] = []
        try:
            for s in self.staged:
                done.append((s, _commit_one(s)))
        except BaseException:
            for s, backup in reversed(done):
                _undo_one(s, backup)
            self.abort()
            raise
        for s, backup in done:
            if backup is not None:
                if s.folder:
                    shutil.rmtree(backup, ignore_errors=True)
                else:
                    with contextlib.suppress(OSError):
                        backup.unlink()
        for d in {s.final.parent for s in self.staged}:
            fsync_dir(d)
        self.staged.clear()
        self.created_dirs.clear()

    def abort(self) -> None:
        """Remove every staged temporary (and the empty folders made for them)."""
        for s in self.staged:
            _remove_temp(s)
        self.staged.clear()
        for d in reversed(self.created_dirs):
            with contextlib.suppress(OSError):
                d.rmdir()  # only if empty: never removes anything else
        self.created_dirs.clear()


def _remove_temp(s: _Staged) -> None:
    if s.folder:
        shutil.rmtree(s.tmp, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            s.tmp.unlink()


def _commit_one(s: _Staged) -> Path | None:
    """Rename ``s.tmp`` onto ``s.final``; return the backup of what was there (or None)."""
    if s.folder:
        if s.final.exists():
            old = _temp_name(s.final, ".old")
            os.replace(s.final, old)
            try:
                os.replace(s.tmp, s.final)
            except BaseException:
                os.replace(old, s.final)
                raise
            return old
        os.replace(s.tmp, s.final)
        return None
    backup: Path | None = None
    if s.final.is_file() and not s.final.is_symlink():
        backup = _temp_name(s.final, ".old")
        try:
            os.link(s.final, backup)  # the target stays in place until the rename below
        except OSError:
            backup = None  # no hard links here: the rename is still atomic per file
            s.replace_old = False  # and an undo must not delete the only copy left
    os.replace(s.tmp, s.final)
    return backup


def _undo_one(s: _Staged, backup: Path | None) -> None:
    with contextlib.suppress(OSError):
        if backup is not None:
            if s.folder:
                shutil.rmtree(s.final, ignore_errors=True)  # the new folder we just put there
            os.replace(backup, s.final)
        elif not s.replace_old:
            pass  # the earlier file could not be backed up: keep the new one rather than none
        elif s.folder:
            shutil.rmtree(s.final, ignore_errors=True)
        else:
            s.final.unlink()


_CURRENT: contextvars.ContextVar[OutputTransaction | None] = contextvars.ContextVar(
    "gcomreg_output_transaction", default=None
)


@contextlib.contextmanager
def output_transaction(
    files: Iterable[str | os.PathLike[str] | None] = (),
    *,
    folders: Iterable[str | os.PathLike[str] | None] = (),
) -> Iterator[OutputTransaction]:
    """Make a command's outputs all-or-nothing, and check them before the work starts.

    ``files`` / ``folders`` are the outputs the block will write (``None`` and ``-``, standard
    output, are skipped); each is checked with :func:`check_writable` on entry. Every
    :func:`atomic_path` / :func:`atomic_folder` inside the block (in this thread) stages its
    finished temporary instead of renaming it; on a normal exit all are renamed into place,
    on an exception none is and the temporaries are removed. Nested transactions join the
    outermost one.
    """
    for f in files:
        if f is not None and str(f) != "-":
            check_writable(f)
    for d in folders:
        if d is not None:
            check_writable(d, folder=True)
    outer = _CURRENT.get()
    if outer is not None:
        yield outer
        return
    tx = OutputTransaction()
    token = _CURRENT.set(tx)
    try:
        yield tx
    except BaseException:
        _CURRENT.reset(token)
        tx.abort()
        raise
    _CURRENT.reset(token)
    tx.commit()


def _begin(path: str | os.PathLike[str]) -> tuple[Path, OutputTransaction | None]:
    """The final path and the running transaction, if any; missing parent folders are made
    (and left to the transaction, which removes them again on a rollback)."""
    final = Path(path)
    tx = _CURRENT.get()
    created = _make_parents(final.parent)
    if tx is not None:
        tx.created_dirs.extend(created)
    return final, tx


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffixes); on success it becomes ``path``.

    The temporary is created with the permissions a plain ``open()`` gives (0666 less the
    umask), synced to disk before the rename, and the folder synced after it. Inside an
    :func:`output_transaction` the rename waits for the transaction's commit. On an exception
    the temporary file is removed and ``path`` is untouched.
    """
    tmp: Path | None = None
    try:
        with critical():  # a signal cannot fall between making the temporary and knowing it
            final, tx = _begin(path)
            tmp = _new_temp_file(final)
        yield tmp
        fsync_file(tmp)
        with critical():
            if tx is not None:
                tx.stage(tmp, final)
            else:
                os.replace(tmp, final)
                fsync_dir(final.parent)
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_folder(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a new temporary folder beside ``path``; on success it replaces ``path``.

    Whether an existing ``path`` may be replaced is the caller's decision (DICOM output checks
    that the folder is gcomreg's own earlier output, :mod:`gcomreg.io.dicom.common`). The
    folder gets umask permissions; its files are synced before the rename.
    """
    tmp: Path | None = None
    try:
        with critical():
            final, tx = _begin(path)
            tmp = _new_temp_dir(final)
        yield tmp
        _fsync_tree(tmp)
        with critical():  # the old folder is moved aside, the new one in, the old one removed
            s = _Staged(tmp, final, folder=True)
            if tx is not None:
                tx.stage(tmp, final, folder=True)
            else:
                backup = _commit_one(s)
                if backup is not None:
                    shutil.rmtree(backup, ignore_errors=True)
                fsync_dir(final.parent)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically. Characters that stand for undecodable bytes
    of a file name (Python's surrogate escapes, e.g. a Latin-1 ``ü`` on a UTF-8 system) are
    written as those very bytes, so the text names the file as the file system does."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(text.encode("utf-8", "surrogateescape"))
