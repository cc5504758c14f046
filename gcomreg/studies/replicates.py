"""Report pieces over noise replicates: labelled inputs, mean ± SD tables, paired comparisons,
claims (Markdown and JSON-friendly records; no file I/O).

Every function takes flat records (the dicts results.json holds: one per estimate, image or
sum and replicate) and **group-by keys**, so a study with one more dimension (``mu``, say)
passes one more key and the tables grow a column. Statistics come from
:mod:`gcomreg.studies.stats`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from gcomreg.studies.stats import PairedComparison, Summary, group_by, holm, paired_by, summarize

__all__ = [
    "ALPHA",
    "COMPARISON_NOTE",
    "VERDICTS",
    "Claim",
    "ClaimTest",
    "Column",
    "Component",
    "Measure",
    "brief",
    "claim_test",
    "claims_markdown",
    "comparison_table",
    "decide",
    "labelled",
    "pivot_table",
    "replicate_note",
    "stats_table",
    "verdict_rule",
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
    ± its SD, the Hodges–Lehmann estimate of a − b with its exact 95 % interval, wins of ``a``
    out of N, the two-sided Wilcoxon signed-rank p and that p Holm-adjusted over the table's
    testable rows (those with at least two non-zero differences; one family per table). Returns
    the Markdown table and the comparisons as records (``{by keys..., "a", "b", "measure",
    "key", n, mean_difference, sd_difference, wins, ties, losses, p_value, p_less, p_greater,
    min_p, hodges_lehmann, p_holm}``; ``p_holm`` ``None`` for an untestable row)."""
    keys = [k for _, k in by]
    lab = label or (lambda key, v: str(v))
    name = title or str
    found: dict[tuple[Any, ...], list[tuple[Any, Any, str, str, PairedComparison]]] = {}
    for a, b in pairs:
        for mtitle, value in measures:
            got = paired_by(records, keys=keys, contrast=contrast, a=a, b=b, value=cast(Any, value))
            for group, c in got.items():
                found.setdefault(group, []).append((a, b, mtitle, value if isinstance(value, str) else mtitle, c))
    flat = [(group, item) for group, items in found.items() for item in items]
    testable = [i for i, (_, item) in enumerate(flat) if item[4].min_p < 1.0]
    adjusted = dict(zip(testable, holm([flat[i][1][4].p_value for i in testable]), strict=True))
    rows, out = [], []
    for i, (group, (a, b, mtitle, key, c)) in enumerate(flat):
        sd = "" if c.n < 2 else f" ± {c.sd_difference:.{digits}g}"
        ph = adjusted.get(i)
        rows.append(
            [
                *[lab(k, v) for k, v in zip(keys, group, strict=True)],
                f"{name(a)} − {name(b)}",
                mtitle,
                f"{c.mean_difference:.{digits}g}{sd}",
                c.interval_text(digits=digits) if c.n > 1 else "–",
                f"{c.wins}/{c.n}",
                f"{c.p_value:.2g}",
                "–" if ph is None else f"{ph:.2g}",
            ]
        )
        out.append(
            {
                **dict(zip(keys, group, strict=True)),
                "a": a,
                "b": b,
                "measure": mtitle,
                "key": key,
                **c.as_dict(),
                "p_holm": ph,
            }
        )
    header = [t for t, _ in by] + [
        "comparison",
        "measure",
        "mean difference ± SD",
        "Hodges–Lehmann (exact CI)",
        "wins of the first",
        "Wilcoxon p",
        "Holm p (this table)",
    ]
    return _md(header, rows), out


COMPARISON_NOTE = (
    "Mean of the paired differences (first − second) ± their SD; the Hodges–Lehmann estimate of "
    "the difference (the median of the Walsh averages) with its exact distribution-free interval "
    "for 95 % asked (the shifts the signed-rank test does not reject; the cell gives the confidence "
    "it achieves: 95.2 % with 20 pairs; with 5 pairs at most 93.8 %, the range of the differences); the "
    'replicates in which the first is lower ("wins"); the two-sided Wilcoxon signed-rank p (zero '
    "differences dropped) and that p Holm-adjusted over the rows of the table that can be tested."
)

