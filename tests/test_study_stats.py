"""Replicate statistics of the study reports (gcomreg.studies.stats) against references kept here."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcomreg.studies.stats import group_by, paired, paired_by, spearman, summarize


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
