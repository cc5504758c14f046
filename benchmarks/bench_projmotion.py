"""Benchmark for motion inside one acquisition (issue 14): ``gcomreg estimate-projections``.

The data: the MCAT phantom acquired over the cardiac 180° arc (60 views from 225°), 1M counts in
the heart (Poisson, seed 14), stepping once at view 25 to a pose 5.3° and 9.8 mm away (about the
origin); μ-map of the reference pose. The whole command is run in-process
(``main(["estimate-projections", ...])``: reading the files, the uncorrected OSEM 6 × 10, the
detection, the rounds, writing the motion file and the schedule) with its defaults, the
segments detected; the per-round times are the ones the motion file records: each round's
reference reconstruction (recon-mc, 6 × 10, trilinear; none in round 1, which fits against the
uncorrected image) and its fit (both segments: segment 0's drift and segment 1's motion; round 1
coarse to fine from the identity, later rounds on the finest level from the previous motion).
At 128³ the command runs 2 rounds only (``--rounds 2``): one of each kind, the times per round
(the 6 rounds of the default take about 4 of the second kind more). ``load`` is the 1-minute load
average when the command started (2 cores: a quiet machine is below 1).
Set ``GCOMREG_BENCH_PROJMOTION_SIZES=64`` to skip 128³.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

from timing import md_table

from gcomreg.cli.main import main
from gcomreg.io.images import write_projection_file
from gcomreg.io.nifti import write_nifti
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.simulate.acquisition import acquisition_geometry, simulate_phantom_acquisition
from gcomreg.simulate.phantoms import make_phantom
from gcomreg.system.projector import SpectProjector
from gcomreg.volume import grid_points_mm

TRUTH = RigidMotion.from_euler((0.0, 3.0, 4.0), translation_mm=(6.0, -6.0, 5.0), center_mm=(0.0, 0.0, 0.0))
STEP = 25
#: Rounds run per size (the command's default at 64³).
ROUNDS = {64: None, 128: 2}


def _case(size: int, tmp: Path) -> dict[str, object]:
    g = acquisition_geometry(
        n_u=size, n_v=size, bin_mm=400.0 / size, n_views=60, arc_deg=180.0, heads=1, start_deg=225.0, radius_mm=250.0
    )
    base = SpectProjector(g)

    def factory(mu):  # type: ignore[no-untyped-def]
        return base.with_mu_map(mu.data)

    supersample = 2 if size <= 64 else 1
    acq = simulate_phantom_acquisition(
        "mcat",
        [("still", RigidMotion.identity()), ("moved", TRUTH)],
        g,
        projector_for=factory,
        schedule_kind="step",
        step_at=[STEP],
        supersample=supersample,
        counts_heart=1e6,
        seed=14,
    )
    ph = make_phantom("mcat", size=size, supersample=supersample)
    proj, mu = tmp / f"step{size}.nii.gz", tmp / f"mu{size}.nii.gz"
    out, seg = tmp / f"motion{size}.json", tmp / f"schedule{size}.json"
    write_projection_file(proj, acq.simulated.projections)
    write_nifti(mu, ph.mu_map_cm)
    argv = ["estimate-projections", str(proj), "--mu", str(mu), "-o", str(out), "--schedule-out", str(seg), "-q"]
    if ROUNDS.get(size):
        argv += ["--rounds", str(ROUNDS[size])]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    code = main(argv)
    total = time.perf_counter() - t0
    if code != 0:
        raise RuntimeError(f"estimate-projections failed at {size}³ (exit {code})")
    doc = json.loads(out.read_text())
    info = doc["estimate_projections"]
    from gcomreg.io.motionfile import read_motion_file

    frames = read_motion_file(out).frames
    heart = ph.activity_of(organs=("heart",))
    pts = grid_points_mm(heart, heart.data > 0.05 * float(heart.data.max()))
    err = None
    if len(frames) == 2:
        err = motion_error(frames[1].motion, TRUTH, points_mm=pts, center_mm=pts.mean(axis=0))
    rounds = info["rounds"]
    inner = float(info["seconds"])
    in_rounds = sum(r["seconds_fit"] + (r["seconds_reference"] if r["round"] > 1 else 0.0) for r in rounds)
    return {
        "size": size,
        "rounds": rounds,
        "total": total,
        "start": inner - in_rounds,
        "io": total - inner,
        "load": load,
        "err": err,
        "steps": info.get("detection", {}).get("step_at_time_steps", []),
    }


def run() -> str:
    sizes = [int(s) for s in os.environ.get("GCOMREG_BENCH_PROJMOTION_SIZES", "64,128").split(",") if s]
    rows = []
    notes = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in sizes:
            c = _case(size, Path(tmp))
            rounds = c["rounds"]
            assert isinstance(rounds, list)
            for r in rounds:
                ref = r["seconds_reference"] if r["round"] > 1 else 0.0
                rows.append(
                    [
                        f"{size}³",
                        r["round"],
                        "–" if r["round"] == 1 else f"{ref:.1f}",
                        f"{r['seconds_fit']:.1f}",
                        f"{r['seconds_fit'] + ref:.1f}",
                    ]
                )
            err = c["err"]
            acc = (
                "; state 1 error " + f"{err.rotation_error_deg:.2f}° / {err.mean_displacement_error_mm:.2f} mm"
                if err is not None
                else "; wrong number of segments"
            )
            notes.append(
                f"- {size}³, {len(rounds)} rounds: whole command {c['total']:.1f} s (start: uncorrected "
                f"OSEM + detection {c['start']:.1f} s; reading and writing {c['io']:.1f} s), load average "
                f"{c['load']:.1f} at the start; detected step at {list(c['steps'])} (true {STEP}){acc}."
            )
    table = md_table(["grid", "round", "reference recon-mc (s)", "fit (s)", "round (s)"], rows)
    return "\n".join(
        [
            "## Motion inside one acquisition: estimate-projections (issue 14)",
            "",
            __doc__.split("\n\n", 1)[1].strip() if __doc__ else "",
            "",
            table,
            "",
            *notes,
            "",
        ]
    )


if __name__ == "__main__":
    print(run())
