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
    estimate_row,
    forward_model_line,
    hot_point_mm,
    image_errors,
    md_table,
    pose_columns,
    study_parameters,
    timing_lines,
    truth_line,
    write_outputs,
)
from gcomreg.studies.replicates import (
    COMPARISON_NOTE,
    Column,
    Measure,
    brief,
    comparison_table,
    labelled,
    replicate_note,
    stats_table,
)

STUDY = "gated_ed_es"

#: The paper's estimates (sec. III.C): translations X, Y, Z (cm) and rotation about Y (deg).
PAPER_ESTIMATES: dict[str, dict[str, Any]] = {
    "gcom": {"translation_cm": (2.47, 2.93, 1.99), "rotation_y_deg": 11.6},
    "pa": {"translation_cm": (2.47, 3.44, 3.14), "rotation_y_deg": 15.8},
}


TABLE_COLUMNS: list[Column | Measure] = [
    *pose_columns(("X (cm)", "Y (cm)", "Z (cm)"), {"rot. Y (deg)": 1}),
    ("RMSD", "rmsd"),
    ("rot. err. (deg)", "rotation_error_deg"),
    ("mean displ. err. (mm)", "mean_displacement_error_mm"),
    brief("time (s)", "seconds"),
]
MEASURES: list[Measure] = [
    ("rot. err. (deg)", "rotation_error_deg"),
    ("mean displ. err. (mm)", "mean_displacement_error_mm"),
    ("RMSD", "rmsd"),
]


def _paths(ctx: Any, name: str, *keys: str) -> dict[Any, Path]:
    out: dict[Any, Path] = {}
    for combo, path in labelled(ctx.inputs[name], ctx.input_matrix[name]):
        k = (int(combo["replicate"]), *(combo[x] for x in keys))
        out[k if keys else k[0]] = path
    return out


