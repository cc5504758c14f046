"""Report of the MCAT noise study (``workflows/mcat_noise.yaml``): Tables I–III, Figs. 1–2.

Feng et al. (2006), sec. II.B and III.A. The paper's table values did not survive in the text we
have; its findings are quoted beside ours: principal axes estimated the motion more accurately
than GCOM at every noise level, GCOM gave the lower RMSD, both sums looked artefact-free, and
modelling the motion in OSEM greatly reduced the artefact (Table III).
"""

from __future__ import annotations

from typing import Any

from gcomreg.io.images import read_volume
from gcomreg.io.motionfile import read_motion_file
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

STUDY = "mcat_noise"
LABEL = {"nf": "noise-free", "1M": "1M counts", "0.5M": "0.5M counts", "0.1M": "0.1M counts"}


def report(ctx: Any) -> None:
    levels = [str(v) for v in ctx.params["levels"]]
    truth = read_motion_file(ctx.inputs["truth"]).frames[0].motion
    region = ObjectRegion.from_image(ctx.inputs["object"])
    est = by_case(ctx.inputs["estimates"], ctx.input_matrix["estimates"], ("noise", "method"))
    ref = by_case(ctx.inputs["refined"], ctx.input_matrix["refined"], "noise")
    rows = {m: [estimate_row(STUDY, n, m, est[(n, m)], truth=truth, region=region) for n in levels]
            for m in ("gcom", "pa")}
    rows["gcom+refine"] = [estimate_row(STUDY, n, "gcom+refine", ref[n], truth=truth, region=region) for n in levels]

    # Table III: RMSE of the motion-present reconstructions against the true-motion one.
    mc_none = by_case(ctx.inputs["mc_none"], ctx.input_matrix["mc_none"], "noise")
    mc_true = by_case(ctx.inputs["mc_true"], ctx.input_matrix["mc_true"], "noise")
    mc_est = by_case(ctx.inputs["mc_est"], ctx.input_matrix["mc_est"], ("noise", "motion"))
    rmse_rows, rmse_results = [], []
    mc_images: dict[str, list[Any]] = {"true motion": [], "no compensation": [], "GCOM motion": []}
    for n in levels:
        truth_img = read_volume(mc_true[n])
        imgs = {"none": read_volume(mc_none[n]), "gcom": read_volume(mc_est[(n, "gcom")]),
                "gcom+refine": read_volume(mc_est[(n, "refine")])}
        vals = {k: image_rmse(v, truth_img) for k, v in imgs.items()}
        rmse_rows.append([LABEL.get(n, n), *[vals[k][1] for k in ("none", "gcom", "gcom+refine")],
                          *[vals[k][0] for k in ("none", "gcom", "gcom+refine")]])
        for k, (e, rel) in vals.items():
            rmse_results.append({"study": STUDY, "case": n, "reconstruction": k, "truth": "true-motion recon-mc",
                                 "rmse": e, "relative_rmse": rel})
        mc_images["true motion"].append(truth_img)
        mc_images["no compensation"].append(imgs["none"])
        mc_images["GCOM motion"].append(imgs["gcom"])

    # Summed images (Fig. 1) and their RMSD against the sum compensated with the true motion.
    sums = by_case(ctx.inputs["sums"], ctx.input_matrix["sums"], ("noise", "motion"))
    s_true = by_case(ctx.inputs["sums_true"], ctx.input_matrix["sums_true"], "noise")
    s_none = by_case(ctx.inputs["sums_none"], ctx.input_matrix["sums_none"], "noise")
    sum_rows, sum_results = [], []
    sum_images: dict[str, list[Any]] = {"no compensation": [], "GCOM compensation": []}
    for n in levels:
        t_img = read_volume(s_true[n])
        imgs = {"none": read_volume(s_none[n]), "gcom": read_volume(sums[(n, "gcom")]),
                "gcom+refine": read_volume(sums[(n, "refine")])}
        vals = {k: image_rmse(v, t_img) for k, v in imgs.items()}
        sum_rows.append([LABEL.get(n, n), *[vals[k][1] for k in ("none", "gcom", "gcom+refine")]])
        for k, (e, rel) in vals.items():
            sum_results.append({"study": STUDY, "case": n, "sum": k, "truth": "sum with the true motion",
                                "rmsd": e, "relative_rmsd": rel})
        sum_images["no compensation"].append(imgs["none"])
        sum_images["GCOM compensation"].append(imgs["gcom"])

    at = hot_point_mm(read_volume(ctx.inputs["object"]))
    cols = [LABEL.get(n, n) for n in levels]
    fig1 = grid_figure(list(sum_images.values()), row_titles=list(sum_images), col_titles=cols, at_mm=at,
                       suptitle="Fig. 1: summed images (configuration 2 moved back onto 1); no postsmoothing")
    fig2 = grid_figure(list(mc_images.values()), row_titles=list(mc_images), col_titles=cols, at_mm=at,
                       suptitle="Fig. 2: OSEM of the mixed acquisition, modelling the motion or not")
    size = int(ctx.params["size"])
    all_rows = [r for rs in rows.values() for r in rs]
    md = f"""# MCAT noise study (Feng et al. 2006, sec. II.B / III.A)

Grid {size}³ (400 mm field of view), one head, {ctx.params['views']} views over 180°, OSEM with
attenuation and resolution compensation, {ctx.params['iterations']} iterations. Configuration 2 is
configuration 1 moved analytically. {truth_line(truth, region)} Errors are against that motion:
the angle of the residual rotation and the mean displacement over the phantom's voxels.

## Table I — GCOM points (chosen presmoothing σ and powers by the lowest RMSD, eq. 3)

{estimate_table(rows['gcom'])}

## Table II — principal axes

{estimate_table(rows['pa'])}

## Beyond the paper — GCOM followed by the intensity refinement

{estimate_table(rows['gcom+refine'])}

The paper reports (its table values are lost in the text we have) that principal axes were more
accurate than GCOM at all four noise levels while GCOM gave the lower RMSD; compare the columns
above. {timing_lines(all_rows, size=size)}

## Fig. 1 — summed images

![Fig. 1](fig1_sums.png)

Relative RMSD of each summed image against the sum compensated with the true motion
(RMSD / mean voxel of that sum):

{md_table(["noise", "no compensation", "GCOM", "GCOM + refine"], sum_rows)}

## Table III and Fig. 2 — motion modelled in OSEM (mixed acquisition, two states at every view)

Relative RMSE (scaled by counts: RMSE / mean voxel of the truth) against the reconstruction that
models the true motion; the absolute RMSE follows.

{md_table(["noise", "rel. RMSE none", "rel. RMSE GCOM", "rel. RMSE GCOM + refine", "RMSE none", "RMSE GCOM",
           "RMSE GCOM + refine"], rmse_rows)}

![Fig. 2](fig2_mc.png)

The paper: modelling the estimated motion in reconstruction greatly reduced the motion artefact
compared with no compensation (its Fig. 2, Table III).
"""
    results = {
        "estimates": [r.results_entry() for r in all_rows],
        "rmse": rmse_results,
        "rmsd": sum_results,
        "truth_matrix": truth.matrix.tolist(),
        "parameters": {k: ctx.params[k] for k in ("size", "views", "iterations")},
    }
    write_outputs(ctx, study=STUDY, report_md=md, results=results, figures={"fig1": fig1, "fig2": fig2})


__all__ = ["report"]
