"""Replicate statistics of the study reports (gcomreg.studies.stats) against references kept here."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from gcomreg.studies.stats import (
    cluster_bootstrap_mean,
    group_by,
    hodges_lehmann,
    holm,
    paired,
    paired_by,
    signed_rank_cdf,
    spearman,
    summarize,
)


def reference_signed_rank_p(d: np.ndarray) -> float:
    """Exact two-sided Wilcoxon signed-rank p by enumerating every sign assignment of the ranks
    (zeros dropped; no ties among |d|)."""
    d = d[d != 0]
    n = d.size
    if n == 0:
        return 1.0
    ranks = np.argsort(np.argsort(np.abs(d))) + 1.0
    observed = ranks[d > 0].sum()
    totals = np.array(
        [sum(r for r, s in zip(ranks, signs, strict=True) if s) for signs in itertools.product([False, True], repeat=n)]
    )
    lower = np.mean(totals <= observed + 1e-9)
    upper = np.mean(totals >= observed - 1e-9)
    return min(1.0, 2.0 * min(lower, upper))


def test_summary_is_mean_sample_sd_and_range():
    s = summarize([1.0, 2.0, 6.0])
    assert (s.n, s.mean, s.min, s.max) == (3, 3.0, 1.0, 6.0)
    assert s.sd == pytest.approx(math.sqrt(((1 - 3) ** 2 + (2 - 3) ** 2 + (6 - 3) ** 2) / 2))
    assert s.text(digits=3) == "3 ± 2.65 (1–6)"
    one = summarize([0.5])
    assert one.n == 1 and math.isnan(one.sd) and one.text() == "0.5"
    assert s.text(spread=False) == "3 ± 2.65"
    assert one.as_dict()["sd"] is None
    with pytest.raises(ValueError, match="finite"):
        summarize([1.0, float("nan")])


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 8), st.integers(0, 2**31 - 1))
def test_wilcoxon_p_matches_enumeration(n, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=n)
    b = a - rng.normal(0.3, 1.0, size=n)  # continuous: no ties, no zeros
    c = paired(a, b)
    assert c.p_value == pytest.approx(reference_signed_rank_p(a - b), abs=1e-12)
    assert c.wins == int(np.sum(a < b)) and c.ties == 0 and c.losses == n - c.wins
    assert c.mean_difference == pytest.approx(float(np.mean(a - b)))
    assert c.min_p == pytest.approx(min(1.0, 2.0 / 2**n))
    assert c.p_value >= c.min_p - 1e-12


def test_paired_small_n_and_zero_differences():
    # Five replicates all one way: the smallest p the test can give, 2/32.
    c = paired([1, 2, 3, 4, 5], [2, 4, 6, 8, 10])
    assert c.wins == 5 and c.p_value == pytest.approx(0.0625) and c.min_p == pytest.approx(0.0625)
    # Ties (zero differences) are dropped from the test but counted.
    t = paired([1.0, 2.0, 3.0], [1.0, 3.0, 4.0])
    assert t.ties == 1 and t.wins == 2 and t.p_value == pytest.approx(0.5) and t.min_p == pytest.approx(0.5)
    same = paired([1.0, 2.0], [1.0, 2.0])
    assert same.p_value == 1.0 and same.wins == 0 and same.ties == 2
    single = paired([1.0], [2.0])
    assert single.n == 1 and single.p_value == 1.0 and math.isnan(single.sd_difference)
    with pytest.raises(ValueError):
        paired([1.0, 2.0], [1.0])


def test_paired_by_groups_and_pairs_on_the_replicate():
    rec = []
    for case in ("1M", "0.1M"):
        for r in (2, 0, 1):  # out of order on purpose
            rec.append({"case": case, "method": "gcom", "replicate": r, "err": 10.0 + r})
            rec.append({"case": case, "method": "pa", "replicate": r, "err": 1.0 + 2 * r})
    rec.append({"case": "1M", "method": "other", "replicate": 0, "err": 0.0})
    got = paired_by(rec, keys=("case",), contrast="method", a="gcom", b="pa", value="err")
    assert list(got) == [("1M",), ("0.1M",)]
    # gcom − pa per replicate: 9, 8, 7
    assert got[("1M",)].mean_difference == pytest.approx(8.0) and got[("1M",)].wins == 0
    fn = paired_by(rec, keys=("case",), contrast="method", a="pa", b="gcom", value=lambda r: 2 * r["err"])
    assert fn[("0.1M",)].mean_difference == pytest.approx(-16.0) and fn[("0.1M",)].wins == 3
    with pytest.raises(ValueError, match="replicate"):
        paired_by(
            [*rec, {"case": "1M", "method": "pa", "replicate": 7, "err": 1.0}],
            keys=("case",),
            contrast="method",
            a="gcom",
            b="pa",
            value="err",
        )
    # An extra dimension is one more key.
    two = group_by([{**r, "mu": m} for r in rec for m in ("own", "reference")], ("mu", "case"))
    assert set(two) == {("own", "1M"), ("own", "0.1M"), ("reference", "1M"), ("reference", "0.1M")}
    with pytest.raises(KeyError):
        group_by([{"case": 1}], ("mu",))


def test_spearman_rank_correlation():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert spearman(x, x**3).rho == pytest.approx(1.0)
    assert spearman(x, -x).rho == pytest.approx(-1.0)
    assert math.isnan(spearman(x, np.ones(5)).rho) and math.isnan(spearman(x[:2], x[:2]).rho)
    y = np.array([2.0, 1.0, 4.0, 3.0, 5.0])
    d = np.argsort(np.argsort(x)) - np.argsort(np.argsort(y))
    assert spearman(x, y).rho == pytest.approx(1 - 6 * np.sum(d**2) / (5 * (25 - 1)))


def test_gcom_point_spread_and_line_distance():
    from gcomreg.estimate.gcom import point_set_conditioning, point_set_spread

    pts = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    assert point_set_spread(pts) == pytest.approx(5.0)
    assert point_set_spread(pts[:1]) == 0.0
    line = np.array([[0.0, 0, 0], [1.0, 1, 1], [2.5, 2.5, 2.5]])
    assert point_set_spread(line) == pytest.approx(2.5 * math.sqrt(3))
    assert point_set_conditioning(line) == pytest.approx(0.0, abs=1e-12)
    assert point_set_conditioning(pts) > 0.5


# --------------------------------------------------------------------------- Hodges–Lehmann, Holm, clusters
def reference_signed_rank_counts(n: int) -> np.ndarray:
    """How many of the 2**n sign patterns give each signed-rank sum 0 … n(n+1)/2 (enumerated)."""
    m = n * (n + 1) // 2
    counts = np.zeros(m + 1)
    for signs in itertools.product([0, 1], repeat=n):
        counts[sum(r for r, s in zip(range(1, n + 1), signs, strict=True) if s)] += 1
    return counts


@pytest.mark.parametrize("n", [0, 1, 2, 5, 8, 11])
def test_signed_rank_distribution_matches_enumeration(n):
    cdf = signed_rank_cdf(n)
    assert cdf == pytest.approx(np.cumsum(reference_signed_rank_counts(n)) / 2.0**n, abs=1e-15)
    assert cdf[-1] == 1.0


def test_hodges_lehmann_hand_computed():
    # 8 differences 0.5, 1.0, …, 4.0. Hollander & Wolfe's table for n = 8, two-sided 0.05: reject when
    # V ≤ 3, so the interval runs from the 4th to the 33rd of the 36 Walsh averages. The smallest
    # averages: 0.5, 0.75, 1.0 (1 + 1), 1.0 (0.5 + 1.5); the largest 4.0, 3.75, 3.5, 3.5.
    # P(V ≤ 3) = (1 + 1 + 1 + 2) / 256, so the interval's confidence is 1 − 10/256.
    d = np.arange(1, 9) * 0.5
    hl = hodges_lehmann(d)
    assert (hl.n, hl.estimate, hl.low, hl.high) == (8, 2.25, 1.0, 3.5)
    assert hl.confidence == pytest.approx(1 - 10 / 256) and hl.method == "exact"
    # Five pairs cannot reach 95 %: the widest interval (the range), at 1 − 2/32.
    five = hodges_lehmann([5.0, 1.0, 4.0, 2.0, 3.0])
    assert (five.estimate, five.low, five.high) == (3.0, 1.0, 5.0)
    assert five.confidence == pytest.approx(0.9375) and five.confidence < five.requested
    assert five.text(digits=3, unit="mm") == "3 mm (93.8 % CI 1 to 5)"
    # Zero differences are Walsh averages like any other; no differences, no interval.
    assert hodges_lehmann([0.0, 0.0, 0.0]).estimate == 0.0
    assert math.isnan(hodges_lehmann([]).estimate)
    with pytest.raises(ValueError, match="finite"):
        hodges_lehmann([1.0, float("inf")])
    with pytest.raises(ValueError, match="confidence"):
        hodges_lehmann([1.0, 2.0], confidence=1.0)


@settings(max_examples=25, deadline=None)
@given(st.integers(6, 30), st.sampled_from([0.8, 0.9, 0.95, 0.99]), st.integers(0, 2**31 - 1))
def test_hodges_lehmann_interval_inverts_scipys_signed_rank_test(n, confidence, seed):
    """The interval is the set of shifts θ the exact two-sided test of d − θ (scipy) does not
    reject at the interval's own level: just outside its ends p is at most 1 − confidence, just
    inside above it; the estimate is the median of the Walsh averages."""
    rng = np.random.default_rng(seed)
    d = rng.standard_t(3, size=n) + rng.normal()
    hl = hodges_lehmann(d, confidence=confidence)
    i, j = np.triu_indices(n)
    walsh = np.unique(0.5 * (d[i] + d[j]))
    assert hl.estimate == pytest.approx(float(np.median(0.5 * (d[i] + d[j]))))

    def p_at(theta: float) -> float:
        return float(sps.wilcoxon(d - theta, method="exact").pvalue)

    level = 1.0 - hl.confidence
    for end, outward in ((hl.low, -1), (hl.high, 1)):
        k = int(np.searchsorted(walsh, end))
        assert walsh[k] == end
        outside = 0.5 * (end + walsh[k + outward]) if 0 <= k + outward < walsh.size else end + outward
        inside = 0.5 * (end + walsh[k - outward])
        assert p_at(outside) <= level + 1e-12
        assert p_at(inside) > level
    if n >= 10:  # enough pairs for the asked confidence: achieved at least it
        assert hl.confidence >= confidence - 1e-12


def test_hodges_lehmann_normal_approximation_agrees_with_exact(monkeypatch):
    import gcomreg.studies.stats as stats_module

    d = np.random.default_rng(3).normal(0.2, 1.0, size=80)
    exact = hodges_lehmann(d)
    monkeypatch.setattr(stats_module, "EXACT_MAX_N", 10)
    approx = hodges_lehmann(d)
    assert approx.method == "normal" and approx.estimate == exact.estimate
    assert approx.confidence == pytest.approx(exact.confidence, abs=0.003)
    assert approx.low == pytest.approx(exact.low, abs=0.02) and approx.high == pytest.approx(exact.high, abs=0.02)


def test_holm_hand_computed_and_step_down():
    # sorted 0.005 (×4 = 0.02), 0.01 (×3 = 0.03), 0.03 (×2 = 0.06), 0.04 (×1 = 0.04 → 0.06, monotone)
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0]) and holm([]) == []
    assert holm([0.2]) == [0.2]
    with pytest.raises(ValueError):
        holm([0.1, float("nan")])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12), st.sampled_from([0.01, 0.05, 0.1]))
def test_holm_rejects_what_the_step_down_procedure_rejects(ps, alpha):
    """Holm's procedure as published: walk the sorted ps, reject while p₍ₖ₎ ≤ α / (m − k + 1)."""
    m = len(ps)
    rejected = set()
    for k, i in enumerate(sorted(range(m), key=lambda i: ps[i])):
        if ps[i] > alpha / (m - k):
            break
        rejected.add(i)
    adj = holm(ps)
    assert {i for i in range(m) if adj[i] <= alpha} == rejected
    assert all(a >= p - 1e-15 for a, p in zip(adj, ps, strict=True)) and max(adj) <= 1.0


