"""Statistics over noise replicates for the study reports (pure numpy/scipy; no file I/O).

A study's results are flat records (dicts), one per estimate, image or sum and per noise
replicate (the ``replicate`` key, an integer from 0). Everything here works on such records by
**group-by keys**, so a report groups by ``("case",)`` today and by ``("mu", "case")`` when a
workflow adds a dimension, without new code:

* :func:`summarize` — mean ± SD (sample SD, ``ddof=1``) and min–max of one group's values;
* :func:`paired` — a paired comparison of two methods over the same replicates: the mean
  paired difference, wins out of N, the Wilcoxon signed-rank p (two-sided and both one-sided;
  ``scipy.stats.wilcoxon``; zero differences are dropped, as in Wilcoxon's own rule) and the
  Hodges–Lehmann estimate of the difference with its exact confidence interval
  (:func:`hodges_lehmann`);
* :func:`hodges_lehmann` — the median of the Walsh averages of paired differences and the
  distribution-free interval that inverts the signed-rank test (exact null distribution);
* :func:`holm` — Holm's step-down adjustment of a family of p-values;
* :func:`cluster_bootstrap_mean` — a percentile bootstrap of a pooled mean that resamples whole
  clusters (the segments of one acquisition, the frames of one series), not single values;
* :func:`group_by`, :func:`paired_by` — the same over record lists;
* :func:`spearman` — Spearman's rank correlation (``scipy.stats.spearmanr``) with its p.

**Why Hodges–Lehmann and not a bootstrap for paired differences.** The interval is the set of
shifts the signed-rank test does not reject, so it agrees with the p the reports give (an
interval that excludes 0 at the level it achieves goes with a p at or below that level); it is
distribution-free and exact at every n (a percentile bootstrap of the mean undercovers at 5–20
pairs, and the studies' differences are heavy-tailed: one GCOM replicate 63° off among errors
of 1–15°). Its confidence is the one the exact distribution can reach: with 5 pairs at most
0.9375 (the interval is then the range of the differences), with 20 pairs 0.952 for 0.95 asked.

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
from numpy.typing import ArrayLike, NDArray
from scipy import stats as sps

__all__ = [
    "ClusterInterval",
    "Correlation",
    "PairedComparison",
    "ShiftInterval",
    "Summary",
    "cluster_bootstrap_mean",
    "group_by",
    "hodges_lehmann",
    "holm",
    "paired",
    "paired_by",
    "signed_rank_cdf",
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


#: Above this many differences the signed-rank quantiles come from the normal approximation
#: (the exact distribution costs O(n³)); the studies have at most a few dozen.
EXACT_MAX_N = 400


def signed_rank_cdf(n: int) -> NDArray[np.float64]:
    """``P(V ≤ v)`` for ``v = 0 … n(n+1)/2``: the exact null distribution of the Wilcoxon
    signed-rank sum ``V`` of ``n`` differences without ties (every sign pattern equally likely;
    the generating function ``∏ₖ (1 + xᵏ) / 2``)."""
    if n < 0:
        raise ValueError("signed_rank_cdf: n must be >= 0")
    m = n * (n + 1) // 2
    prob = np.zeros(m + 1, dtype=np.float64)
    prob[0] = 1.0
    for k in range(1, n + 1):
        shifted = np.zeros_like(prob)
        shifted[k:] = prob[:-k]
        prob = 0.5 * (prob + shifted)
    return np.minimum(np.cumsum(prob), 1.0)


@dataclass(frozen=True)
class ShiftInterval:
    """The Hodges–Lehmann estimate of the centre of ``n`` paired differences (the median of
    their ``M = n(n+1)/2`` Walsh averages ``(dᵢ + dⱼ)/2, i ≤ j``) and its distribution-free
    confidence interval ``low``–``high``: the Walsh averages of order ``q`` and ``M + 1 − q``,
    the set of shifts ``θ`` at which the two-sided signed-rank test of ``d − θ`` does not reject
    (Hollander & Wolfe, *Nonparametric Statistical Methods*, sec. 3.3). ``confidence`` is what
    the interval achieves, ``1 − 2·P(V ≤ q − 1)``; with too few pairs for ``requested`` it is
    the widest interval (``q = 1``, the range) and less than asked. ``method``: ``"exact"`` (the
    exact null distribution) or ``"normal"`` (its normal approximation, above
    :data:`EXACT_MAX_N`). Units those of the differences; zero differences are kept (they are
    Walsh averages like any other)."""

    n: int
    estimate: float
    low: float
    high: float
    confidence: float
    requested: float
    method: str

    def text(self, *, digits: int = 3, unit: str = "") -> str:
        """``est unit (C % CI low to high)``, ``C`` the confidence the interval achieves."""
        if self.n == 0:
            return "–"
        u = f" {unit}" if unit else ""
        return (
            f"{_fmt(self.estimate, digits)}{u} ({100 * self.confidence:.3g} % CI {_fmt(self.low, digits)} to "
            f"{_fmt(self.high, digits)})"
        )

    def as_dict(self) -> dict[str, float | int | str | None]:
        return {
            "n": self.n,
            "estimate": _finite(self.estimate),
            "low": _finite(self.low),
            "high": _finite(self.high),
            "confidence": _finite(self.confidence),
            "requested_confidence": self.requested,
            "interval_method": self.method,
        }


def hodges_lehmann(differences: ArrayLike, *, confidence: float = 0.95) -> ShiftInterval:
    """:class:`ShiftInterval` of paired differences (finite values; ``confidence`` in (0, 1))."""
    d = np.asarray(differences, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(d)):
        raise ValueError("hodges_lehmann: differences must be finite")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"hodges_lehmann: confidence must be in (0, 1), got {confidence}")
    n = int(d.size)
    if n == 0:
        nan = float("nan")
        return ShiftInterval(0, nan, nan, nan, nan, confidence, "exact")
    i, j = np.triu_indices(n)
    walsh = np.sort(0.5 * (d[i] + d[j]))
    m = walsh.size
    half_alpha = 0.5 * (1.0 - confidence)
    if n <= EXACT_MAX_N:
        cdf = signed_rank_cdf(n)
        # q: the smallest v with P(V ≤ v) ≥ α/2 (R's qsignrank); at least 1 (the range).
        q = max(1, int(np.searchsorted(cdf, half_alpha * (1.0 - 1e-12), side="left")))
        achieved = 1.0 - 2.0 * float(cdf[q - 1])
        method = "exact"
    else:
        mean = m / 2.0
        sd = math.sqrt(n * (n + 1) * (2 * n + 1) / 24.0)
        # the smallest v with Φ((v + ½ − mean) / sd) ≥ α/2 (continuity-corrected)
        q = max(1, math.ceil(mean + float(sps.norm.ppf(half_alpha)) * sd - 0.5))
        achieved = 1.0 - 2.0 * float(sps.norm.cdf((q - 0.5 - mean) / sd))
        method = "normal"
    q = min(q, (m + 1) // 2)
    return ShiftInterval(
        n=n,
        estimate=float(np.median(walsh)),
        low=float(walsh[q - 1]),
        high=float(walsh[m - q]),
        confidence=max(0.0, achieved),
        requested=confidence,
        method=method,
    )


def holm(p_values: ArrayLike) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (Holm 1979), in the order given:
    the ``k``-th smallest becomes ``max over j ≤ k of min(1, (m − j + 1)·p₍ⱼ₎)``. Rejecting where
    the adjusted p is below α controls the family-wise error rate at α."""
    p = np.asarray(p_values, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > 1):
        raise ValueError("holm: p-values must be finite and in [0, 1]")
    m = p.size
    if m == 0:
        return []
    order = np.argsort(p, kind="stable")
    adj = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adj
    return [float(v) for v in out]


