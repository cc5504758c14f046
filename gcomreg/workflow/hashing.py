"""Content hashes for the skipping rules: files, folders, JSON values and the code itself.

* A file's digest is the SHA-256 of its bytes. A folder's digest is the SHA-256 of the sorted
  list of (relative path, file digest) of every file below it, so renaming, adding or editing
  any file changes it.
* :class:`HashCache` remembers digests by ``(path, size, mtime_ns)``: a file whose size and
  modification time (ns) are unchanged is not read again. (A rewrite that keeps both the
  size and the nanosecond mtime would go unnoticed; ``--force`` re-runs regardless.)
* :func:`code_fingerprint` is ``gcomreg.__version__`` plus the digest of every ``.py`` file of
  the installed gcomreg package, so editing any of the code re-runs the steps.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcomreg.io.atomic import atomic_write_text

__all__ = [
    "CodeFingerprint",
    "FileDigest",
    "HashCache",
    "code_fingerprint",
    "file_sha256",
    "json_digest",
    "module_source_digest",
]

_CHUNK = 1 << 20


@dataclass(frozen=True)
class FileDigest:
    """SHA-256 (hex) of a file's bytes, with the size and mtime (ns) it was computed at."""

    sha256: str
    size: int
    mtime_ns: int


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


class HashCache:
    """Digests of files and folders, re-reading a file only when its size or mtime changed.

    ``entries`` maps absolute path text to :class:`FileDigest`; :meth:`new_entries` lists
    those computed since construction (a worker sends them back to the runner's cache).
    """

    def __init__(self, entries: dict[str, FileDigest] | None = None) -> None:
        self.entries: dict[str, FileDigest] = dict(entries or {})
        self._new: dict[str, FileDigest] = {}

    @classmethod
    def load(cls, path: Path) -> HashCache:
        """Read a cache file; a missing or unreadable one gives an empty cache."""
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
            entries = {
                k: FileDigest(str(v[0]), int(v[1]), int(v[2])) for k, v in raw["files"].items()
            }
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):
            entries = {}
        return cls(entries)

    def save(self, path: Path, *, prune: bool = False) -> None:
        """Write the cache atomically; ``prune`` first drops entries of files now gone."""
        if prune:
            self.entries = {k: d for k, d in self.entries.items() if os.path.exists(k)}
        files = {k: [d.sha256, d.size, d.mtime_ns] for k, d in sorted(self.entries.items())}
        atomic_write_text(path, json.dumps({"schema": "gcomreg-hashes/1", "files": files}) + "\n")

    def new_entries(self) -> dict[str, FileDigest]:
        return dict(self._new)

    def update(self, entries: dict[str, FileDigest]) -> None:
        self.entries.update(entries)

    def file_digest(self, path: Path) -> str:
        key = str(path)
        st = path.stat()
        known = self.entries.get(key)
        if known is not None and known.size == st.st_size and known.mtime_ns == st.st_mtime_ns:
            return known.sha256
        digest = FileDigest(file_sha256(path), st.st_size, st.st_mtime_ns)
        self.entries[key] = digest
        self._new[key] = digest
        return digest.sha256

    def digest(self, path: str | os.PathLike[str]) -> str | None:
        """Digest of a file (``sha256 hex``) or a folder (``dir:sha256 hex``); None if missing."""
        p = Path(path)
        try:
            if p.is_dir():
                h = hashlib.sha256()
                for f in sorted(q for q in p.rglob("*") if q.is_file()):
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


def module_source_digest(module: str) -> str | None:
    """SHA-256 of the source file of ``module`` when it lives outside gcomreg, else None.

    Python steps in the workflow's own helper modules re-run when those modules change;
    gcomreg's own modules are covered by :func:`code_fingerprint`.
    """
    import importlib.util

    if module == "gcomreg" or module.startswith("gcomreg."):
        return None
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not os.path.isfile(spec.origin):
        return None
    return file_sha256(Path(spec.origin))
