"""Report of the gated ED/ES study (``workflows/gated_ed_es.yaml``): estimates and Fig. 6.

Feng et al. (2006), sec. II.D and III.C. The paper gives its estimates in the text: GCOM 2.47,
2.93, 1.99 cm along X, Y, Z and 11.6 degrees about Y; principal axes 2.47, 3.44, 3.14 cm and
15.8 degrees. It attributes part of the difference from the truth to the displacement between
the ED and ES images that the non-rigid change itself causes; the workflow measures that
apparent motion directly (ES not moved against ED) and reports the estimates with it removed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gcomreg.io.images import read_volume
from gcomreg.io.motionfile import read_motion_file
from gcomreg.metrics import motion_error
from gcomreg.report.figures import grid_figure
from gcomreg.studies.common import (
    ObjectRegion,
    by_case,
    estimate_row,
    estimate_table,
    hot_point_mm,
    image_rmse,
    md_table,
    timing_lines,
    truth_line,
    write_outputs,
)

STUDY = "gated_ed_es"

#: The paper's estimates (sec. III.C): translations X, Y, Z (cm) and rotation about Y (deg).
PAPER_ESTIMATES: dict[str, dict[str, Any]] = {
    "gcom": {"translation_cm": (2.47, 2.93, 1.99), "rotation_y_deg": 11.6},
    "pa": {"translation_cm": (2.47, 3.44, 3.14), "rotation_y_deg": 15.8},
}


def report(ctx: Any) -> None:
    truth = read_motion_file(ctx.inputs["truth"]).frames[0].motion
    region = ObjectRegion.from_image(ctx.inputs["object"])
    est = by_case(ctx.inputs["estimates"], ctx.input_matrix["estimates"], ("moving", "method"))
    ref = by_case(ctx.inputs["refined"], ctx.input_matrix["refined"], "moving")
    methods = ("gcom", "pa", "gcom+refine")

    def path(moving: str, method: str) -> Path:
        return ref[moving] if method == "gcom+refine" else est[(moving, method)]

    rows = [estimate_row(STUDY, "ES moved", m, path("es", m), truth=truth, region=region) for m in methods]
    apparent = [estimate_row(STUDY, "ES not moved", m, path("es0", m), truth=truth.identity(), region=region)
                for m in methods]
    # The estimate with the non-rigid change's apparent motion removed: M_est · M_apparent⁻¹.
    corrected = []
    for r, a in zip(rows, apparent, strict=True):
        m = r.record.motion @ a.record.motion.inverse()
        t = m.translation_mm(region.center_mm) / 10.0
        e = m.euler_deg()
        err = motion_error(m, truth, points_mm=region.points_mm, center_mm=region.center_mm)
        corrected.append([r.method, *np.round(t, 3).tolist(), round(float(e[1]), 2), round(err.rotation_error_deg, 3),
                          round(err.mean_displacement_error_mm, 3)])
    t_true = truth.translation_mm(region.center_mm) / 10.0
    paper_rows = [[f"paper: {k}", *v["translation_cm"], v["rotation_y_deg"]] for k, v in PAPER_ESTIMATES.items()]
    ours_rows = [[r.method, *[round(x / 10.0, 3) for x in r.translation_mm], round(r.rotation_deg[1], 2)] for r in rows]
    truth_row = [["truth (this simulation)", *np.round(t_true, 3).tolist(), round(float(truth.euler_deg()[1]), 2)]]

    ed, es = read_volume(ctx.inputs["ed"]), read_volume(ctx.inputs["es"])
    s_true = read_volume(ctx.inputs["sum_true"])
    s_none = read_volume(ctx.inputs["sum_none"])
    sums = {k: read_volume(p) for k, p in by_case(ctx.inputs["sums"], ctx.input_matrix["sums"], "motion").items()}
    sum_results, sum_rows = [], []
    for name, img in (("none", s_none), ("gcom", sums["gcom"]), ("pa", sums["pa"]), ("gcom+refine", sums["refine"])):
        dev, rel = image_rmse(img, s_true)
        sum_rows.append([name, dev, rel])
        sum_results.append({"study": STUDY, "case": "ES moved", "sum": name, "truth": "sum with the true motion",
                            "rmsd": dev, "relative_rmsd": rel})
    fig6 = grid_figure([[ed, es, s_none, sums["gcom"]]], row_titles=["transaxial"],
                       col_titles=["ED", "ES (moved)", "ED + ES, no compensation", "ED + ES, GCOM compensation"],
                       at_mm=hot_point_mm(ed), suptitle="Fig. 6: gated MCAT heart, ED and moved ES")
    size = int(ctx.params["size"])
    md = f"""# Gated ED/ES heart (Feng et al. 2006, sec. II.D / III.C)

Grid {size}³, one head, {ctx.params['views']} views over 180°, OSEM {ctx.params['iterations']}
iterations. The ES frame differs from ED by LV shortening and wall thickening (non-rigid) and is
moved by an exaggerated rigid motion. {truth_line(truth, region)}

## Estimated rigid motion, ED → moved ES

Translations X, Y, Z (cm) about the ED heart's centre of mass; rotation about Y (deg).

{md_table(["", "X (cm)", "Y (cm)", "Z (cm)", "rot. Y (deg)"], truth_row + ours_rows + paper_rows)}

The paper's values are for its own gated MCAT phantom and motion (the true motion's numbers did
not survive in the text we have); ours are for this simulation. Full errors:

{estimate_table(rows)}

## The apparent motion of the non-rigid change alone (ES not moved)

{estimate_table(apparent)}

The paper suggests the displacement between ED and ES explains part of its errors. With that
apparent motion removed (estimate · apparent⁻¹):

{md_table(["method", "X (cm)", "Y (cm)", "Z (cm)", "rot. Y (deg)", "rot. err. (deg)", "mean displ. err. (mm)"],
          corrected)}

{timing_lines(rows, size=size)}

## Fig. 6 — ES summed into ED

![Fig. 6](fig6_gated.png)

RMSD of each sum against the sum compensated with the true rigid motion (relative: / mean voxel):

{md_table(["sum", "RMSD", "relative RMSD"], sum_rows)}

A rigid correction cannot undo the non-rigid part, so even the true-motion sum keeps ED and ES
differences (as the paper notes); compensation removes the gross misregistration.
"""
    results = {
        "estimates": [r.results_entry() for r in rows],
        "apparent_nonrigid_motion": [a.results_entry() for a in apparent],
        "rmsd": sum_results,
        "paper": PAPER_ESTIMATES,
        "truth_matrix": truth.matrix.tolist(),
        "parameters": {k: ctx.params[k] for k in ("size", "views", "iterations")},
    }
    write_outputs(ctx, study=STUDY, report_md=md, results=results, figures={"fig6": fig6})


__all__ = ["PAPER_ESTIMATES", "report"]
