"""Report pieces over noise replicates: labelled inputs, mean ± SD tables, paired comparisons,
claims (Markdown and JSON-friendly records; no file I/O).

Every function takes flat records (the dicts results.json holds: one per estimate, image or
sum and replicate) and **group-by keys**, so a study with one more dimension (``mu``, say)
passes one more key and the tables grow a column. Statistics come from
:mod:`gcomreg.studies.stats`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, cast

from gcomreg.studies.stats import PairedComparison, Summary, group_by, paired_by, summarize

__all__ = [
    "Claim",
    "Column",
    "Measure",
    "brief",
    "claims_markdown",
    "comparison_table",
    "labelled",
    "pivot_table",
    "replicate_note",
    "stats_table",
]

Record = Mapping[str, Any]
#: A measure: its title (with units) and the record key or a function of the record.
Measure = tuple[str, "str | Callable[[Record], float | None]"]


@dataclass(frozen=True)
class Column:
    """A column of :func:`stats_table`: ``title`` (with units), ``value`` (a record key or a
    function of the record), and whether the cell shows the min–max range besides mean ± SD
    (``spread``; off for poses, on for errors, RMSD and RMSE)."""

    title: str
    value: str | Callable[[Record], float | None]
    spread: bool = True


def brief(title: str, value: str | Callable[[Record], float | None]) -> Column:
    """A column shown as mean ± SD only."""
    return Column(title, value, spread=False)


def labelled(
    paths: Sequence[Path], combos: Sequence[Mapping[str, Any]], **defaults: Any
) -> list[tuple[dict[str, Any], Path]]:
    """The paths of a matrix step's outputs with their matrix combinations (``ctx.input_matrix``),
    missing keys filled from ``defaults`` (e.g. ``replicate=0, noise="nf"`` for a step that runs
    once). A plain step's single path gets ``defaults`` alone."""
    if not combos:
        combos = [{}] * len(paths)
    return [({**defaults, **dict(c)}, Path(p)) for p, c in zip(paths, combos, strict=True)]


def _get(record: Record, value: str | Callable[[Record], float | None]) -> float | None:
    v = value(record) if callable(value) else record.get(value)
    return None if v is None else float(v)


def _summary(records: Sequence[Record], value: str | Callable[[Record], float | None]) -> Summary | None:
    vals = [v for v in (_get(r, value) for r in records) if v is not None]
    return summarize(vals) if vals else None


def stats_table(
    records: Sequence[Record],
    *,
    by: Sequence[tuple[str, str]],
    columns: Sequence[Measure | Column],
    digits: int = 3,
    label: Callable[[str, Any], str] | None = None,
) -> tuple[str, list[dict[str, Any]]]:
    """One row per group of ``by`` (``(title, key)`` pairs), one cell per measure: ``mean ± SD
    (min–max)`` over the group's records (its replicates), and ``n`` (how many). Returns the
    Markdown table and the summaries as records (``{key: value, ..., "measure": title, "n",
    "mean", "sd", "min", "max"}``)."""
    keys = [k for _, k in by]
    lab = label or (lambda key, v: str(v))
    cols = [c if isinstance(c, Column) else Column(c[0], c[1]) for c in columns]
    rows, out = [], []
    for group, recs in group_by(records, keys).items():
        cells = [lab(k, v) for k, v in zip(keys, group, strict=True)]
        cells.append(str(len({r.get("replicate", 0) for r in recs})))
        for col in cols:
            s = _summary(recs, col.value)
            cells.append("–" if s is None else s.text(digits=digits, spread=col.spread))
            if s is not None:
                out.append({**dict(zip(keys, group, strict=True)), "measure": col.title, **s.as_dict()})
        rows.append(cells)
    header = [t for t, _ in by] + ["n"] + [c.title for c in cols]
    return _md(header, rows), out


