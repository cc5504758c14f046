"""Benchmark for motion inside one acquisition (issue 14): ``estimate-projections`` per round.

The data: the MCAT phantom acquired over the cardiac 180° arc (60 views from 225°), 1M counts in
the heart (Poisson, seed 14), stepping once at view 25 to a pose 5.3° and 9.8 mm away (about the
origin); μ-map of the reference pose. Timed in-process: the start (uncorrected OSEM, 6 × 10, plus
the detection), each round's reference reconstruction (recon-mc, 6 × 10, trilinear; none in
round 1, which fits against the uncorrected image) and each round's fit (both segments: segment
0's drift and segment 1's motion, coarse to fine), with the segments detected.
Set ``GCOMREG_BENCH_PROJMOTION_SIZES=64`` to skip 128³.
"""

from __future__ import annotations

import os
import time

from timing import md_table

from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.projector import SpectProjector
from gcomreg.projmotion import estimate_projection_motion
from gcomreg.simulate import acquisition_geometry, simulate_phantom_acquisition
from gcomreg.volume import grid_points_mm

TRUTH = RigidMotion.from_euler((0.0, 3.0, 4.0), translation_mm=(6.0, -6.0, 5.0), center_mm=(0.0, 0.0, 0.0))
STEP = 25


def _case(size: int) -> dict[str, object]:
    g = acquisition_geometry(n_u=size, n_v=size, bin_mm=400.0 / size, n_views=60, arc_deg=180.0, heads=1,
                             start_deg=225.0, radius_mm=250.0)
    base = SpectProjector(g)

    def factory(mu):  # type: ignore[no-untyped-def]
        return base.with_mu_map(mu.data)

    acq = simulate_phantom_acquisition("mcat", [("still", RigidMotion.identity()), ("moved", TRUTH)], g,
                                       projector_for=factory, schedule_kind="step", step_at=[STEP],
                                       supersample=2, counts_heart=1e6, seed=14)
    from gcomreg.phantoms import make_phantom

    ph = make_phantom("mcat", size=size, supersample=2)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    res = estimate_projection_motion(acq.simulated.projections, mu_map_cm=ph.mu.data, rounds=3)
    total = time.perf_counter() - t0
    heart = ph.activity_of(organs=("heart",))
    pts = grid_points_mm(heart, heart.data > 0.05 * float(heart.data.max()))
    err = None
    if len(res.motions) == 2:
        err = motion_error(res.motions[1], TRUTH, points_mm=pts, center_mm=pts.mean(axis=0))
    start = total - sum(r.seconds_reference + r.seconds_fit for r in res.rounds[1:]) - res.rounds[0].seconds_fit
    return {"size": size, "rounds": res.rounds, "total": total, "start": start, "load": load, "err": err,
            "steps": res.detection.step_at if res.detection else ()}


def run() -> str:
    sizes = [int(s) for s in os.environ.get("GCOMREG_BENCH_PROJMOTION_SIZES", "64,128").split(",") if s]
    rows = []
    notes = []
    for size in sizes:
        c = _case(size)
        rounds = c["rounds"]
        assert isinstance(rounds, tuple)
        for r in rounds:
            ref = r.seconds_reference if r.round > 1 else 0.0
            rows.append([f"{size}³", r.round, "–" if r.round == 1 else f"{ref:.1f}", f"{r.seconds_fit:.1f}",
                         f"{r.seconds_fit + ref:.1f}"])
        err = c["err"]
        acc = ("; state 1 error " + f"{err.rotation_error_deg:.2f}° / {err.mean_displacement_error_mm:.2f} mm"
               if err is not None else "; wrong number of segments")
        notes.append(f"- {size}³: start (uncorrected OSEM + detection) {c['start']:.1f} s, whole estimate "
                     f"{c['total']:.1f} s (load average {c['load']:.1f} at the start); detected step at "
                     f"{list(c['steps'])} (true {STEP}){acc}.")
    table = md_table(["grid", "round", "reference recon-mc (s)", "fit (s)", "round (s)"], rows)
    return "\n".join([
        "## Motion inside one acquisition: estimate-projections (issue 14)",
        "",
        __doc__.split("\n\n", 1)[1].strip() if __doc__ else "",
        "",
        table,
        "",
        *notes,
        "",
    ])


if __name__ == "__main__":
    print(run())