@dataclass(frozen=True)
class PairedComparison:
    """``a`` against ``b`` over ``n`` paired replicates, for a measure where lower is better
    (an error, an RMSD). ``mean_difference`` is the mean of ``a − b`` (negative: ``a`` lower
    on average), ``sd_difference`` its sample SD; ``wins`` counts replicates with ``a < b``,
    ``ties`` those with ``a == b``; ``p_value`` is the two-sided Wilcoxon signed-rank p of the
    differences (zeros dropped; 1.0 when every difference is zero), ``p_less`` / ``p_greater``
    the one-sided ps for ``a − b`` shifted below / above 0 (``p_value`` is twice the smaller,
    at most 1); ``min_p`` the smallest two-sided p the test can give with these ``n − ties``
    non-zero differences (``2 / 2**(n − ties)``); ``interval`` the Hodges–Lehmann estimate of
    ``a − b`` with its exact confidence interval (:func:`hodges_lehmann`)."""

    n: int
    mean_difference: float
    sd_difference: float
    wins: int
    ties: int
    p_value: float
    min_p: float
    p_less: float = 1.0
    p_greater: float = 1.0
    interval: ShiftInterval | None = None

    @property
    def losses(self) -> int:
        return self.n - self.wins - self.ties

    def text(self, *, digits: int = 3) -> str:
        return f"{_fmt(self.mean_difference, digits)} (wins {self.wins}/{self.n}, p = {_fmt(self.p_value, 2)})"

    def interval_text(self, *, digits: int = 3, unit: str = "") -> str:
        """The Hodges–Lehmann estimate and its interval (:meth:`ShiftInterval.text`), or ``–``."""
        return "–" if self.interval is None else self.interval.text(digits=digits, unit=unit)

    def as_dict(self) -> dict[str, Any]:
        hl = self.interval
        return {
            "n": self.n,
            "mean_difference": _finite(self.mean_difference),
            "sd_difference": _finite(self.sd_difference),
            "wins": self.wins,
            "ties": self.ties,
            "losses": self.losses,
            "p_value": _finite(self.p_value),
            "p_less": _finite(self.p_less),
            "p_greater": _finite(self.p_greater),
            "min_p": _finite(self.min_p),
            "hodges_lehmann": None if hl is None else hl.as_dict(),
        }


