"""The dependency graph of a planned run: edges from declared files, cycles, order.

Ordering and cycle detection are :class:`graphlib.TopologicalSorter` (standard library); this
module adds gcomreg's two conventions on top: ties are broken by file order, and a cycle is
named waiter first, from its first step in the file.

An input that is another step's output (or lies inside an output folder) makes an edge
from the producer to the consumer; ``after:`` adds edges without files. Pure functions
over step ids and paths: nothing here touches the file system.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from graphlib import CycleError, TopologicalSorter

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


def _sorter(deps: Mapping[str, frozenset[str] | set[str]], order: Sequence[str]) -> TopologicalSorter[str]:
    """``graphlib``'s sorter over the steps, added in file order (which its cycle search follows)."""
    sorter: TopologicalSorter[str] = TopologicalSorter()
    rank = {s: i for i, s in enumerate(order)}
    for s in order:
        sorter.add(s, *sorted(deps[s], key=rank.__getitem__))
    return sorter


def find_cycle(deps: Mapping[str, frozenset[str] | set[str]], order: Sequence[str]) -> list[str] | None:
    """One dependency cycle as ``[a, b, ..., a]`` (a waits for b ...), starting at the cycle's
    first step in ``order`` (file order), or None."""
    try:
        _sorter(deps, order).prepare()
    except CycleError as e:
        # graphlib lists each node before the one that waits for it; we name the waiter first.
        ring = list(reversed(e.args[1]))[:-1]
        rank = {s: i for i, s in enumerate(order)}
        k = min(range(len(ring)), key=lambda i: rank[ring[i]])
        ring = ring[k:] + ring[:k]
        return [*ring, ring[0]]
    return None


def topological_order(deps: Mapping[str, frozenset[str] | set[str]], order: Sequence[str]) -> list[str]:
    """Steps with every dependency first; ties keep the order of ``order`` (file order).

    ``graphlib.TopologicalSorter`` tells which steps are ready; of those, the first in file
    order goes next. Raises ``ValueError`` if there is a cycle (use :func:`find_cycle` to name it).
    """
    rank = {s: i for i, s in enumerate(order)}
    sorter = _sorter(deps, order)
    try:
        sorter.prepare()
    except CycleError as e:
        raise ValueError("the steps depend on each other in a cycle") from e
    ready = [rank[s] for s in sorter.get_ready()]
    heapq.heapify(ready)
    out: list[str] = []
    while ready:
        s = order[heapq.heappop(ready)]
        out.append(s)
        sorter.done(s)
        for t in sorter.get_ready():
            heapq.heappush(ready, rank[t])
    return out