def report(ctx: Any) -> None:
    truth = read_motion_file(ctx.inputs["truth"]).frames[0].motion
    region = ObjectRegion.from_image(ctx.inputs["object"])
    est = _paths(ctx, "estimates", "moving", "method")
    ref = _paths(ctx, "refined", "moving")
    recon = _paths(ctx, "recon", "frame")
    reps = sorted({k[0] for k in est})
    methods = ("gcom", "pa", "gcom+refine")

    def path(rep: int, moving: str, method: str) -> Path:
        return ref[(rep, moving)] if method == "gcom+refine" else est[(rep, moving, method)]

    rows, apparent, corrected = [], [], []
    for rep in reps:
        moved = [
            estimate_row(STUDY, "ES moved", m, path(rep, "es", m), truth=truth, region=region, replicate=rep)
            for m in methods
        ]
        still = [
            estimate_row(
                STUDY, "ES not moved", m, path(rep, "es0", m), truth=truth.identity(), region=region, replicate=rep
            )
            for m in methods
        ]
        rows += moved
        apparent += still
        # The estimate with the non-rigid change's apparent motion removed: M_est · M_apparent⁻¹.
        for r, a in zip(moved, still, strict=True):
            m = r.record.motion @ a.record.motion.inverse()
            t = m.translation_mm(region.center_mm) / 10.0
            err = motion_error(m, truth, points_mm=region.points_mm, center_mm=region.center_mm)
            corrected.append(
                {
                    "study": STUDY,
                    "case": "ES moved, apparent motion removed",
                    "method": r.method,
                    "replicate": rep,
                    "matrix": m.matrix.tolist(),
                    "translation_cm": t.tolist(),
                    "rotation_deg": m.euler_deg().tolist(),
                    "rotation_error_deg": err.rotation_error_deg,
                    "mean_displacement_error_mm": err.mean_displacement_error_mm,
                }
            )
    entries = [r.results_entry() for r in rows]
    apparent_entries = [a.results_entry() for a in apparent]

    t_true = truth.translation_mm(region.center_mm) / 10.0
    paper_rows = [[f"paper: {k}", *v["translation_cm"], v["rotation_y_deg"]] for k, v in PAPER_ESTIMATES.items()]
    truth_row = [["truth (this simulation)", *np.round(t_true, 3).tolist(), round(float(truth.euler_deg()[1]), 2)]]
    ours_md, ours_stats = stats_table(entries, by=[("method", "method")], columns=TABLE_COLUMNS)
    app_md, app_stats = stats_table(apparent_entries, by=[("method", "method")], columns=TABLE_COLUMNS)
    corr_md, corr_stats = stats_table(
        corrected,
        by=[("method", "method")],
        columns=[c for c in TABLE_COLUMNS if (c.title if isinstance(c, Column) else c[0]) not in ("RMSD", "time (s)")],
    )
    comp_md, comparisons = comparison_table(
        entries,
        by=[("case", "case")],
        contrast="method",
        pairs=[("gcom", "pa"), ("gcom+refine", "pa")],
        measures=MEASURES,
        title=lambda m: {"gcom": "GCOM", "pa": "PA", "gcom+refine": "GCOM + refine"}.get(m, m),
    )

    sum_paths = _paths(ctx, "sums", "motion")
    s_true, s_none = _paths(ctx, "sum_true"), _paths(ctx, "sum_none")
    sum_results = []
    images0: dict[str, Any] = {}
    for rep in reps:
        t_img = read_volume(s_true[rep])
        imgs = {
            "none": read_volume(s_none[rep]),
            "gcom": read_volume(sum_paths[(rep, "gcom")]),
            "pa": read_volume(sum_paths[(rep, "pa")]),
            "gcom+refine": read_volume(sum_paths[(rep, "refine")]),
        }
        keys: dict[str, Any] = {"study": STUDY, "case": "ES moved", "replicate": rep}
        sum_results += image_errors(t_img, imgs, kind="sum", truth_name="sum with the true motion", **keys)
        if rep == reps[0]:
            images0 = imgs
    sum_md, sum_stats = stats_table(
        sum_results, by=[("sum", "sum")], columns=[("RMSD", "rmsd"), ("relative RMSD", "relative_rmsd")]
    )
    ed, es = read_volume(recon[(reps[0], "ed")]), read_volume(recon[(reps[0], "es")])
    fig6 = grid_figure(
        [[ed, es, images0["none"], images0["gcom"]]],
        row_titles=["transaxial"],
        col_titles=["ED", "ES (moved)", "ED + ES, no compensation", "ED + ES, GCOM compensation"],
        at_mm=hot_point_mm(ed),
        suptitle="Fig. 6: gated MCAT heart, ED and moved ES; replicate 0",
    )
    size = int(ctx.params["size"])
    n_rep = len(reps)
    md = f"""# Gated ED/ES heart (Feng et al. 2006, sec. II.D / III.C)

Grid {size}³, one head, {ctx.params["views"]} views over 180°, OSEM {ctx.params["iterations"]}
iterations. The ES frame differs from ED by LV shortening and wall thickening (non-rigid) and is
moved by an exaggerated rigid motion. {truth_line(truth, region)}

{forward_model_line(ctx.params.get("oversample", 1))}

**Replicates.** Every acquisition ran {n_rep} times with its own Poisson seeds
(`{ctx.params["seed"]}-r<replicate>-<frame>`) drawn on one set of noise-free projections. Cells are
mean ± SD (min–max) over the replicates (poses and times: mean ± SD); `results.json` holds every
replicate. The figure shows replicate 0.

**Unit of replication: the replicate** (one Poisson draw of each of the ED, moved-ES and unmoved-ES
acquisitions); the methods are compared in pairs within a replicate, one difference per replicate
(n = {n_rep}). The paper states no qualitative claim for this study, so the report gives no
verdict: the comparisons below are descriptive, with their intervals and Holm-adjusted ps.

## Estimated rigid motion, ED → moved ES

Translations X, Y, Z (cm) about the ED heart's centre of mass; rotation about Y (deg).

{md_table(["", "X (cm)", "Y (cm)", "Z (cm)", "rot. Y (deg)"], truth_row + paper_rows)}

The paper's values are for its own gated MCAT phantom and motion (the true motion's numbers did
not survive in the text we have); ours are for this simulation:

{ours_md}

Paired comparisons (same replicates; lower is better). {COMPARISON_NOTE} {replicate_note(n_rep)}

{comp_md}

## The apparent motion of the non-rigid change alone (ES not moved)

{app_md}

The paper suggests the displacement between ED and ES explains part of its errors. With that
apparent motion removed (estimate · apparent⁻¹, per replicate):

{corr_md}

{timing_lines(rows, size=size)}

## Fig. 6 — ES summed into ED

![Fig. 6](fig6_gated.png)

RMSD of each sum against the sum compensated with the true rigid motion (relative: / mean voxel):

{sum_md}

A rigid correction cannot undo the non-rigid part, so even the true-motion sum keeps ED and ES
differences (as the paper notes); compensation removes the gross misregistration.
"""
    results = {
        "estimates": entries,
        "apparent_nonrigid_motion": apparent_entries,
        "apparent_motion_removed": corrected,
        "rmsd": sum_results,
        "statistics": {
            "estimates": ours_stats,
            "apparent_nonrigid_motion": app_stats,
            "apparent_motion_removed": corr_stats,
            "comparisons": comparisons,
            "rmsd": sum_stats,
        },
        "paper": PAPER_ESTIMATES,
        "truth_matrix": truth.matrix.tolist(),
        "replicates": n_rep,
        "parameters": study_parameters(ctx.params, ("size", "views", "iterations", "replicates", "seed")),
    }
    write_outputs(ctx, study=STUDY, report_md=md, results=results, figures={"fig6": fig6})


__all__ = ["PAPER_ESTIMATES", "report"]