def _signed_rank_p(nonzero: NDArray[np.float64], alternative: str) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        method = "exact" if nonzero.size <= 50 else "approx"
        res = sps.wilcoxon(nonzero, zero_method="wilcox", alternative=alternative, method=method)
    return min(1.0, float(res.pvalue))


def paired(a: ArrayLike, b: ArrayLike, *, confidence: float = 0.95) -> PairedComparison:
    """Paired comparison of ``a`` and ``b`` (same length, element ``i`` of both from replicate
    ``i``); lower is better. See :class:`PairedComparison`; ``confidence`` is the Hodges–Lehmann
    interval's."""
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
        p = p_less = p_greater = 1.0
    else:
        p = _signed_rank_p(nonzero, "two-sided")
        p_less = _signed_rank_p(nonzero, "less")
        p_greater = _signed_rank_p(nonzero, "greater")
    sd = float(d.std(ddof=1)) if d.size > 1 else float("nan")
    return PairedComparison(
        n=int(d.size),
        mean_difference=float(d.mean()),
        sd_difference=sd,
        wins=int(np.sum(d < 0)),
        ties=ties,
        p_value=p,
        min_p=min(1.0, 2.0 / 2.0**nonzero.size) if nonzero.size else 1.0,
        p_less=p_less,
        p_greater=p_greater,
        interval=hodges_lehmann(d, confidence=confidence),
    )


@dataclass(frozen=True)
class ClusterInterval:
    """A pooled mean of ``n_values`` values in ``n_clusters`` clusters and its percentile
    bootstrap interval ``low``–``high`` at ``confidence``, from ``resamples`` resamples of whole
    clusters (with replacement; each resample pools the values of the clusters it drew).
    ``seed``: the generator's seed, so the interval is reproducible."""

    n_values: int
    n_clusters: int
    estimate: float
    low: float
    high: float
    confidence: float
    resamples: int
    seed: int

    def text(self, *, digits: int = 3) -> str:
        if self.n_values == 0:
            return "–"
        return f"{_fmt(self.estimate, digits)} ({_fmt(self.low, digits)} to {_fmt(self.high, digits)})"

    def as_dict(self) -> dict[str, Any]:
        return {
            "n_values": self.n_values,
            "n_clusters": self.n_clusters,
            "estimate": _finite(self.estimate),
            "low": _finite(self.low),
            "high": _finite(self.high),
            "confidence": self.confidence,
            "resamples": self.resamples,
            "seed": self.seed,
            "interval_method": "cluster bootstrap, percentile",
        }


def cluster_bootstrap_mean(
    values: ArrayLike,
    clusters: Sequence[Any],
    *,
    confidence: float = 0.95,
    resamples: int = 10000,
    seed: int = 0,
) -> ClusterInterval:
    """The mean of ``values`` (all of them, pooled) with a percentile interval from resampling
    whole clusters: ``clusters[i]`` names the cluster of ``values[i]`` (the acquisition of a
    segment, the series of a frame). Values that share a cluster share its noise, so the
    interval is as wide as the clusters' number allows, not their values'. With one value per
    cluster it is the ordinary percentile bootstrap of the mean. Draw ``b`` takes
    ``rng.integers(0, C, size=C)`` of ``np.random.default_rng(seed)`` (clusters in first-seen
    order), so a reference can repeat it."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(clusters) != v.size:
        raise ValueError(f"cluster_bootstrap_mean: {v.size} values against {len(clusters)} cluster labels")
    if not np.all(np.isfinite(v)):
        raise ValueError("cluster_bootstrap_mean: values must be finite")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"cluster_bootstrap_mean: confidence must be in (0, 1), got {confidence}")
    names = list(dict.fromkeys(clusters))
    if v.size == 0:
        nan = float("nan")
        return ClusterInterval(0, 0, nan, nan, nan, confidence, resamples, seed)
    index = {c: k for k, c in enumerate(names)}
    label = np.array([index[c] for c in clusters])
    c = len(names)
    sums = np.bincount(label, weights=v, minlength=c)
    counts = np.bincount(label, minlength=c).astype(np.float64)
    draws = np.random.default_rng(seed).integers(0, c, size=(resamples, c))
    means = sums[draws].sum(axis=1) / counts[draws].sum(axis=1)
    lo, hi = np.quantile(means, [0.5 * (1.0 - confidence), 0.5 * (1.0 + confidence)])
    return ClusterInterval(
        n_values=int(v.size),
        n_clusters=c,
        estimate=float(v.mean()),
        low=float(lo),
        high=float(hi),
        confidence=confidence,
        resamples=resamples,
        seed=seed,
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