def test_paired_one_sided_ps_and_interval():
    rng = np.random.default_rng(11)
    a, b = rng.normal(0.0, 1.0, 12), rng.normal(0.6, 1.0, 12)
    c = paired(a, b)
    d = a - b
    assert c.p_less == pytest.approx(float(sps.wilcoxon(d, alternative="less", method="exact").pvalue))
    assert c.p_greater == pytest.approx(float(sps.wilcoxon(d, alternative="greater", method="exact").pvalue))
    assert c.p_value == pytest.approx(min(1.0, 2 * min(c.p_less, c.p_greater)))
    assert c.interval == hodges_lehmann(d)
    got = c.as_dict()
    assert got["hodges_lehmann"]["estimate"] == c.interval.estimate and got["p_less"] == c.p_less


def reference_cluster_bootstrap(values, clusters, *, confidence, resamples, seed):
    """The cluster bootstrap written out: draw C clusters with replacement, pool their values."""
    names = list(dict.fromkeys(clusters))
    groups = {c: [v for v, k in zip(values, clusters, strict=True) if k == c] for c in names}
    rng = np.random.default_rng(seed)
    means = []
    for _ in range(resamples):
        pick = rng.integers(0, len(names), size=len(names))
        pooled = [v for i in pick for v in groups[names[i]]]
        means.append(np.mean(pooled))
    return np.quantile(means, [0.5 * (1 - confidence), 0.5 * (1 + confidence)])


