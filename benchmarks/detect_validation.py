"""Step detection of ``estimate-projections`` on data that did not tune it (issue 14).

The rule (:func:`gcomreg.estimate.projections.detect_steps`: harmonics to order 4, Bonferroni χ²₃ at
α = 10⁻³, 1 mm) was chosen on the quick patient-motion study of an earlier session (seeds
``2006-one-20/30/40``, ``2006-two-18,40``, ``2006-static-0..2``; steps at views 20, 30, 40 and
18, 40). Here: fresh seeds (``--seed``, default 9014) and step views drawn uniformly, on the
study's geometry (MCAT 64³, 60 views over 180° from 225°, 1M counts in the heart, μ-map of the
reference pose) and its motions (state 1: Euler (2, −3, 3.5)°, (6, −5, 6) mm about the heart's
centre of mass; state 2: (−3, 1, 6)°, (−4, 7, 9) mm):

* one step at a view drawn from 10–50 (segments of at least 10 views);
* two steps at views drawn from 12–24 and 33–48;
* motion-free acquisitions.

Each state's noise-free projections are simulated once (the phantom evaluated analytically at
the pose, supersampled 2×, 1M heart counts); an acquisition takes state s's views over its
segment and draws Poisson counts. Detection runs as ``estimate-projections`` runs it: the
uncorrected OSEM (AC + RR, 6 × 10), its forward projection as the static track, then
:func:`~gcomreg.estimate.projections.detect_steps` with the defaults. Reported: steps found within ±1 view
of the true one, acquisitions with exactly the true number of steps all within ±1, false steps
on the motion-free data. Not part of ``make bench`` (no ``bench_`` prefix)::

    python benchmarks/detect_validation.py --one 12 --two 6 --static 12 --out detect.md
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from gcomreg.estimate.projections import detect_steps
from gcomreg.geometry import ProjectionData
from gcomreg.motion import RigidMotion
from gcomreg.recon.osem import OsemSettings, reconstruct
from gcomreg.simulate.acquisition import acquisition_geometry, center_of_mass_mm, simulate_phantom_acquisition
from gcomreg.simulate.phantoms import make_phantom
from gcomreg.studies.patient_motion import STATE1, STATE2
from gcomreg.system.projector import SpectProjector


def _noise_free(states: list[RigidMotion], g, size: int) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    base = SpectProjector(g)

    def factory(mu):  # type: ignore[no-untyped-def]
        return base.with_mu_map(mu.data)

    out = []
    for k, m in enumerate(states):
        acq = simulate_phantom_acquisition(
            "mcat", [(f"s{k}", m)], g, projector_for=factory, supersample=2, counts_heart=1e6, noise=False
        )
        out.append(np.asarray(acq.simulated.projections.photopeak, dtype=np.float64))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--one", type=int, default=12, help="one-step acquisitions")
    ap.add_argument("--two", type=int, default=6, help="two-step acquisitions")
    ap.add_argument("--static", type=int, default=12, help="motion-free acquisitions")
    ap.add_argument("--seed", type=int, default=9014)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--out", default=None, help="Markdown file for the table (default: print)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    load = os.getloadavg()[0]
    size = a.size
    g = acquisition_geometry(
        n_u=size, n_v=size, bin_mm=400.0 / size, n_views=60, arc_deg=180.0, heads=1, start_deg=225.0, radius_mm=250.0
    )
    ph = make_phantom("mcat", size=size, supersample=2)
    c = center_of_mass_mm(ph.activity_of(organs=("heart",)))
    m1 = RigidMotion.from_euler(STATE1["rotation_deg"], translation_mm=STATE1["translation_mm"], center_mm=c)
    m2 = RigidMotion.from_euler(STATE2["rotation_deg"], translation_mm=STATE2["translation_mm"], center_mm=c)
    nf = _noise_free([RigidMotion.identity(), m1, m2], g, size)
    rng = np.random.default_rng(a.seed)
    cases: list[tuple[str, tuple[int, ...]]] = []
    cases += [("one", (int(rng.integers(10, 51)),)) for _ in range(a.one)]
    cases += [("two", (int(rng.integers(12, 25)), int(rng.integers(33, 49)))) for _ in range(a.two)]
    cases += [("static", ()) for _ in range(a.static)]
    rows = []
    hits = total_steps = exact = n_step_acq = false_acq = false_steps = 0
    for i, (kind, ks) in enumerate(cases):
        lab = np.searchsorted(np.asarray(ks, dtype=np.int64), np.arange(g.n_views), side="right")
        lam = np.stack([nf[s][v] for v, s in enumerate(lab)])
        y = rng.poisson(lam).astype(np.float32)
        data = ProjectionData(geometry=g, windows={"photopeak": y})
        unc = reconstruct(data, mu_map_cm=ph.mu_map_cm.data, osem=OsemSettings(iterations=6, subsets=10)).image
        static = SpectProjector(g, mu_map_cm=ph.mu_map_cm.data).forward(unc)
        det = detect_steps(y, g, static_model=static)
        found = list(det.step_at)
        if ks:
            n_step_acq += 1
            total_steps += len(ks)
            hit = [any(abs(f - k) <= 1 for f in found) for k in ks]
            hits += sum(hit)
            ok = len(found) == len(ks) and all(hit)
            exact += ok
            extra = len(found) - sum(hit)
        else:
            ok = not found
            false_acq += bool(found)
            false_steps += len(found)
            extra = len(found)
        rows.append(
            f"| {i} | {kind} | {','.join(map(str, ks)) or '–'} | {','.join(map(str, found)) or 'none'} | "
            f"{', '.join(f'{v:.0f}' for v in det.chi2) or '–'} | {'yes' if ok else 'NO'} | {extra} |"
        )
        print(rows[-1], flush=True)
    thr = float(det.threshold)
    lines = [
        f"Seed {a.seed}, {size}³, load average {load:.1f} at the start, {time.perf_counter() - t0:.0f} s; "
        f"threshold Δχ² {thr:.1f}.",
        "",
        f"- Steps found within ±1 view: {hits} of {total_steps} (in {n_step_acq} acquisitions with steps); "
        f"acquisitions with exactly their steps, each within ±1: {exact} of {n_step_acq}.",
        f"- Motion-free acquisitions with a false step: {false_acq} of {a.static} ({false_steps} false steps).",
        "",
        "| # | case | true step views | detected | Δχ² | right | extra steps |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]
    text = "\n".join(lines)
    if a.out:
        with open(a.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
