"""Statistics over noise replicates for the study reports (pure numpy/scipy; no file I/O).

A study's results are flat records (dicts), one per estimate, image or sum and per noise
replicate (the ``replicate`` key, an integer from 0). Everything here works on such records by
**group-by keys**, so a report groups by ``("case",)`` today and by ``("mu", "case")`` when a
workflow adds a dimension, without new code:

* :func:`summarize` — mean ± SD (sample SD, ``ddof=1``) and min–max of one group's values;
* :func:`paired` — a paired comparison of two methods over the same replicates: the mean
  paired difference, wins out of N and the two-sided Wilcoxon signed-rank p
  (``scipy.stats.wilcoxon``; zero differences are dropped, as in Wilcoxon's own rule);
* :func:`group_by`, :func:`paired_by` — the same over record lists;
* :func:`spearman` — Spearman's rank correlation (``scipy.stats.spearmanr``) with its p.

Small N: with ``n`` non-zero paired differences the smallest two-sided p the signed-rank test
can give is ``2 / 2**n`` (all differences of one sign): 0.5 for 2 replicates, 0.0625 for 5,
1.9e-6 for 20. :attr:`PairedComparison.min_p` records it, so a report can say when a
replicate count cannot reach a significance level at all.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats as sps

__all__ = [
    "Correlation",
    "PairedComparison",
    "Summary",
    "group_by",
    "paired",
    "paired_by",
    "spearman",
    "summarize",
]

Record = Mapping[str, Any]


def _finite(v: float) -> float | None:
    """``v``, or ``None`` (JSON null) for NaN and ±Inf."""
    return v if math.isfinite(v) else None


def _fmt(v: float, digits: int) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


@dataclass(frozen=True)
class Summary:
    """Mean, sample standard deviation (``ddof=1``; NaN for one value), minimum and maximum
    of ``n`` values (units those of the values)."""

    n: int
    mean: float
    sd: float
    min: float
    max: float

    def text(self, *, digits: int = 3, spread: bool = True) -> str:
        """``mean ± SD (min–max)`` (``mean ± SD`` without ``spread``); a single value as itself."""
        if self.n == 0:
            return "–"
        if self.n == 1:
            return _fmt(self.mean, digits)
        core = f"{_fmt(self.mean, digits)} ± {_fmt(self.sd, digits)}"
        return core + (f" ({_fmt(self.min, digits)}–{_fmt(self.max, digits)})" if spread else "")

    def as_dict(self) -> dict[str, float | int | None]:
        return {
            "n": self.n,
            "mean": _finite(self.mean),
            "sd": _finite(self.sd),
            "min": _finite(self.min),
            "max": _finite(self.max),
        }


def summarize(values: ArrayLike) -> Summary:
    """:class:`Summary` of finite values (NaN and infinities are an error: a failed replicate
    must not vanish silently from the statistics)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(v)):
        raise ValueError("summarize: values must be finite")
    if v.size == 0:
        nan = float("nan")
        return Summary(0, nan, nan, nan, nan)
    sd = float(v.std(ddof=1)) if v.size > 1 else float("nan")
    return Summary(int(v.size), float(v.mean()), sd, float(v.min()), float(v.max()))


@dataclass(frozen=True)
class PairedComparison:
    """``a`` against ``b`` over ``n`` paired replicates, for a measure where lower is better
    (an error, an RMSD). ``mean_difference`` is the mean of ``a − b`` (negative: ``a`` lower
    on average), ``sd_difference`` its sample SD; ``wins`` counts replicates with ``a < b``,
    ``ties`` those with ``a == b``; ``p_value`` is the two-sided Wilcoxon signed-rank p of the
    differences (zeros dropped; 1.0 when every difference is zero); ``min_p`` the smallest p
    the test can give with these ``n − ties`` non-zero differences (``2 / 2**(n − ties)``)."""

    n: int
    mean_difference: float
    sd_difference: float
    wins: int
    ties: int
    p_value: float
    min_p: float

    @property
    def losses(self) -> int:
        return self.n - self.wins - self.ties

    def text(self, *, digits: int = 3) -> str:
        return f"{_fmt(self.mean_difference, digits)} (wins {self.wins}/{self.n}, p = {_fmt(self.p_value, 2)})"

    def as_dict(self) -> dict[str, float | int | None]:
        return {
            "n": self.n,
            "mean_difference": _finite(self.mean_difference),
            "sd_difference": _finite(self.sd_difference),
            "wins": self.wins,
            "ties": self.ties,
            "losses": self.losses,
            "p_value": _finite(self.p_value),
            "min_p": _finite(self.min_p),
        }


