"""The run state in ``OUT/.gcomreg-run/`` and the skipping rule.

``state.json`` (schema ``gcomreg-run-state/1``) records, for every step that finished,
its status, the digest of its invocation, the code fingerprint, and the digests of its
inputs (with their companion files: sidecars, data files) and of its outputs (with every
file the step wrote beside them). It is rewritten atomically after each step, so an interrupted run
loses nothing that finished. A step is **skipped** when its last recorded attempt was
done, with the same invocation digest and code, its inputs have the same digests now, and
every output still exists with the digest recorded; otherwise it runs, and
:func:`decide` says why.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO

from gcomreg.io.atomic import atomic_write_text
from gcomreg.workflow.errors import WorkflowError
from gcomreg.workflow.hashing import HashCache, companions
from gcomreg.workflow.plan import PlannedStep

__all__ = [
    "STATE_SCHEMA",
    "Decision",
    "RunState",
    "StepRecord",
    "decide",
    "input_digests",
    "lock_run_folder",
    "path_key",
]

STATE_SCHEMA = "gcomreg-run-state/1"


def path_key(path: Path, out_dir: Path) -> str:
    """How a path is written in the state: relative (posix) inside ``out_dir``, else absolute."""
    try:
        return path.relative_to(out_dir).as_posix()
    except ValueError:
        return str(path)


@dataclass
class StepRecord:
    """The last finished attempt at a step (``status`` is ``done`` or ``failed``)."""

    status: str
    spec_digest: str
    code: str
    inputs: dict[str, str] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)
    started: float = 0.0
    ended: float = 0.0
    seconds: float = 0.0
    message: str = ""


class RunState:
    """``state.json`` of one output folder: the :class:`StepRecord` of each step id."""

    def __init__(self, path: Path, steps: dict[str, StepRecord] | None = None) -> None:
        self.path = path
        self.steps: dict[str, StepRecord] = dict(steps or {})

    @classmethod
    def load(cls, state_dir: Path) -> RunState:
        """Read ``state_dir/state.json``; a missing or damaged file means nothing is done."""
        path = state_dir / "state.json"
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
            if raw.get("schema") != STATE_SCHEMA:
                return cls(path)
            steps = {k: StepRecord(**v) for k, v in raw["steps"].items()}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return cls(path)
        return cls(path, steps)

    def save(self) -> None:
        data = {
            "schema": STATE_SCHEMA,
            "steps": {k: asdict(v) for k, v in sorted(self.steps.items())},
        }
        atomic_write_text(self.path, json.dumps(data, indent=1) + "\n")


@dataclass(frozen=True)
class Decision:
    """Whether a step runs, why (``reason``), and its input digests now (key → digest)."""

    run: bool
    reason: str
    inputs: dict[str, str]


def input_digests(step: PlannedStep, *, out_dir: Path, cache: HashCache) -> tuple[dict[str, str], list[str]]:
    """Digests of every file ``step`` reads now, and the declared inputs that are missing.

    Each declared input counts with its companions (:func:`gcomreg.workflow.hashing.companions`:
    JSON sidecars, Interfile data files); a folder with every file below it.
    """
    inputs: dict[str, str] = {}
    missing: list[str] = []
    for p in step.input_paths():
        key = path_key(p, out_dir)
        digest = cache.digest(p)
        if digest is None:
            missing.append(key)
            continue
        inputs[key] = digest
        for c in companions(p):
            d = cache.digest(c)
            if d is not None:
                inputs.setdefault(path_key(c, out_dir), d)
    return inputs, missing


def decide(
    step: PlannedStep,
    record: StepRecord | None,
    *,
    out_dir: Path,
    cache: HashCache,
    code: str,
    force: bool,
) -> Decision:
    """Apply the skipping rule to ``step`` given its last ``record`` (see the module doc)."""
    inputs, missing = input_digests(step, out_dir=out_dir, cache=cache)
    if force:
        return Decision(True, "forced (--force)", inputs)
    if missing:
        return Decision(True, f"input missing: {missing[0]}", inputs)
    if record is None:
        return Decision(True, "not run before", inputs)
    if record.status != "done":
        return Decision(True, "the last attempt failed", inputs)
    if record.code != code:
        return Decision(True, f"code changed ({record.code} → {code})", inputs)
    if record.spec_digest != step.spec_digest:
        return Decision(True, "arguments changed", inputs)
    for key, digest in inputs.items():
        if record.inputs.get(key) != digest:
            return Decision(True, f"input changed: {key}", inputs)
    for key in record.inputs:
        if key not in inputs:
            return Decision(True, f"input removed: {key}", inputs)
    declared = {path_key(p, out_dir): p for p in step.output_paths()}
    for key, p in declared.items():
        now = cache.digest(p)
        if now is None:
            return Decision(True, f"output missing: {key}", inputs)
        if record.outputs.get(key) != now:
            return Decision(True, f"output changed: {key}", inputs)
    for key, recorded in record.outputs.items():  # files the step wrote beside its outputs
        if key in declared:
            continue
        now = cache.digest(out_dir / key)
        if now is None:
            return Decision(True, f"output missing: {key}", inputs)
        if now != recorded:
            return Decision(True, f"output changed: {key}", inputs)
    return Decision(False, "up to date", inputs)


@contextlib.contextmanager
def lock_run_folder(state_dir: Path) -> Iterator[None]:
    """Hold ``state_dir/lock`` for the run, so two runs never share an output folder."""
    state_dir.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no locking
        yield
        return
    handle: IO[str] = open(state_dir / "lock", "w")
    try:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            raise WorkflowError(f"{state_dir.parent}: another gcomreg run is using this output folder") from exc
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        yield
    finally:
        handle.close()
