"""Report of the MCAT noise study (``workflows/mcat_noise.yaml``): Tables I–III, Figs. 1–2,
over noise replicates.

Feng et al. (2006), sec. II.B and III.A. The paper's table values did not survive in the text we
have; its findings are tested against ours, replicate by replicate: principal axes estimated the
motion more accurately than GCOM at every noise level, GCOM gave the lower RMSD (eq. 3), and
modelling the motion in OSEM greatly reduced the artefact (Table III).

Every noisy case runs ``replicates`` times with its own seeds; the noise-free case is computed
once (replicate 0). Tables give mean ± SD (min–max) over the replicates; methods are compared
in pairs over the same replicates (:mod:`gcomreg.studies.stats`). Figures show replicate 0.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcomreg.io.images import read_volume
from gcomreg.io.labels import read_labels
from gcomreg.io.motionfile import read_motion_file
from gcomreg.report.figures import cardiac_figure, grid_figure
from gcomreg.studies.common import (
    MU_ORDER,
    ObjectRegion,
    estimate_row,
    forward_model_line,
    image_errors,
    md_table,
    mu_map_estimates,
    pose_columns,
    study_parameters,
    timing_lines,
    truth_line,
    write_outputs,
)
from gcomreg.studies.replicates import (
    COMPARISON_NOTE,
    Claim,
    Column,
    Component,
    Measure,
    brief,
    claim_test,
    claims_markdown,
    comparison_table,
    decide,
    labelled,
    pivot_table,
    replicate_note,
    stats_table,
    verdict_rule,
)
from gcomreg.studies.stats import group_by, paired, spearman, summarize
from gcomreg.volume import Volume

STUDY = "mcat_noise"
LABEL = {"nf": "noise-free", "1M": "1M counts", "0.5M": "0.5M counts", "0.1M": "0.1M counts"}
METHOD_TITLE = {"gcom": "GCOM", "pa": "PA", "gcom+refine": "GCOM + refine", "none": "none"}

#: Measures of the estimate tables (lower is better for the errors and the RMSD).
ROT_ERR = ("rot. err. (deg)", "rotation_error_deg")
DISPL_ERR = ("mean displ. err. (mm)", "mean_displacement_error_mm")
RMSD = ("RMSD (eq. 3)", "rmsd")
ESTIMATE_COLUMNS: list[Column | Measure] = [
    *pose_columns(("Tx (cm)", "Ty (cm)", "Tz (cm)"), {"Rot y (deg)": 1}),
    RMSD,
    ("rel. RMSD", "relative_rmsd"),
    ROT_ERR,
    DISPL_ERR,
]
GCOM_COLUMNS: list[Column | Measure] = [
    brief("σ (vox)", "sigma_vox"),
    *ESTIMATE_COLUMNS,
    brief("points' spread (mm)", "points_spread_mm"),
    ("points' distance from a line (mm)", "points_line_distance_mm"),
]


def _label(key: str, value: Any) -> str:
    return LABEL.get(str(value), str(value)) if key == "case" else str(value)


def _cases(ctx: Any, name: str, keys: Sequence[str]) -> dict[tuple[Any, ...], Path]:
    """Paths of the noise-free step ``name_nf`` and the replicate step ``name`` by ``keys``
    (``case`` is the noise level; the noise-free case is replicate 0)."""
    out: dict[tuple[Any, ...], Path] = {}
    for suffix, defaults in (("_nf", {"noise": "nf", "replicate": 0}), ("", {})):
        key = name + suffix
        paths = ctx.inputs[key] if isinstance(ctx.inputs[key], list) else [ctx.inputs[key]]
        for combo, path in labelled(paths, ctx.input_matrix.get(key, []), **defaults):
            out[tuple(combo[k] for k in keys)] = path
    return out


def _compared(
    order: Mapping[str, int],
    truth: Mapping[tuple[Any, ...], Path],
    none: Mapping[tuple[Any, ...], Path],
    compensated: Mapping[tuple[Any, ...], Path],
) -> Iterator[tuple[dict[str, Any], Volume, dict[str, Volume]]]:
    """Per noise level and replicate of ``truth`` (in ``order``, then by replicate): the results
    keys (study, case, replicate), the truth image and the images compared with it: ``none``
    and the ``compensated`` ones, by motion (GCOM, GCOM + refine)."""
    for n, rep in sorted(truth, key=lambda k: (order[k[0]], k[1])):
        images = {"none": read_volume(none[(n, rep)])}
        images.update(
            (m, read_volume(compensated[(n, k, rep)])) for m, k in (("gcom", "gcom"), ("gcom+refine", "refine"))
        )
        yield {"study": STUDY, "case": n, "replicate": int(rep)}, read_volume(truth[(n, rep)]), images


def _claims(estimates: list[dict[str, Any]], rmse: list[dict[str, Any]], cases: Sequence[str]) -> list[Claim]:
    """The paper's three claims of sec. III.A, each a combined test over the noisy levels
    (:func:`gcomreg.studies.replicates.verdict_rule`), Holm-adjusted together; the noise-free
    case (one run) is the deterministic check. ``estimates``: the whole-field-of-view entries."""
    by = group_by(estimates, ("case", "method"))
    noisy = [c for c in cases if c != "nf"]
    has_nf = "nf" in cases

    def vals(case: str, method: str, key: str) -> list[float]:
        recs = sorted(by[(case, method)], key=lambda r: r["replicate"])
        return [float(r[key]) for r in recs]

    errors = (
        ("rotation error", "rotation_error_deg", "deg"),
        ("mean displacement error", "mean_displacement_error_mm", "mm"),
    )
    # 1. Principal axes more accurate than GCOM: PA − GCOM below 0, on both errors, at every level.
    acc = [
        Component(f"{LABEL.get(c, c)}, {title}", paired(vals(c, "pa", key), vals(c, "gcom", key)), unit)
        for c in noisy
        for title, key, unit in errors
    ]
    acc_nf = {
        f"{title} {vals('nf', 'pa', key)[0] - vals('nf', 'gcom', key)[0]:+.3g} {unit}": vals("nf", "pa", key)[0]
        - vals("nf", "gcom", key)[0]
        for title, key, unit in (errors if has_nf else ())
    }
    # 2. GCOM's RMSD lower than PA's: GCOM − PA below 0 at every level.
    rm = [Component(LABEL.get(c, c), paired(vals(c, "gcom", "rmsd"), vals(c, "pa", "rmsd"))) for c in noisy]
    rm_nf = vals("nf", "gcom", "rmsd")[0] - vals("nf", "pa", "rmsd")[0] if has_nf else None
    # 3. Table III, "greatly reduced": the GCOM-modelled reconstruction's relative RMSE (against
    # the true-motion one) at most half the uncompensated one's: log(GCOM) − log(none / 2) below 0.
    rel = {(r["case"], r["replicate"], r["reconstruction"]): r["relative_rmse"] for r in rmse}
    reps = {c: sorted(rep for (cc, rep, name) in rel if cc == c and name == "gcom") for c in cases}
    ratios = {c: [rel[(c, r, "gcom")] / rel[(c, r, "none")] for r in reps[c]] for c in cases}
    great = [
        Component(
            LABEL.get(c, c),
            paired(
                np.log([rel[(c, r, "gcom")] for r in reps[c]]),
                np.log([0.5 * rel[(c, r, "none")] for r in reps[c]]),
            ),
            "(log of the ratio to 0.5)",
        )
        for c in noisy
    ]
    summaries = {c: summarize(ratios[c]) for c in cases}

    claims = [
        Claim(
            claim="Principal axes estimate the motion more accurately than GCOM at every noise level "
            "(PA − GCOM below 0 for the rotation error and for the mean displacement error at every noisy level)",
            source="sec. III.A, Tables I-II",
            test=claim_test(acc),
            evidence="PA − GCOM: "
            + "; ".join(comp.text(first="PA") for comp in acc)
            + (f"; noise-free (one run): {', '.join(acc_nf)}." if has_nf else "."),
            numbers={comp.label: comp.comparison.as_dict() for comp in acc},
            deterministic=all(v < 0 for v in acc_nf.values()) if has_nf else None,
        ),
        Claim(
            claim="GCOM's RMSD (eq. 3) is lower than principal axes' at every noise level",
            source="sec. III.A",
            test=claim_test(rm),
            evidence="GCOM − PA RMSD: "
            + "; ".join(comp.text(first="GCOM") for comp in rm)
            + (f"; noise-free (one run): {rm_nf:+.3g}." if rm_nf is not None else "."),
            numbers={comp.label: comp.comparison.as_dict() for comp in rm},
            deterministic=None if rm_nf is None else rm_nf < 0,
        ),
        Claim(
            claim="Modelling the estimated (GCOM) motion in OSEM greatly reduces the motion artefact against no "
            "compensation (here: the relative RMSE against the true-motion reconstruction at most half the "
            "uncompensated one's, at every noisy level: log(ratio / 0.5) below 0)",
            source="sec. III.A, Table III, Fig. 2",
            test=claim_test(great),
            evidence="RMSE ratio GCOM / none (Hodges–Lehmann on the log scale): "
            + "; ".join(comp.half_ratio_text() for comp in great)
            + "; mean ± SD (min–max): "
            + "; ".join(f"{LABEL.get(c, c)} {summaries[c].text(digits=2)}" for c in cases)
            + ".",
            numbers={
                "ratio_summary": {c: summaries[c].as_dict() for c in cases},
                **{comp.label: comp.comparison.as_dict() for comp in great},
            },
            deterministic=bool(summaries["nf"].mean <= 0.5) if has_nf else None,
        ),
    ]
    return decide(claims)


def _conditioning(estimates: list[dict[str, Any]], cases: Sequence[str]) -> tuple[str, dict[str, Any]]:
    """The chosen GCOM points' line distance and spread against GCOM's rotation error: Spearman
    rho per noise level over the replicates, and over all noisy replicates pooled."""
    g = [r for r in estimates if r["method"] == "gcom" and r["points_line_distance_mm"] is not None]
    rows, out = [], {}
    noisy = [c for c in cases if c != "nf"]
    for label, sel in [*[(c, [c]) for c in noisy], ("all noisy levels", noisy)]:
        recs = [r for r in g if r["case"] in sel]
        err = [r["rotation_error_deg"] for r in recs]
        line = spearman([r["points_line_distance_mm"] for r in recs], err)
        spread = spearman([r["points_spread_mm"] for r in recs], err)
        rows.append([LABEL.get(label, label), len(recs), line.text(), spread.text()])
        out[label] = {"line_distance_vs_rotation_error": line.as_dict(), "spread_vs_rotation_error": spread.as_dict()}
    table = md_table(["noise", "n", "distance from a line vs rot. err.", "spread vs rot. err."], rows)
    return table, out


def _mu_estimates(
    ctx: Any, estimates: list[dict[str, Any]], *, truth: Any, region: ObjectRegion
) -> list[dict[str, Any]]:
    """Estimates of configuration 2 with one μ-map (configuration 1's): ``reference`` (no
    realignment) and ``realigned`` (``gcomreg realign``; with its rounds), beside ``own`` (the
    paper's, from ``estimates``) at the same noise levels and replicates."""
    out: list[dict[str, Any]] = []
    for mu, m, combo, path, hist in mu_map_estimates(ctx):
        entry = estimate_row(
            STUDY, str(combo["noise"]), m, path, truth=truth, region=region, replicate=int(combo["replicate"])
        ).results_entry()
        entry["mu"] = mu
        entry["fov"] = "whole"
        if hist is not None:
            entry["rounds"] = hist.get("rounds_run")
            entry["converged"] = hist.get("converged")
        out.append(entry)
    cases = {e["case"] for e in out}
    own = [{**e, "mu": "own"} for e in estimates if e["case"] in cases]
    rows = own + out
    rows.sort(key=lambda e: (e["method"], e["case"], MU_ORDER[e["mu"]], e["replicate"]))
    return rows


def _mu_section(mu_rows: list[dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    if not mu_rows:
        return "", {}
    parts, tables = [], {}
    for method in ("gcom", "pa", "gcom+refine"):
        recs = [e for e in mu_rows if e["method"] == method]
        if not recs:
            continue
        md, tables[method] = stats_table(
            recs,
            by=[("noise", "case"), ("μ-map", "mu")],
            columns=[ROT_ERR, DISPL_ERR, ("rounds", "rounds")],
            label=_label,
        )
        parts.append(f"**{METHOD_TITLE.get(method, method)}**\n\n{md}")
    text = """## Beyond the paper — one μ-map for both poses (own / reference / realigned)

A clinic has one CT. *own*: each configuration reconstructed with its own μ-map (the paper's
idealisation, the tables above); *reference*: configuration 2 reconstructed with configuration
1's μ-map; *realigned*: `gcomreg realign` (configuration 1's μ-map moved into configuration 2's
pose by the current estimate, reconstruct ⇄ estimate until the motion changes by less than
0.05° / 0.05 mm, at most 4 rounds, start from the non-attenuation-corrected estimate; rounds:
how many it ran). GCOM alone is not realigned: it diverges in the loop (docs/methods.md).

""" + "\n\n".join(parts)
    return text, tables


def _cut_rows(ctx: Any, *, truth: Any, region: ObjectRegion) -> list[Any]:
    """The estimates of the cut field of view (``estimates_cut``, ``refined_cut``; none when the
    workflow has no fov dimension), against the same truth and over the same (whole) object's
    voxels as the whole-field-of-view ones, so that the two are compared on one measure."""
    if "estimates_cut" not in ctx.inputs:
        return []
    cut_truth = read_motion_file(ctx.inputs["truth_cut"]).frames[0].motion
    if not np.allclose(cut_truth.matrix, truth.matrix, atol=1e-9):
        raise ValueError("mcat report: the cut phantom's motion differs from the whole phantom's")
    rows = []
    for key, method in (("estimates_cut", None), ("refined_cut", "gcom+refine")):
        paths = ctx.inputs[key] if isinstance(ctx.inputs[key], list) else [ctx.inputs[key]]
        for combo, path in labelled(paths, ctx.input_matrix.get(key, [])):
            m = method or str(combo["method"])
            rows.append(
                estimate_row(
                    STUDY, str(combo["noise"]), m, path, truth=truth, region=region, replicate=int(combo["replicate"])
                )
            )
    return rows


def _fov_section(
    whole: list[dict[str, Any]], cut: list[dict[str, Any]], *, axial_fov_mm: float
) -> tuple[str, dict[str, Any]]:
    """Errors with the whole and the cut field of view side by side (per method and noise level:
    mean ± SD (min–max) over the replicates), the paired differences cut − whole (same replicate
    index; independent noise draws), and the methods against each other on the cut data."""
    if not cut:
        return "", {}
    levels = {e["case"] for e in cut}
    recs = [e for e in whole if e["case"] in levels] + cut
    parts, tables = [], {}
    for method in ("gcom", "pa", "gcom+refine"):
        sel = [e for e in recs if e["method"] == method]
        if not sel:
            continue
        md, tables[method] = stats_table(
            sel, by=[("noise", "case"), ("field of view", "fov")], columns=[ROT_ERR, DISPL_ERR], label=_label
        )
        parts.append(f"**{METHOD_TITLE.get(method, method)}**\n\n{md}")
    fov_md, fov_comp = comparison_table(
        recs,
        by=[("noise", "case"), ("method", "method")],
        contrast="fov",
        pairs=[("cut", "whole")],
        measures=[ROT_ERR, DISPL_ERR],
        label=lambda k, v: _label(k, v) if k == "case" else METHOD_TITLE.get(str(v), str(v)),
    )
    cut_md, cut_comp = comparison_table(
        cut,
        by=[("noise", "case")],
        contrast="method",
        pairs=[("gcom", "pa"), ("gcom+refine", "pa"), ("gcom+refine", "gcom")],
        measures=[ROT_ERR, DISPL_ERR],
        label=_label,
        title=lambda m: METHOD_TITLE.get(m, m),
    )
    n_rep = len({e["replicate"] for e in cut})
    text = f"""## Beyond the paper — the field of view cuts the body (whole / cut)

*whole*: the tables above (the torso inside the 400 mm grid). *cut*: the camera's axial field of
view is {axial_fov_mm:g} mm: the body continues beyond it (its attenuation and its activity outside
the field of view are simulated; the liver is cut), the detector keeps the central rows, each
configuration is reconstructed on the grid the field of view keeps with its cut μ-map, and the
reconstruction's field of view travels in its sidecar; every estimator uses only what both fields
of view see. Same truth and same error measures (over the whole phantom's voxels) as *whole*;
{n_rep} replicates with their own Poisson seeds (`…-r<replicate>-<counts>-cut-<acquisition>`), so a
replicate's cut and whole draws are independent: the pairs below match replicate indices, the
pairing removes no noise, and the signed-rank test is valid as for any independent pairs.

{chr(10).join(p + chr(10) for p in parts)}
Cut − whole, per method (paired on the replicate index; lower: the cut case's error is lower):

{fov_md}

The methods against each other on the cut data (same replicates):

{cut_md}
"""
    return text, {"estimates": tables, "cut_minus_whole": fov_comp, "methods_cut": cut_comp}


def report(ctx: Any) -> None:
    noisy = [str(v) for v in ctx.params["noisy"]]
    cases = ["nf", *noisy]
    n_rep = int(ctx.params["replicates"])
    truth = read_motion_file(ctx.inputs["truth"]).frames[0].motion
    region = ObjectRegion.from_image(ctx.inputs["object"])

    est = _cases(ctx, "estimates", ("noise", "method", "replicate"))
    ref = _cases(ctx, "refined", ("noise", "replicate"))
    rows = []
    for (n, m, rep), p in est.items():
        rows.append(estimate_row(STUDY, n, m, p, truth=truth, region=region, replicate=int(rep)))
    for (n, rep), p in ref.items():
        rows.append(estimate_row(STUDY, n, "gcom+refine", p, truth=truth, region=region, replicate=int(rep)))
    order = {c: i for i, c in enumerate(cases)}
    morder = {"gcom": 0, "pa": 1, "gcom+refine": 2}
    rows.sort(key=lambda r: (morder[r.method], order[r.case], r.replicate))
    estimates = [{**r.results_entry(), "fov": "whole"} for r in rows]
    cut_rows = _cut_rows(ctx, truth=truth, region=region)
    cut_rows.sort(key=lambda r: (morder[r.method], r.case, r.replicate))
    cut_estimates = [{**r.results_entry(), "fov": "cut"} for r in cut_rows]

    # Table III: RMSE of the motion-present reconstructions against the true-motion one.
    mc_none = _cases(ctx, "mc_none", ("noise", "replicate"))
    mc_true = _cases(ctx, "mc_true", ("noise", "replicate"))
    mc_est = _cases(ctx, "mc_est", ("noise", "motion", "replicate"))
    rmse_results: list[dict[str, Any]] = []
    cardiac_case = cases[1] if len(cases) > 1 else cases[0]  # the first noisy level (1M in the paper)
    cardiac_imgs: dict[str, Any] = {}
    fig2_cols: dict[str, list[Any]] = {"true motion": [], "no compensation": [], "GCOM motion": []}
    for keys, truth_img, imgs in _compared(order, mc_true, mc_none, mc_est):
        rmse_results += image_errors(
            truth_img, imgs, kind="reconstruction", truth_name="true-motion recon-mc", fov="whole", **keys
        )
        rep, n = keys["replicate"], keys["case"]
        if rep == 0 and n == cardiac_case:
            cardiac_imgs = {"true motion": truth_img, "no compensation": imgs["none"], "GCOM motion": imgs["gcom"]}
        if rep == 0:
            fig2_cols["true motion"].append(truth_img)
            fig2_cols["no compensation"].append(imgs["none"])
            fig2_cols["GCOM motion"].append(imgs["gcom"])

    # Summed images (Fig. 1) and their RMSD against the sum compensated with the true motion.
    sums = _cases(ctx, "sums", ("noise", "motion", "replicate"))
    s_true = _cases(ctx, "sums_true", ("noise", "replicate"))
    s_none = _cases(ctx, "sums_none", ("noise", "replicate"))
    sum_results: list[dict[str, Any]] = []
    fig1_cols: dict[str, list[Any]] = {"no compensation": [], "GCOM compensation": []}
    for keys, t_img, imgs in _compared(order, s_true, s_none, sums):
        sum_results += image_errors(t_img, imgs, kind="sum", truth_name="sum with the true motion", fov="whole", **keys)
        rep = keys["replicate"]
        if rep == 0:
            fig1_cols["no compensation"].append(imgs["none"])
            fig1_cols["GCOM compensation"].append(imgs["gcom"])

    lv_mask = read_labels(ctx.inputs["labels"]).mask("lv_wall")  # slices through the LV centre
    cols = [LABEL.get(n, n) for n in cases]
    grids = {
        "fig1": (fig1_cols, "Fig. 1: summed images (configuration 2 moved back onto 1), replicate 0; no postsmoothing"),
        "fig2": (fig2_cols, "Fig. 2: OSEM of the mixed acquisition, modelling the motion or not; replicate 0"),
    }
    figures = {
        name: grid_figure(list(rows.values()), row_titles=list(rows), col_titles=cols, lv_mask=lv_mask, suptitle=title)
        for name, (rows, title) in grids.items()
    }
    fig_cardiac = cardiac_figure(
        list(cardiac_imgs.values()),
        list(cardiac_imgs),
        lv_mask=lv_mask,
        n_short_axis=5,
        n_long_axis=3,
        suptitle=f"Cardiac views, {LABEL.get(cardiac_case, cardiac_case)}, replicate 0: OSEM of the mixed "
        "acquisition (the LV frame of configuration 1's LV wall)",
    )

    by_noise = [("noise", "case")]
    tables: dict[str, list[dict[str, Any]]] = {}
    md_tables: dict[str, str] = {}
    for method in ("gcom", "pa", "gcom+refine"):
        recs = [e for e in estimates if e["method"] == method]
        columns = GCOM_COLUMNS if method != "pa" else ESTIMATE_COLUMNS
        md_tables[method], tables[method] = stats_table(recs, by=by_noise, columns=columns, label=_label)
        tables[method] = [{**t, "fov": "whole"} for t in tables[method]]
    comp_md, comparisons = comparison_table(
        estimates,
        by=by_noise,
        contrast="method",
        pairs=[("gcom", "pa"), ("gcom+refine", "pa")],
        measures=[ROT_ERR, DISPL_ERR, RMSD],
        label=_label,
        title=lambda m: METHOD_TITLE.get(m, m),
    )
    comparisons = [{**c, "fov": "whole"} for c in comparisons]
    pivot = functools.partial(pivot_table, by=by_noise, label=_label)
    recon_values = [("none", "none"), ("GCOM", "gcom"), ("GCOM + refine", "gcom+refine")]
    rmse_md = pivot(
        rmse_results,
        across="reconstruction",
        values=[("rel. RMSE " + t, v) for t, v in recon_values],
        measure="relative_rmse",
    )
    rmse_abs_md = pivot(
        rmse_results, across="reconstruction", values=[("RMSE " + t, v) for t, v in recon_values], measure="rmse"
    )
    sum_values = [("no compensation", "none"), ("GCOM", "gcom"), ("GCOM + refine", "gcom+refine")]
    sum_md = pivot(sum_results, across="sum", values=sum_values, measure="relative_rmsd")
    mu_rows = _mu_estimates(ctx, estimates, truth=truth, region=region)
    mu_md, mu_tables = _mu_section(mu_rows)
    fov_md, fov_stats = _fov_section(estimates, cut_estimates, axial_fov_mm=float(ctx.params.get("axial_fov_mm", 0)))
    claims = _claims(estimates, rmse_results, cases)
    cond_md, cond = _conditioning(estimates, cases)

    size = int(ctx.params["size"])
    p = ctx.params
    md = f"""# MCAT noise study (Feng et al. 2006, sec. II.B / III.A)

Grid {size}³ (400 mm field of view), one head, {p["views"]} views over 180°, OSEM with attenuation
and resolution compensation, {p["iterations"]} iterations × {p["subsets"]} subsets. Configuration 2
is configuration 1 moved analytically. {truth_line(truth, region)} Errors are against that motion:
the angle of the residual rotation and the mean displacement over the phantom's voxels.

{forward_model_line(p.get("oversample", 1))}

**Replicates.** Every noisy case ({", ".join(LABEL.get(n, n) for n in noisy)}) ran {n_rep} times, each
replicate with its own Poisson seeds (`{p["seed"]}-r<replicate>-<counts>-<acquisition>`) drawn on
one set of noise-free projections; the noise-free case is deterministic and ran once (n = 1).
Cells are mean ± SD (min–max) over the replicates; `results.json` holds every replicate. The
figures show replicate 0.

**Unit of replication: the noise replicate.** One replicate of a noise level is one Poisson draw
of each of its acquisitions (configurations 1 and 2, the mixed acquisition); every estimate,
sum and reconstruction of that level and replicate comes from those draws, so the methods are
compared in pairs within a replicate, and each comparison has one difference per replicate
(n = {n_rep}). Different noise levels are different draws on the same noise-free projections.

## The paper's claims, tested

{verdict_rule()}

{claims_markdown(claims)}

{replicate_note(n_rep)}

## Table I — GCOM points (σ and powers chosen by the lowest RMSD, eq. 3)

{md_tables["gcom"]}

## Table II — principal axes

{md_tables["pa"]}

## Beyond the paper — GCOM followed by the intensity refinement

{md_tables["gcom+refine"]}

{timing_lines(rows, size=size)}

{mu_md}

{fov_md}

## Paired comparisons (same replicates; lower is better)

{COMPARISON_NOTE}

{comp_md}

## Conditioning of the GCOM points

The three chosen points of each GCOM estimate (reference image): their spread (the largest
distance between two of them) and their RMS distance from their best-fit line, both in mm (Table
I, last two columns). Points close to a line leave the rotation about it poorly determined.
Spearman's rank correlation of each with GCOM's rotation error over the replicates (pooled over
the noise levels, the correlation also carries the noise level's own effect):

{cond_md}

## Fig. 1 — summed images

![Fig. 1](fig1_sums.png)

Relative RMSD of each summed image against the sum compensated with the true motion
(RMSD / mean voxel of that sum):

{sum_md}

## Table III and Fig. 2 — motion modelled in OSEM (mixed acquisition, two states at every view)

Relative RMSE (scaled by counts: RMSE / mean voxel of the truth) against the reconstruction that
models the true motion; the absolute RMSE follows.

{rmse_md}

{rmse_abs_md}

![Fig. 2](fig2_mc.png)

## Cardiac views — the motion-modelled reconstructions of Fig. 2

Short axis (apex → base), vertical and horizontal long axis (AHA/ASNC orientation,
docs/compare.md) at {LABEL.get(cardiac_case, cardiac_case)}, replicate 0; the LV frame from
configuration 1's LV-wall label; the figure states the slice spacing and the colour scaling.

![Cardiac views](fig_cardiac.png)
"""
    results = {
        "estimates": estimates + cut_estimates,
        "rmse": rmse_results,
        "rmsd": sum_results,
        "statistics": {"estimates": tables, "comparisons": comparisons},
        "conditioning": cond,
        "mu_estimates": mu_rows,
        "mu_statistics": mu_tables,
        "fov_statistics": fov_stats,
        "claims": [c.as_dict() for c in claims],
        "truth_matrix": truth.matrix.tolist(),
        "replicates": n_rep,
        "parameters": {
            **study_parameters(p, ("size", "views", "iterations", "subsets", "noisy", "replicates", "seed")),
            "axial_fov_mm": p.get("axial_fov_mm"),
        },
    }
    write_outputs(
        ctx,
        study=STUDY,
        report_md=md,
        results=results,
        figures={**figures, "fig_cardiac": fig_cardiac},
    )


__all__ = ["report"]