def paired(a: ArrayLike, b: ArrayLike) -> PairedComparison:
    """Paired comparison of ``a`` and ``b`` (same length, element ``i`` of both from replicate
    ``i``); lower is better. See :class:`PairedComparison`."""
    x = np.asarray(a, dtype=np.float64).reshape(-1)
    y = np.asarray(b, dtype=np.float64).reshape(-1)
    if x.shape != y.shape:
        raise ValueError(f"paired: {x.size} values against {y.size}")
    if x.size == 0:
        raise ValueError("paired: no pairs")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("paired: values must be finite")
    d = x - y
    nonzero = d[d != 0]
    ties = int(d.size - nonzero.size)
    if nonzero.size == 0:
        p = 1.0
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            method = "exact" if nonzero.size <= 50 else "approx"
            p = float(sps.wilcoxon(nonzero, zero_method="wilcox", alternative="two-sided", method=method).pvalue)
    sd = float(d.std(ddof=1)) if d.size > 1 else float("nan")
    return PairedComparison(
        n=int(d.size),
        mean_difference=float(d.mean()),
        sd_difference=sd,
        wins=int(np.sum(d < 0)),
        ties=ties,
        p_value=min(1.0, p),
        min_p=min(1.0, 2.0 / 2.0**nonzero.size) if nonzero.size else 1.0,
    )


@dataclass(frozen=True)
class Correlation:
    """Spearman's rank correlation ``rho`` of ``n`` pairs and its two-sided p (NaN when a
    variable is constant or ``n < 3``)."""

    n: int
    rho: float
    p_value: float

    def text(self) -> str:
        return f"ρ = {_fmt(self.rho, 2)} (p = {_fmt(self.p_value, 2)}, n = {self.n})"

    def as_dict(self) -> dict[str, float | int | None]:
        return {"n": self.n, "rho": _finite(self.rho), "p_value": _finite(self.p_value)}


def spearman(x: ArrayLike, y: ArrayLike) -> Correlation:
    """Spearman's rho of ``x`` and ``y`` (``scipy.stats.spearmanr``)."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    b = np.asarray(y, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"spearman: {a.size} values against {b.size}")
    nan = float("nan")
    if a.size < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return Correlation(int(a.size), nan, nan)
    r = sps.spearmanr(a, b)
    return Correlation(int(a.size), float(r.statistic), float(r.pvalue))


# --------------------------------------------------------------------------- records
def group_by(records: Iterable[Record], keys: Sequence[str]) -> dict[tuple[Any, ...], list[Record]]:
    """Records grouped by the values of ``keys`` (a tuple per group), groups and records in
    first-seen order. A record without one of the keys is an error."""
    out: dict[tuple[Any, ...], list[Record]] = {}
    for r in records:
        missing = [k for k in keys if k not in r]
        if missing:
            raise KeyError(f"group_by: a record has no {missing} (keys {sorted(r)})")
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def _value(record: Record, value: str | Callable[[Record], float]) -> float:
    return float(value(record) if callable(value) else record[value])


def paired_by(
    records: Iterable[Record],
    *,
    keys: Sequence[str],
    contrast: str,
    a: Any,
    b: Any,
    value: str | Callable[[Record], float],
    pair_on: str = "replicate",
) -> dict[tuple[Any, ...], PairedComparison]:
    """Per group of ``keys``: records with ``contrast == a`` against those with ``contrast ==
    b``, paired on ``pair_on`` (the replicate), compared on ``value`` (a key or a function).
    A group where the two sides do not hold the same replicates, or where one holds a
    replicate twice, is an error (pairs must be exact)."""
    out: dict[tuple[Any, ...], PairedComparison] = {}
    for group, recs in group_by(records, keys).items():
        sides: dict[Any, dict[Any, float]] = {a: {}, b: {}}
        for r in recs:
            side = r[contrast]
            if side not in sides:
                continue
            rep = r[pair_on]
            if rep in sides[side]:
                raise ValueError(f"paired_by: {contrast}={side!r} has {pair_on}={rep!r} twice in group {group}")
            sides[side][rep] = _value(r, value)
        if not sides[a] and not sides[b]:
            continue
        if set(sides[a]) != set(sides[b]):
            raise ValueError(
                f"paired_by: group {group}: {contrast}={a!r} has {pair_on} {sorted(sides[a])}, "
                f"{b!r} has {sorted(sides[b])}"
            )
        reps = sorted(sides[a])
        out[group] = paired([sides[a][k] for k in reps], [sides[b][k] for k in reps])
    return out