def pivot_table(
    records: Sequence[Record],
    *,
    by: Sequence[tuple[str, str]],
    across: str,
    values: Sequence[tuple[str, Any]],
    measure: str | Callable[[Record], float | None],
    digits: int = 3,
    label: Callable[[str, Any], str] | None = None,
) -> str:
    """Rows: groups of ``by``; columns: the records with ``across == value`` for each ``(title,
    value)`` of ``values``; cells: ``mean ± SD (min–max)`` of ``measure`` over the replicates."""
    keys = [k for _, k in by]
    lab = label or (lambda key, v: str(v))
    rows = []
    for group, recs in group_by(records, keys).items():
        cells = [lab(k, v) for k, v in zip(keys, group, strict=True)]
        cells.append(str(len({r.get("replicate", 0) for r in recs})))
        for _, v in values:
            s = _summary([r for r in recs if r.get(across) == v], measure)
            cells.append("–" if s is None else s.text(digits=digits))
        rows.append(cells)
    return _md([t for t, _ in by] + ["n"] + [t for t, _ in values], rows)


def comparison_table(
    records: Sequence[Record],
    *,
    by: Sequence[tuple[str, str]],
    contrast: str,
    pairs: Sequence[tuple[Any, Any]],
    measures: Sequence[Measure],
    digits: int = 3,
    label: Callable[[str, Any], str] | None = None,
    title: Callable[[Any], str] | None = None,
) -> tuple[str, list[dict[str, Any]]]:
    """Paired comparisons, per group of ``by``, of each ``(a, b)`` of ``pairs`` (values of
    ``contrast``, e.g. methods) on each measure (lower is better): mean paired difference a − b
    ± its SD, wins of ``a`` out of N, two-sided Wilcoxon signed-rank p. Returns the Markdown
    table and the comparisons as records (``{by keys..., "a", "b", "measure", "key", n,
    mean_difference, sd_difference, wins, ties, losses, p_value, min_p}``)."""
    keys = [k for _, k in by]
    lab = label or (lambda key, v: str(v))
    name = title or str
    found: dict[tuple[Any, ...], list[tuple[Any, Any, str, str, PairedComparison]]] = {}
    for a, b in pairs:
        for mtitle, value in measures:
            got = paired_by(records, keys=keys, contrast=contrast, a=a, b=b, value=cast(Any, value))
            for group, c in got.items():
                found.setdefault(group, []).append((a, b, mtitle, value if isinstance(value, str) else mtitle, c))
    rows, out = [], []
    for group, items in found.items():
        for a, b, mtitle, key, c in items:
            sd = "" if c.n < 2 else f" ± {c.sd_difference:.{digits}g}"
            rows.append(
                [
                    *[lab(k, v) for k, v in zip(keys, group, strict=True)],
                    f"{name(a)} − {name(b)}",
                    mtitle,
                    f"{c.mean_difference:.{digits}g}{sd}",
                    f"{c.wins}/{c.n}",
                    f"{c.p_value:.2g}",
                ]
            )
            out.append(
                {**dict(zip(keys, group, strict=True)), "a": a, "b": b, "measure": mtitle, "key": key, **c.as_dict()}
            )
    header = [t for t, _ in by] + ["comparison", "measure", "mean difference ± SD", "wins of the first", "Wilcoxon p"]
    return _md(header, rows), out


@dataclass(frozen=True)
class Claim:
    """One of the paper's qualitative claims, tested on the replicates: ``holds`` and the
    numbers behind the verdict (``evidence``, one sentence; ``numbers``, for results.json)."""

    claim: str
    source: str
    holds: bool
    evidence: str
    numbers: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The results.json record: every field by name (``numbers`` as it is, not copied)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def claims_markdown(claims: Sequence[Claim]) -> str:
    """The claims as a list: each **holds** / **does not hold**, with its evidence."""
    return "\n".join(
        f"* {c.claim} ({c.source}): **{'holds' if c.holds else 'does not hold'}**. {c.evidence}" for c in claims
    )


def replicate_note(n: int) -> str:
    """What N paired replicates can show (the Wilcoxon test's floor)."""
    floor = 2.0 / 2.0**n
    return (
        f"With {n} replicate{'s' if n != 1 else ''} the smallest two-sided Wilcoxon p is {floor:.2g} (every "
        f"pair one way){'; a p below 0.05 is out of reach' if floor >= 0.05 else ''}, so wins out of N and the "
        "spread matter as much as p."
    )


def _md(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
