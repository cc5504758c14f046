"""Monte Carlo steps (issue 22): estimate-projections and the image-based methods on SimSET data.

The data: a SimSET Monte Carlo SPECT acquisition distributed with STIR (../shared/data/simset_spect:
128 × 64 bins of 3.32 mm, 120 views over 360°, radius 150 mm; attenuation and scatter simulated,
no μ-map given). Steps are made exactly in projection space (``gcomreg.simulate.acquisition.view_shift_step``:
the views after the step come from the copy shifted by k views and r rows: a rotation about the
scanner axis by 3k° and a translation of 3.32·r mm along it), so the Monte Carlo physics stays
intact. Reconstructed and fitted with the collimator response STIR's reconstruction of these data
assumes (Gaussian, σ = 1.466 mm + 0.0163·d, d from the collimator face) and no attenuation model
(none is given; the cylinder turns about its own axis, where its attenuation does not change).

* Projection-based: `gcomreg estimate-projections` on each step acquisition (whole command:
  detection, rounds until the motions settle), against the truth of each moving segment.
* Image-based: reconstructions (OSEM 6 x 10) of the unmoved acquisition and of fully moved copies
  (every view shifted), estimated with gcomreg (gcom, pa, refine) and elastix on the same pairs;
  and the identity between one reconstruction and the same one post-filtered (8 mm).

Errors: rotation angle (deg) and mean displacement over the object (reconstruction ≥ 0.2 × max,
mm). One Monte Carlo realisation: the spread is over the cases, not over noise replicates.
Training and test: the first case (6° / 6.6 mm at view 60, the issue's own example) and the README
tour's 15° step chose the coarse rounds and the tolerances of `estimate-projections`; its row is a
training figure, the other rows are fresh cases.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from bench_truncated import _elastix, _gcomreg
from timing import md_table

from gcomreg.geometry import Collimator, ProjectionData
from gcomreg.io.images import read_volume
from gcomreg.io.interfile import read_interfile_projections
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.projections import write_projections
from gcomreg.motion import RigidMotion, mean_displacement_mm, rotation_error_deg
from gcomreg.simulate.acquisition import view_shift_motion, view_shift_step
from gcomreg.studies.stats import summarize
from gcomreg.volume import grid_points_mm

ROOT = Path(__file__).resolve().parent.parent
SIMSET = ROOT.parent / "shared" / "data" / "simset_spect" / "input.hs"
#: STIR's collimator model for these data: σ(d) = 1.466 + 0.0163 d (mm), FWHM = 2.3548 σ.
STIR_COLLIMATOR = Collimator(fwhm_at_face_mm=2.35482 * 1.466, fwhm_slope=2.35482 * 0.0163, name="STIR SimSET")
#: (name, [(first view, k views, r rows), ...]): absolute states after each step.
STEPS: tuple[tuple[str, list[tuple[int, int, int]]], ...] = (
    ("one step: 6° (2 views), 6.6 mm (2 rows) at view 60", [(60, 2, 2)]),
    ("one step: 3° (1 view), 10 mm (3 rows) at view 40", [(40, 1, 3)]),
    ("one step: 9° (3 views), 3.3 mm (1 row) at view 80", [(80, 3, 1)]),
    ("one step: 9° (3 views), -6.6 mm (-2 rows) at view 50", [(50, 3, -2)]),
    ("two steps: 3° / 3.3 mm at view 40, 9° / 6.6 mm at view 80", [(40, 1, 1), (80, 3, 2)]),
    ("no motion", []),
)
MOVES = ((2, 2), (1, 3), (3, -1))  # (k, r) of the fully moved copies for the image-based methods


def _data() -> ProjectionData:
    p = read_interfile_projections(SIMSET)
    g = replace(p.geometry, collimator=STIR_COLLIMATOR)
    return ProjectionData(g, {"photopeak": p.photopeak}, dict(p.metadata))


def run() -> str:
    lines = ["## Monte Carlo steps (issue 22)", "", __doc__.split("\n\n", 1)[1].strip(), ""]
    if not SIMSET.exists():
        return "\n".join([*lines, f"_Not run: {SIMSET} is not on this machine._"])
    data = _data()
    g = data.geometry
    with tempfile.TemporaryDirectory(prefix="gcomreg-simset-") as tmp:
        d = Path(tmp)
        write_projections(d / "still.nii.gz", data)
        _gcomreg("reconstruct", d / "still.nii.gz", "-o", d / "still_recon.nii.gz", "-q")
        x = read_volume(d / "still_recon.nii.gz")
        pts = grid_points_mm(x, x.data >= 0.2 * float(x.data.max()))
        rows = []
        for name, steps in STEPS:
            path = d / "step.nii.gz"
            write_projections(path, view_shift_step(data, steps))
            t0 = time.perf_counter()
            _gcomreg("estimate-projections", path, "-o", d / "m.json", "--schedule-out", d / "seg.json", "-q")
            seconds = time.perf_counter() - t0
            info = json.loads((d / "m.json").read_text())
            found = info["estimate_projections"]["step_at_views"]
            ms = read_motion_file(d / "m.json")
            truths = [RigidMotion.identity(), *(view_shift_motion(g, views=k, rows=r) for _, k, r in steps)]
            errs = []
            if len(ms.frames) == len(truths):
                for fr, tr in zip(ms.frames[1:], truths[1:], strict=True):
                    errs.append(
                        f"{rotation_error_deg(fr.motion, tr):.2f}° / {mean_displacement_mm(fr.motion, tr, pts):.2f} mm"
                    )
            rounds = info["estimate_projections"]["rounds"]
            resid = [r.get("residual_mm") for r in rounds]
            rows.append(
                [
                    name,
                    ", ".join(str(s[0]) for s in steps) or "–",
                    ", ".join(map(str, found)) or "none",
                    "; ".join(errs) if errs else ("–" if not steps else f"{len(ms.frames)} states found"),
                    " → ".join("–" if v is None else f"{v:.2f}" for v in resid),
                    f"{seconds:.0f}",
                ]
            )  # fmt: skip
        lines += [
            "### estimate-projections on step acquisitions (whole command)",
            "",
            md_table(["case", "true steps", "found", "segments' error", "rounds' change (mm)", "time (s)"], rows),
            "",
        ]
        res: dict[str, dict[str, list[float]]] = {}
        for k, r in MOVES:
            moved = view_shift_step(data, [(1, k, r)])  # every view but the first: the whole acquisition moved
            moved.windows["photopeak"][0] = np.roll(data.photopeak, -k, axis=0)[0]
            write_projections(d / "moved.nii.gz", moved)
            _gcomreg("reconstruct", d / "moved.nii.gz", "-o", d / "moved_recon.nii.gz", "-q")
            truth = view_shift_motion(g, views=k, rows=r)
            for method, args in (("gcom", []), ("pa", ["--method", "pa"]), ("refine", ["--refine"])):
                t = _gcomreg(
                    "estimate", d / "still_recon.nii.gz", d / "moved_recon.nii.gz", "-o", d / "e.json", *args, "-q"
                )
                m = read_motion_file(d / "e.json").frames[0].motion
                rr = res.setdefault(method, {"rot": [], "disp": [], "s": []})
                rr["rot"].append(rotation_error_deg(m, truth))
                rr["disp"].append(mean_displacement_mm(m, truth, pts))
                rr["s"].append(t)
            if shutil.which("elastix"):
                m, t = _elastix(d / "still_recon.nii.gz", d / "moved_recon.nii.gz", d / f"ex{k}{r}")
                rr = res.setdefault("elastix", {"rot": [], "disp": [], "s": []})
                rr["rot"].append(rotation_error_deg(m, truth))
                rr["disp"].append(mean_displacement_mm(m, truth, pts))
                rr["s"].append(t)
        _gcomreg("reconstruct", d / "still.nii.gz", "--postfilter-fwhm-mm", 8, "-o", d / "still_pf8.nii.gz", "-q")
        ident = []
        for a, b in (("still_recon", "still_pf8"), ("still_pf8", "still_recon")):
            _gcomreg("estimate", d / f"{a}.nii.gz", d / f"{b}.nii.gz", "-o", d / "i.json", "--refine", "-q")
            m = read_motion_file(d / "i.json").frames[0].motion
            ident.append(f"{rotation_error_deg(m, RigidMotion.identity()):.3f}° / "
                         f"{mean_displacement_mm(m, RigidMotion.identity(), pts):.3f} mm")  # fmt: skip
        table = [
            [name, summarize(r["rot"]).text(), summarize(r["disp"]).text(), f"{np.median(r['s']):.2f}"]
            for name, r in res.items()
        ]
        lines += [
            f"### Image-based methods on the reconstructions ({len(MOVES)} moves: "
            + ", ".join(f"{3 * k}° / {3.32 * r:.1f} mm" for k, r in MOVES)
            + ")",
            "",
            md_table(["method", "rotation error (deg)", "mean displacement error (mm)", "time (s)"], table),
            "",
            f"- Two smoothings of one reconstruction (truth: identity), refine: {ident[0]} (sharp as reference), "
            f"{ident[1]} (smooth as reference).",
            "",
        ]
    return "\n".join(lines)