#: The family-wise level of a study's claims: Holm's adjustment across the claims of one study.
ALPHA = 0.05
#: The verdicts a claim can get.
VERDICTS = ("confirmed", "refuted", "inconclusive")


def verdict_rule(*, alpha: float = ALPHA) -> str:
    """The verdict rule, in words (every report states it above its claims; it does not depend
    on the numbers, and docs/studies.md states it for the runs to come)."""
    return (
        "**Verdict rule** (fixed before the runs; the same for every study and profile). Each claim rests "
        "on paired comparisons over the noise replicates (its *components*: a noise level, a dataset, a "
        "measure), each arranged as *claimed-better − other* (lower is better), with the exact one-sided "
        "Wilcoxon signed-rank ps for a shift below 0 (*for*) and above 0 (*against*). A claim that needs "
        'k of its m components (k = m for "at every level") gets p_for = (m − k + 1) × the k-th smallest '
        "*for* p and p_against = k × the (m − k + 1)-th smallest *against* p (both at most 1; for k = m the "
        "intersection–union test and a Bonferroni bound), and p = min(1, 2 × min(p_for, p_against)). The "
        "ps of a study's claims are Holm-adjusted together. A claim is **confirmed** when its adjusted p "
        f"is below α = {alpha:g} and p_for is the smaller, **refuted** when it is below α and p_against is "
        "the smaller, and **inconclusive** otherwise — also when the replicates cannot reach α at all "
        "(5 pairs: no one-sided p below 1/32). Where a claim also covers the noise-free case (one "
        "deterministic run, no replicates, not tested), a confirmation needs that case to point the "
        "claimed way too, or it is inconclusive. Each component is shown with its Hodges–Lehmann estimate "
        "and its exact interval (95 % asked; the confidence it achieves is given)."
    )


@dataclass(frozen=True)
class Component:
    """One comparison a claim rests on: ``comparison`` of *claimed-better − other* (the claim
    says it is below 0), its ``label`` (``"1M, rotation error"``) and the difference's ``unit``."""

    label: str
    comparison: PairedComparison
    unit: str = ""

    def text(self, *, first: str = "first") -> str:
        """``label: HL estimate (CI), wins, one-sided p`` for the evidence sentence."""
        c = self.comparison
        return (
            f"{self.label}: {c.interval_text(unit=self.unit)}, {first} lower in {c.wins}/{c.n}, "
            f"one-sided p = {c.p_less:.2g}"
        )

    def half_ratio_text(self, *, sep: str = ": ") -> str:
        """``label: ratio (CI), below 0.5 in wins/n, one-sided p`` for a comparison of
        ``log(claimed / other)`` against ``log(0.5)``: the Hodges–Lehmann estimate and interval
        back on the ratio scale (``sep`` between the label and the ratio)."""
        c, hl = self.comparison, self.comparison.interval
        assert hl is not None
        return (
            f"{self.label}{sep}{0.5 * np.exp(hl.estimate):.2g} ({100 * hl.confidence:.3g} % CI "
            f"{0.5 * np.exp(hl.low):.2g} to {0.5 * np.exp(hl.high):.2g}), below 0.5 in {c.wins}/{c.n}, "
            f"one-sided p = {c.p_less:.2g}"
        )

    def as_dict(self) -> dict[str, Any]:
        return {"label": self.label, "unit": self.unit, **self.comparison.as_dict()}


@dataclass(frozen=True)
class ClaimTest:
    """The combined test of a claim over its ``components`` (:func:`verdict_rule`): ``need`` of
    them must hold; ``p_for`` / ``p_against`` the combined one-sided ps, ``p_value`` the claim's
    p before the study's Holm adjustment, ``min_p`` the smallest ``p_value`` these replicates
    could give (every difference one way)."""

    components: tuple[Component, ...]
    need: int
    p_for: float
    p_against: float
    p_value: float
    min_p: float