def test_cluster_bootstrap_matches_the_written_out_procedure():
    values = [1.0, 1.4, 0.2, 3.0, 2.5, 2.7, 0.1, 0.9, 5.0]
    clusters = ["a", "a", "b", "c", "c", "c", "d", "e", "e"]  # unequal sizes
    ci = cluster_bootstrap_mean(values, clusters, confidence=0.9, resamples=500, seed=4)
    ref = reference_cluster_bootstrap(values, clusters, confidence=0.9, resamples=500, seed=4)
    assert (ci.low, ci.high) == (pytest.approx(ref[0]), pytest.approx(ref[1]))
    assert ci.estimate == pytest.approx(np.mean(values)) and (ci.n_values, ci.n_clusters) == (9, 5)
    with pytest.raises(ValueError, match="labels"):
        cluster_bootstrap_mean([1.0, 2.0], ["a"])


def test_cluster_bootstrap_is_as_wide_as_the_clusters_not_the_values():
    """Ten copies of each of 5 cluster values: the interval is that of the 5 values (the same
    draws), far wider than a bootstrap that took the 50 values as independent."""
    base = np.array([0.3, 1.1, 0.7, 2.0, 0.5])
    values = np.repeat(base, 10)
    clusters = np.repeat(np.arange(5), 10).tolist()
    clustered = cluster_bootstrap_mean(values, clusters, seed=1)
    of_means = cluster_bootstrap_mean(base, list(range(5)), seed=1)
    naive = cluster_bootstrap_mean(values, list(range(50)), seed=1)
    assert (clustered.low, clustered.high) == (pytest.approx(of_means.low), pytest.approx(of_means.high))
    assert naive.high - naive.low < 0.5 * (clustered.high - clustered.low)


def test_cluster_bootstrap_of_singletons_is_the_percentile_bootstrap():
    x = np.random.default_rng(5).exponential(1.0, 40)
    ours = cluster_bootstrap_mean(x, list(range(40)), resamples=20000, seed=2)
    ref = sps.bootstrap((x,), np.mean, method="percentile", n_resamples=20000, random_state=9).confidence_interval
    assert ours.low == pytest.approx(ref.low, abs=0.03) and ours.high == pytest.approx(ref.high, abs=0.03)
