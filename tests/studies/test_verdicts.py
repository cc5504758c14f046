"""The verdict rule of the study reports (gcomreg.studies.replicates): claims combined from paired
comparisons, Holm across a study's claims, confirmed / refuted / inconclusive."""

from __future__ import annotations

import numpy as np
import pytest

from gcomreg.studies.replicates import (
    ALPHA,
    VERDICTS,
    Claim,
    Component,
    claim_test,
    claims_markdown,
    comparison_table,
    decide,
    verdict_rule,
)
from gcomreg.studies.stats import holm, paired


def _component(shift: float, n: int = 20, *, seed: int = 0) -> Component:
    """``first − other`` differences of ``n`` replicates centred on ``shift``."""
    rng = np.random.default_rng(seed)
    other = rng.normal(5.0, 1.0, n)
    return Component(f"shift {shift}", paired(other + shift + rng.normal(0, 0.3, n), other), "mm")


def _claim(components: list[Component], *, need: int | None = None, deterministic: bool | None = None) -> Claim:
    return Claim("c", "s", claim_test(components, need=need), "e", deterministic=deterministic)


def test_claim_p_combines_the_components_as_stated():
    comps = [_component(-1.0, seed=1), _component(-0.05, seed=2), _component(+0.8, seed=3)]
    p_less = sorted(c.comparison.p_less for c in comps)
    p_greater = sorted(c.comparison.p_greater for c in comps)
    every = claim_test(comps)  # k = m = 3: the largest "for" p; 3 x the smallest "against" p
    assert every.p_for == pytest.approx(min(1.0, p_less[2]))
    assert every.p_against == pytest.approx(min(1.0, 3 * p_greater[0]))
    assert every.p_value == pytest.approx(min(1.0, 2 * min(every.p_for, every.p_against)))
    two = claim_test(comps, need=2)  # k = 2 of 3: 2 x the 2nd smallest "for", 2 x the 2nd smallest "against"
    assert two.p_for == pytest.approx(min(1.0, 2 * p_less[1]))
    assert two.p_against == pytest.approx(min(1.0, 2 * p_greater[1]))
    one = claim_test(comps[:1])  # a single component: the two-sided signed-rank p
    assert one.p_value == pytest.approx(comps[0].comparison.p_value)
    # 20 pairs all one way: one-sided 2^-20 per component
    assert one.min_p == pytest.approx(2.0 / 2**20)
    with pytest.raises(ValueError):
        claim_test([])
    with pytest.raises(ValueError):
        claim_test(comps, need=4)


def test_verdicts_follow_the_rule():
    strong_for = [_component(-1.0, seed=s) for s in range(3)]
    strong_against = [_component(+1.0, seed=s) for s in range(3)]
    mixed = [_component(-1.0, seed=1), _component(+1.0, seed=2), _component(-1.0, seed=3)]
    claims = decide(
        [
            _claim(strong_for),
            _claim(strong_against),
            _claim(mixed),  # every level: refuted by the one opposite level
            _claim(mixed, need=2),  # two of three: confirmed
            _claim(strong_for, deterministic=False),  # the noise-free case the other way
            _claim([_component(-1.0, n=5)]),  # five pairs cannot reach α
        ]
    )
    assert [c.verdict for c in claims] == [
        "confirmed",
        "refuted",
        "refuted",
        "confirmed",
        "inconclusive",
        "inconclusive",
    ]
    assert all(c.verdict in VERDICTS for c in claims)
    assert [c.p_holm for c in claims] == pytest.approx(holm([c.test.p_value for c in claims]))
    assert claims[-1].test.min_p == pytest.approx(0.0625) and claims[-1].p_holm >= ALPHA
    md = claims_markdown(claims)
    assert md.count("**confirmed**") == 2 and md.count("**refuted**") == 2 and md.count("**inconclusive**") == 2
    assert "the noise-free case points the other way" in md and "not below α = 0.05" in md
    rec = claims[0].as_dict()
    assert rec["verdict"] == "confirmed" and rec["p_holm"] == claims[0].p_holm and len(rec["components"]) == 3
    assert rec["components"][0]["hodges_lehmann"]["estimate"] < 0
    with pytest.raises(ValueError, match="decide"):
        _ = _claim(strong_for).verdict
    assert "Holm" in verdict_rule() and "confirmed" in verdict_rule()


def test_holm_across_claims_can_turn_a_verdict():
    """A claim significant alone (p < α) becomes inconclusive among others that are not."""
    rng = np.random.default_rng(8)
    other = rng.normal(5, 1, 8)
    # 8 pairs, 7 one way: two-sided p = 2 * 2/256 = 0.0156 alone
    one = Component("x", paired(other - np.array([1, 1, 1, 1, 1, 1, 1, -0.1]) * 0.5, other))
    alone = decide([_claim([one])])[0]
    assert alone.test.p_value < ALPHA and alone.verdict == "confirmed"
    weak = [_component(0.0, n=8, seed=s) for s in range(4)]
    crowded = decide([_claim([one]), *[_claim([w]) for w in weak]])[0]
    assert crowded.p_holm == pytest.approx(min(1.0, 5 * alone.test.p_value)) and crowded.verdict == "inconclusive"


def test_comparison_table_gives_intervals_and_holm_over_the_testable_rows():
    rng = np.random.default_rng(2)
    recs = []
    for case in ("nf", "1M", "0.1M"):
        reps = [0] if case == "nf" else range(6)
        for r in reps:
            base = rng.normal(3, 1)
            recs.append({"case": case, "method": "gcom", "replicate": r, "err": base + rng.normal(1, 0.3)})
            recs.append({"case": case, "method": "pa", "replicate": r, "err": base})
    md, out = comparison_table(
        recs, by=[("noise", "case")], contrast="method", pairs=[("gcom", "pa")], measures=[("error (mm)", "err")]
    )
    rows = {r["case"]: r for r in out}
    assert rows["nf"]["p_holm"] is None  # one pair: nothing to test
    ps = [rows[c]["p_value"] for c in ("1M", "0.1M")]
    assert [rows[c]["p_holm"] for c in ("1M", "0.1M")] == pytest.approx(holm(ps))
    assert "Hodges–Lehmann (exact CI)" in md and "Holm p (this table)" in md and "% CI" in md
