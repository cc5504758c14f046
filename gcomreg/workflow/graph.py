"""The dependency graph of a planned run: edges from declared files, cycles, order.

An input that is another step's output (or lies inside an output folder) makes an edge
from the producer to the consumer; ``after:`` adds edges without files. Pure functions
over step ids and paths: nothing here touches the file system.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = ["Graph", "find_cycle", "producer_of", "topological_order"]


@dataclass(frozen=True)
class Graph:
    """``deps[s]``: the steps ``s`` waits for; ``dependents[s]``: the steps waiting for ``s``."""

    deps: dict[str, frozenset[str]]
    dependents: dict[str, frozenset[str]]

    @classmethod
    def from_deps(cls, deps: Mapping[str, set[str] | frozenset[str]]) -> Graph:
        dependents: dict[str, set[str]] = {s: set() for s in deps}
        for s, ds in deps.items():
            for d in ds:
                dependents[d].add(s)
        return cls(
            deps={s: frozenset(d) for s, d in deps.items()},
            dependents={s: frozenset(d) for s, d in dependents.items()},
        )

    def downstream(self, step: str) -> set[str]:
        """Every step that depends on ``step``, directly or through others."""
        seen: set[str] = set()
        todo = [step]
        while todo:
            for d in self.dependents[todo.pop()]:
                if d not in seen:
                    seen.add(d)
                    todo.append(d)
        return seen


def producer_of(path: str, outputs: Mapping[str, str]) -> str | None:
    """The step whose output is ``path`` or a folder containing it; ``outputs``: path → step."""
    p = path
    while True:
        if p in outputs:
            return outputs[p]
        parent = os.path.dirname(p)
        if parent == p:
            return None
        p = parent


def find_cycle(
    deps: Mapping[str, frozenset[str] | set[str]], order: Sequence[str]
) -> list[str] | None:
    """One dependency cycle as ``[a, b, ..., a]`` (a waits for b ...), or None."""
    rank = {s: i for i, s in enumerate(order)}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(s: str) -> list[str] | None:
        state[s] = 1
        stack.append(s)
        for d in sorted(deps[s], key=rank.__getitem__):
            if state.get(d) == 1:
                return [*stack[stack.index(d) :], d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[s] = 2
        return None

    for s in order:
        if s not in state:
            found = visit(s)
            if found:
                return found
    return None


def topological_order(
    deps: Mapping[str, frozenset[str] | set[str]], order: Sequence[str]
) -> list[str]:
    """Steps with every dependency first; ties keep the order of ``order`` (file order).

    Raises ``ValueError`` if there is a cycle (use :func:`find_cycle` to name it).
    """
    rank = {s: i for i, s in enumerate(order)}
    waiting = {s: len(deps[s]) for s in order}
    dependents: dict[str, list[str]] = {s: [] for s in order}
    for s in order:
        for d in deps[s]:
            dependents[d].append(s)
    ready = [rank[s] for s in order if waiting[s] == 0]
    heapq.heapify(ready)
    out: list[str] = []
    while ready:
        s = order[heapq.heappop(ready)]
        out.append(s)
        for t in dependents[s]:
            waiting[t] -= 1
            if waiting[t] == 0:
                heapq.heappush(ready, rank[t])
    if len(out) != len(order):
        raise ValueError("the steps depend on each other in a cycle")
    return out
