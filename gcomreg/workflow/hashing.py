"""Content hashes for the skipping rules: files, folders, JSON values and the code itself.

* A file's digest is the SHA-256 of its bytes. A folder's digest is the SHA-256 of the sorted
  list of (relative path, file digest) of every file below it, so renaming, adding or editing
  any file changes it.
* :func:`companions` names the files read together with an input (a projection's or a label
  image's JSON sidecar, an Interfile header's data file): the skip rule hashes them too.
* :class:`HashCache` remembers digests by ``(path, size, mtime_ns, ctime_ns, inode)``: a
  file whose identity is unchanged is not read again, unless it was modified within
  :data:`RACY_NS` of being hashed (coarse file-system clocks). ``ctime`` cannot be set back
  by a program, so a rewrite that restores size and mtime is still seen.
* :func:`code_fingerprint` is ``gcomreg.__version__`` plus the digest of every ``.py`` file of
  the installed gcomreg package, so editing any of the code re-runs the steps.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcomreg.io.atomic import atomic_write_text, full_suffix

__all__ = [
    "CodeFingerprint",
    "FileDigest",
    "HashCache",
    "code_fingerprint",
    "companions",
    "file_sha256",
    "json_digest",
    "module_source_digest",
]

_CHUNK = 1 << 20
HASHES_SCHEMA = "gcomreg-hashes/2"


#: A cached digest is trusted only for a file last modified at least this long before it was
#: hashed: a file rewritten within the time-stamp granularity of its file system (up to 2 s
#: on FAT, 1 s on some NFS servers) could otherwise keep size and mtime ("racily clean").
RACY_NS = 2_000_000_000

#: Extensions of files read together with a same-stem main file: JSON sidecars (projection
#: geometry, label tables), Interfile / Analyze / MetaImage data files beside their header.
COMPANION_EXTENSIONS = (".json", ".a00", ".s", ".v", ".i33", ".img", ".hdr", ".raw", ".zraw")
#: Header formats that name their data file inside: Interfile and MetaImage.
_HEADER_EXTENSIONS = (".h00", ".h33", ".hs", ".hv", ".mhd")
_DATA_FILE_KEY = re.compile(
    r"^\s*!?\s*(?:name\s+of\s+data\s+file\s*:=|ElementDataFile\s*=)\s*(.+?)\s*$",
    re.IGNORECASE | re.MULTILINE,
)
_HEADER_BYTES = 1 << 16


@dataclass(frozen=True)
class FileDigest:
    """SHA-256 (hex) of a file's bytes, with the file's identity when it was computed.

    ``size``, ``mtime_ns``, ``ctime_ns`` and ``ino`` are the file's ``stat`` then;
    ``hashed_ns`` is the wall-clock time (ns) of the hashing (see :data:`RACY_NS`).
    """

    sha256: str
    size: int
    mtime_ns: int
    ctime_ns: int = 0
    ino: int = 0
    hashed_ns: int = 0

    def matches(self, st: os.stat_result) -> bool:
        """Is this digest still valid for a file whose ``stat`` is ``st``?"""
        return (
            self.size == st.st_size
            and self.mtime_ns == st.st_mtime_ns
            and self.ctime_ns == st.st_ctime_ns
            and self.ino == st.st_ino
            and st.st_mtime_ns < self.hashed_ns - RACY_NS
        )


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _stem(name: str) -> str:
    suffix = full_suffix(Path(name))
    return name[: len(name) - len(suffix)] if suffix and suffix != name else name


def companions(path: str | os.PathLike[str]) -> list[Path]:
    """Files read together with the file ``path``: what the skip rule hashes beside it.

    * same-stem siblings with a companion extension (:data:`COMPANION_EXTENSIONS`):
      ``p.nii.gz`` → ``p.json`` (a projection's geometry sidecar, a label image's table),
      ``x.h00`` → ``x.a00``, ``x.hv`` → ``x.v``, ``a.hdr`` ↔ ``a.img``;
    * the data file an Interfile header (``name of data file :=``) or a MetaImage header
      (``ElementDataFile =``) names, relative to the header's folder.

    A folder's companions are its files (every file below it is hashed already); a missing
    file has none. Listing one folder per input keeps this cheap.
    """
    p = Path(path)
    if not p.is_file():
        return []
    found: set[Path] = set()
    stem = _stem(p.name)
    try:
        with os.scandir(p.parent) as entries:
            for e in entries:
                if e.name == p.name or e.name.startswith("."):
                    continue
                if _stem(e.name) == stem and full_suffix(Path(e.name)).lower() in COMPANION_EXTENSIONS:
                    if e.is_file():
                        found.add(Path(e.path))
    except OSError:
        pass
    if full_suffix(p).lower() in _HEADER_EXTENSIONS:
        try:
            with p.open("rb") as f:
                head = f.read(_HEADER_BYTES).decode("latin-1")
        except OSError:
            head = ""
        for m in _DATA_FILE_KEY.finditer(head):
            name = m.group(1).strip().strip('"')
            if not name or name.upper().startswith(("LIST", "LOCAL")):
                continue
            data = Path(os.path.normpath(p.parent / name))
            if data != p and data.is_file():
                found.add(data)
    for extra in _io_companions(p):  # what the format readers themselves say they read
        if extra != p and extra.is_file():
            found.add(extra)
    return sorted(found)


def _io_companions(path: Path) -> list[Path]:
    """``gcomreg.io.interfile.companion_files(path)`` where that reader exists, else []."""
    import importlib

    try:
        fn = importlib.import_module("gcomreg.io.interfile").companion_files
    except (ImportError, AttributeError):
        return []
    try:
        return [Path(os.path.normpath(Path(q))) for q in fn(path)]
    except Exception:  # a header it cannot parse: the step's own read will say so
        return []


class HashCache:
    """Digests of files and folders, re-reading a file only when it may have changed.

    ``entries`` maps absolute path text to :class:`FileDigest`; an entry is used only while
    the file's size, mtime, ctime and inode are those recorded and the file was not modified
    within :data:`RACY_NS` before it was hashed. :meth:`new_entries` lists the entries
    computed since construction (a worker sends them back to the runner's cache).
    """

    def __init__(self, entries: dict[str, FileDigest] | None = None) -> None:
        self.entries: dict[str, FileDigest] = dict(entries or {})
        self._new: dict[str, FileDigest] = {}

    @classmethod
    def load(cls, path: Path) -> HashCache:
        """Read a cache file; a missing, unreadable or older-format one gives an empty cache."""
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
            if raw.get("schema") != HASHES_SCHEMA:
                return cls()
            entries = {k: FileDigest(str(v[0]), *(int(x) for x in v[1:6])) for k, v in raw["files"].items()}
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):
            entries = {}
        return cls(entries)

    def save(self, path: Path, *, prune: bool = False) -> None:
        """Write the cache atomically; ``prune`` first drops entries of files now gone."""
        if prune:
            self.entries = {k: d for k, d in self.entries.items() if os.path.exists(k)}
        files = {
            k: [d.sha256, d.size, d.mtime_ns, d.ctime_ns, d.ino, d.hashed_ns] for k, d in sorted(self.entries.items())
        }
        atomic_write_text(path, json.dumps({"schema": HASHES_SCHEMA, "files": files}) + "\n")

    def new_entries(self) -> dict[str, FileDigest]:
        return dict(self._new)

    def update(self, entries: dict[str, FileDigest]) -> None:
        self.entries.update(entries)

    def moved(self, old: str, new: Path) -> None:
        """``old`` was renamed to ``new`` (same bytes): keep its digest under the new name."""
        known = self.entries.pop(old, None) or self._new.get(old)
        if known is None:
            return
        try:
            st = new.stat()
        except OSError:
            return
        if st.st_size != known.size or st.st_mtime_ns != known.mtime_ns:
            return
        self.entries[str(new)] = FileDigest(
            known.sha256, st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, known.hashed_ns
        )

    def file_digest(self, path: Path) -> str:
        key = str(path)
        st = path.stat()
        known = self.entries.get(key)
        if known is not None and known.matches(st):
            return known.sha256
        hashed_ns = time.time_ns()
        sha = file_sha256(path)
        after = path.stat()
        if (after.st_size, after.st_mtime_ns) != (st.st_size, st.st_mtime_ns):
            hashed_ns = 0  # changed while being read: never trust this entry
        digest = FileDigest(sha, after.st_size, after.st_mtime_ns, after.st_ctime_ns, after.st_ino, hashed_ns)
        self.entries[key] = digest
        self._new[key] = digest
        return digest.sha256

    def digest(self, path: str | os.PathLike[str]) -> str | None:
        """Digest of a file (``sha256 hex``) or a folder (``dir:sha256 hex``); None if missing.

        A folder's digest covers the relative path and digest of every file below it,
        symbolic links followed (each real folder once), hidden files included.
        """
        p = Path(path)
        try:
            if p.is_dir():
                h = hashlib.sha256()
                for f in _files_below(p):
                    h.update(f.relative_to(p).as_posix().encode())
                    h.update(b"\0")
                    h.update(self.file_digest(f).encode())
                    h.update(b"\n")
                return "dir:" + h.hexdigest()
            if p.is_file():
                return self.file_digest(p)
        except OSError:
            return None
        return None


def _files_below(folder: Path) -> list[Path]:
    """Every file below ``folder`` (links followed, each real folder visited once), sorted."""
    out: list[Path] = []
    seen: set[str] = set()
    for root, dirs, files in os.walk(folder, followlinks=True):
        real = os.path.realpath(root)
        if real in seen:
            dirs[:] = []
            continue
        seen.add(real)
        for name in files:
            f = Path(root) / name
            if f.is_file():
                out.append(f)
    return sorted(out)


def json_digest(value: Any) -> str:
    """SHA-256 of the canonical JSON of ``value`` (sorted keys, no spaces)."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class CodeFingerprint:
    """The code a step ran with: gcomreg's version and the digest of its source files."""

    version: str
    source_sha256: str

    @property
    def text(self) -> str:
        return f"{self.version}+{self.source_sha256[:16]}"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> CodeFingerprint:
    """gcomreg's version and the SHA-256 over its package's ``.py`` files (path and bytes)."""
    import gcomreg

    root = Path(gcomreg.__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        if "__pycache__" in f.parts:
            continue
        h.update(f.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(f.read_bytes())
    return CodeFingerprint(version=gcomreg.__version__, source_sha256=h.hexdigest())


def locate_module(module: str) -> str | None:
    """The source file of ``module`` (dotted name), found on ``sys.path`` without importing.

    Unlike :func:`importlib.util.find_spec`, which imports every parent package (running
    its ``__init__``), this asks the path finder one level at a time. Returns None for a
    module without a ``.py`` file (built in, compiled); raises ``ModuleNotFoundError``.
    """
    import importlib.machinery
    import sys

    if module in sys.builtin_module_names:
        return None
    search: list[str] | None = None
    spec = None
    parts = module.split(".")
    for i in range(len(parts)):
        name = ".".join(parts[: i + 1])
        spec = importlib.machinery.PathFinder.find_spec(name, search)
        if spec is None and i == 0:
            # A package imported already (gcomreg itself, in the runner) or found by another
            # finder on sys.meta_path (an editable install's): a top-level lookup imports nothing.
            loaded = sys.modules.get(name)
            spec = getattr(loaded, "__spec__", None) if loaded is not None else None
            for finder in sys.meta_path if spec is None else ():
                if finder is importlib.machinery.PathFinder or not hasattr(finder, "find_spec"):
                    continue
                try:
                    spec = finder.find_spec(name, None)
                except Exception:  # a third-party finder; treat as not found
                    spec = None
                if spec is not None:
                    break
        if spec is None:
            raise ModuleNotFoundError(f"no module named '{name}' on the search path")
        if i < len(parts) - 1:
            if spec.submodule_search_locations is None:
                raise ModuleNotFoundError(f"'{name}' is not a package")
            search = list(spec.submodule_search_locations)
    assert spec is not None
    origin = spec.origin
    if not origin or not origin.endswith(".py") or not os.path.isfile(origin):
        return None
    return origin


def defines_name(source_file: str, name: str) -> bool | None:
    """Does the module in ``source_file`` bind ``name`` at top level? Parsed, never run.

    True for a ``def``, ``class``, assignment or import of that name; None when it cannot be
    told (a ``from x import *``, a syntax error: the import in the worker will tell).
    """
    try:
        st = os.stat(source_file)
    except OSError:
        return None
    return _defines_name(source_file, st.st_mtime_ns, st.st_size, name)


@functools.lru_cache(maxsize=256)
def _defines_name(source_file: str, mtime_ns: int, size: int, name: str) -> bool | None:
    import ast

    try:
        tree = ast.parse(Path(source_file).read_bytes(), filename=source_file)
    except (OSError, SyntaxError, ValueError, RecursionError, MemoryError):
        return None
    unknown = False
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            if node.name == name:
                return True
        elif isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if any(isinstance(n, ast.Name) and n.id == name for n in ast.walk(t)):
                    return True
        elif isinstance(node, ast.Import | ast.ImportFrom):
            for alias in node.names:
                if alias.name == "*":
                    unknown = True
                elif (alias.asname or alias.name.split(".")[0]) == name:
                    return True
        elif isinstance(node, ast.If | ast.Try | ast.With):
            unknown = True  # conditional definitions: leave it to the import
    return None if unknown else False


def module_source_digest(module: str) -> str | None:
    """SHA-256 of the source file of ``module`` when it lives outside gcomreg, else None.

    Python steps in the workflow's own helper modules re-run when those modules change;
    gcomreg's own modules are covered by :func:`code_fingerprint`. Nothing is imported.
    """
    if module == "gcomreg" or module.startswith("gcomreg."):
        return None
    try:
        origin = locate_module(module)
    except (ModuleNotFoundError, ValueError, ImportError):
        return None
    if origin is None:
        return None
    return file_sha256(Path(origin))
