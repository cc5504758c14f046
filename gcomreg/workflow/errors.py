"""Errors of the workflow engine.

Validation problems are collected as :class:`Issue` objects, each naming the workflow file,
the line and the key (``workflow.yaml:14: steps[3].args.output: ...``), and raised together
as one :class:`WorkflowValidationError` before anything runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from gcomreg.errors import GcomregError

__all__ = ["Issue", "WorkflowError", "WorkflowValidationError"]


class WorkflowError(GcomregError):
    """A workflow that cannot be planned or run, or a run that did not succeed."""


@dataclass(frozen=True)
class Issue:
    """One validation problem: ``where`` is ``file:line: key.path`` (or ``--set KEY``)."""

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}" if self.where else self.message


class WorkflowValidationError(WorkflowError):
    """Every problem found in one validation phase; ``str()`` lists them all, ``; ``-separated."""

    def __init__(self, issues: Sequence[Issue]) -> None:
        self.issues = tuple(issues)
        super().__init__("; ".join(str(i) for i in self.issues))