def claim_test(components: Sequence[Component], *, need: int | None = None) -> ClaimTest:
    """Combine the components of a claim that needs ``need`` of them (default: all)."""
    m = len(components)
    if m == 0:
        raise ValueError("claim_test: a claim needs at least one component")
    k = m if need is None else int(need)
    if not 1 <= k <= m:
        raise ValueError(f"claim_test: need must be in 1..{m}, got {k}")
    p_for_sorted = sorted(c.comparison.p_less for c in components)
    p_against_sorted = sorted(c.comparison.p_greater for c in components)
    p_for = min(1.0, (m - k + 1) * p_for_sorted[k - 1])
    p_against = min(1.0, k * p_against_sorted[m - k])
    floor = sorted(0.5 * c.comparison.min_p for c in components)  # the smallest one-sided p of each
    min_p = min(1.0, 2.0 * min((m - k + 1) * floor[k - 1], k * floor[m - k]))
    return ClaimTest(
        components=tuple(components),
        need=k,
        p_for=p_for,
        p_against=p_against,
        p_value=min(1.0, 2.0 * min(p_for, p_against)),
        min_p=min_p,
    )


@dataclass(frozen=True)
class Claim:
    """One of the paper's qualitative claims, tested on the replicates (:func:`verdict_rule`):
    its ``test``, the ``evidence`` (one sentence), ``numbers`` for results.json, ``p_holm``
    (set by :func:`decide`, Holm across the study's claims), ``alpha`` and ``deterministic``:
    whether the noise-free case points the claimed way (``None`` when the claim has none)."""

    claim: str
    source: str
    test: ClaimTest
    evidence: str
    numbers: dict[str, Any] = field(default_factory=dict)
    p_holm: float | None = None
    alpha: float = ALPHA
    deterministic: bool | None = None

    @property
    def verdict(self) -> str:
        """``confirmed``, ``refuted`` or ``inconclusive`` (:func:`verdict_rule`)."""
        if self.p_holm is None:
            raise ValueError("Claim.verdict: not decided yet (decide() sets the Holm-adjusted p)")
        if self.p_holm >= self.alpha:
            return "inconclusive"
        if self.test.p_for <= self.test.p_against:
            return "confirmed" if self.deterministic is not False else "inconclusive"
        return "refuted"

    def as_dict(self) -> dict[str, Any]:
        """The results.json record."""
        t = self.test
        return {
            "claim": self.claim,
            "source": self.source,
            "verdict": self.verdict,
            "alpha": self.alpha,
            "p_value": t.p_value,
            "p_holm": self.p_holm,
            "p_for": t.p_for,
            "p_against": t.p_against,
            "min_p": t.min_p,
            "need": t.need,
            "components": [c.as_dict() for c in t.components],
            "noise_free_agrees": self.deterministic,
            "evidence": self.evidence,
            "numbers": self.numbers,
        }


def decide(claims: Sequence[Claim]) -> list[Claim]:
    """The claims of one study with their Holm-adjusted ps (one family: the study's claims)."""
    adjusted = holm([c.test.p_value for c in claims])
    return [replace(c, p_holm=p) for c, p in zip(claims, adjusted, strict=True)]


def claims_markdown(claims: Sequence[Claim]) -> str:
    """The claims as a list: each **confirmed** / **refuted** / **inconclusive** with its
    Holm-adjusted p, and its evidence."""
    lines = []
    for c in claims:
        v = c.verdict
        why = f"Holm-adjusted p = {c.p_holm:.2g}"
        if v == "inconclusive" and c.test.min_p >= c.alpha:
            why += f"; the smallest p these replicates allow is {c.test.min_p:.2g}, not below α = {c.alpha:g}"
        if v == "inconclusive" and (c.p_holm or 1.0) < c.alpha:
            why += "; the noise-free case points the other way"
        lines.append(f"* {c.claim} ({c.source}): **{v}** ({why}). {c.evidence}")
    return "\n".join(lines)


def replicate_note(n: int) -> str:
    """What N paired replicates can show (the Wilcoxon test's floor)."""
    floor = 2.0 / 2.0**n
    reach = "; a p below 0.05 is out of reach, so no claim can be confirmed or refuted" if floor >= 0.05 else ""
    return (
        f"With {n} replicate{'s' if n != 1 else ''} the smallest two-sided Wilcoxon p is {floor:.2g} (every "
        f"pair one way){reach}, and wins out of N, the intervals and the spread matter as much as p."
    )


def _md(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
