"""Errors of the workflow engine.

Validation problems are collected as :class:`Issue` objects, each naming the workflow file,
the line and the key (``workflow.yaml:14: steps[3].args.output: ...``), and raised together
as one :class:`WorkflowValidationError` before anything runs.
"""

from __future__ import annotations

import re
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


#: How many distinct problems the one-line message shows.
SHOWN_ISSUES = 6


def _unexpanded(text: str) -> str:
    """An issue's text without the matrix expansion it came from (``(recon[noise=1M])``)."""
    return re.sub(r" \([\w-]+\[[^\]]*\]\)", "", text)


class WorkflowValidationError(WorkflowError):
    """Every problem found in one validation phase (``issues``).

    ``str()`` is one line: the first few distinct problems (a problem repeated by every
    expansion of a matrix step counts once), ``; ``-separated, and how many more there are.
    """

    def __init__(self, issues: Sequence[Issue]) -> None:
        self.issues = tuple(issues)
        first: dict[str, str] = {}
        for i in self.issues:  # the first occurrence of each problem, with its expansion label
            first.setdefault(_unexpanded(str(i)), str(i))
        distinct = list(first.values())
        text = "; ".join(distinct[:SHOWN_ISSUES])
        if len(distinct) > SHOWN_ISSUES:
            text += f"; and {len(distinct) - SHOWN_ISSUES} more problem(s) (gcomreg run --dry-run lists the steps)"
        super().__init__(text)
