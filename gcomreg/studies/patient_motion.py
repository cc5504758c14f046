"""The patient-motion study (``workflows/patient_motion.yaml``): motion inside one acquisition.

Beyond the paper (its limitation: GCOM needs an angularly complete image of every motion state).
The MCAT phantom steps once (about 1 cm and 5°) or twice during one 180° acquisition, at views
drawn per replicate (:func:`step_views`); ``gcomreg estimate-projections`` estimates each
segment's motion from the projections with the segments given or detected. The report gives the
motion errors per replicate (mean ± SD, range), the detected step views, the false steps on
motion-free data, the recon-mc RMSE against the true-motion reconstruction, the Cramér–Rao lower
bounds of the fit (which degrees of freedom the segment's arc leaves weak; lower bounds, not the
errors' size: the report gives the measured ratio), slices and LV polar maps. The unit of
replication is the acquisition: the segments of one acquisition are clustered in every interval.
"""

from __future__ import annotations

import hashlib
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from gcomreg.errors import InputError
from gcomreg.io.images import read_volume, write_projection_file
from gcomreg.io.labels import read_labels
from gcomreg.io.motionfile import MotionRecord, MotionSet, read_motion_file, write_motion_file
from gcomreg.io.projections import read_schedule
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.report.figures import grid_figure, polar_figure
from gcomreg.report.polar import find_lv, polar_map
from gcomreg.schedule import step_views as schedule_step_views
from gcomreg.schedule import view_states
from gcomreg.simulate.acquisition import center_of_mass_mm
from gcomreg.studies.common import ObjectRegion, by_case, image_rmse, md_table, study_parameters, write_outputs
from gcomreg.studies.stats import cluster_bootstrap_mean
from gcomreg.volume import check_same_grid

STUDY = "patient_motion"
#: The seed of the report's cluster-bootstrap intervals (reproducible reports).
CI_SEED = 2006
#: How the data are simulated: always with the reconstruction's own projector (the study has no
#: ``oversample`` variable yet), which the report states.
FORWARD_MODEL = (
    "**Forward model: the reconstruction's own projector** (the inverse crime; `oversample: 1` in the other "
    "studies' terms). The acquisition step projects the phantom (3³ sub-samples per voxel) with the "
    "reconstruction's rotation-based projector on the reconstruction's grid; this study has no `oversample` "
    "variable, so its figures are not measured at the default independent forward model (`oversample: 2`)."
)

#: The moves, about the heart's centre of mass: state 1 about 1 cm and 5° from the reference pose;
#: state 2 (the two-step variant) a further move back and sideways.
STATE1 = {"rotation_deg": (2.0, -3.0, 3.5), "translation_mm": (6.0, -5.0, 6.0)}
STATE2 = {"rotation_deg": (-3.0, 1.0, 6.0), "translation_mm": (-4.0, 7.0, 9.0)}


def _motion(spec: dict[str, tuple[float, float, float]], center: np.ndarray) -> RigidMotion:
    return RigidMotion.from_euler(spec["rotation_deg"], translation_mm=spec["translation_mm"], center_mm=center)


def states(ctx: Any) -> None:
    """Write the motion states (reference → state, world mm) of the one- and two-step cases,
    described about the heart's centre of mass (``inputs["heart"]``)."""
    c = center_of_mass_mm(read_volume(ctx.inputs["heart"]))
    cc = (float(c[0]), float(c[1]), float(c[2]))
    m1, m2 = _motion(STATE1, c), _motion(STATE2, c)
    for key, motions in (("one", [RigidMotion.identity(), m1]), ("two", [RigidMotion.identity(), m1, m2])):
        frames = [
            MotionRecord(motion=m, index=k, moving=f"pose{k}", method="truth", center_mm=cc)
            for k, m in enumerate(motions)
        ]
        write_motion_file(
            ctx.outputs[key],
            MotionSet(frames=frames, reference="pose0", extra={"source": "patient_motion study states"}),
        )


def step_views(case: str, replicate: int, *, views: int, seed: int | str) -> tuple[int, ...]:
    """The step view(s) of replicate ``replicate``: ``case`` ``"one"`` a view drawn uniformly from
    the middle half of the acquisition (15–45 of 60), ``"two"`` one from 20–40 % and one from
    55–80 % of it (12–24 and 33–48 of 60); ``"static"`` none. Seeded by ``seed`` and ``replicate``
    (the same for every profile size)."""
    if case == "static":
        return ()
    base = seed if isinstance(seed, int) else zlib.crc32(str(seed).encode())
    rng = np.random.default_rng([int(base), int(replicate), 1 if case == "one" else 2])
    if case == "one":
        return (int(rng.integers(round(views / 4), round(3 * views / 4) + 1)),)
    if case == "two":
        k1 = int(rng.integers(round(0.2 * views), round(0.4 * views) + 1))
        k2 = int(rng.integers(round(0.55 * views), round(0.8 * views) + 1))
        return (k1, k2)
    raise InputError(f"unknown case {case!r} (one, two, static)")


def _counts(value: object) -> float:
    """``1M``, ``0.5M``, ``100k`` or a number → counts."""
    text = str(value).strip()
    scale = {"k": 1e3, "K": 1e3, "M": 1e6}.get(text[-1:], 1.0)
    return float(text[:-1] if scale != 1.0 else text) * scale


def text_seed(text: str) -> int:
    """The integer seed of a text seed, as ``simulate --seed TEXT`` makes it (SHA-256, first 8
    bytes, little-endian; digits alone are the number)."""
    t = text.strip()
    if t.isdigit():
        return int(t)
    return int.from_bytes(hashlib.sha256(t.encode("utf-8")).digest()[:8], "little")


def acquire(ctx: Any) -> None:
    """The acquisition of one replicate (``params``: replicate, case one | two | static, size,
    views, arc, start, counts, seed), as ``simulate acquisition mcat --schedule-kind step
    --step-at-views K…`` makes it (supersample 3, the reconstruction's projector, seed
    ``SEED-CASE-rR``), with the step views of :func:`step_views`: writes the projections
    (``outputs["output"]``) and the schedule (``outputs["schedule"]``; its states are the true
    motions). ``inputs[case]``: the states file of the one- and two-step cases."""
    from gcomreg.io.projections import write_schedule
    from gcomreg.simulate.acquisition import acquisition_geometry, simulate_phantom_acquisition
    from gcomreg.system.projector import SpectProjector

    pr = ctx.params
    case, r = str(pr["case"]), int(pr["replicate"])
    size, views = int(pr["size"]), int(pr["views"])
    g = acquisition_geometry(
        n_u=size,
        n_v=size,
        bin_mm=400.0 / size,
        n_views=views,
        arc_deg=float(pr["arc"]),
        heads=1,
        start_deg=float(pr["start"]),
        radius_mm=250.0,
    )
    ks = step_views(case, r, views=views, seed=pr["seed"])
    if ks:
        frames = read_motion_file(ctx.inputs[case]).frames
        states = [(f.moving or f"state{k}", f.motion) for k, f in enumerate(frames)]
    else:
        states = [("config1", RigidMotion.identity())]
    base = SpectProjector(g)
    acq = simulate_phantom_acquisition(
        "mcat",
        states,
        g,
        projector_for=lambda mu: base.with_mu_map(mu.data),
        schedule_kind="step" if ks else "alternating",
        step_at=ks,
        counts_heart=_counts(pr["counts"]),
        seed=text_seed(f"{pr['seed']}-{case}-r{r}"),
    )
    write_projection_file(ctx.outputs["output"], acq.simulated.projections)
    write_schedule(ctx.outputs["schedule"], acq.schedule)


def _object_rmse(image: Any, truth: np.ndarray) -> float:
    """RMSE against the phantom's activity after the least-squares scale (images in counts,
    the phantom in relative units), relative to the mean activity of the object's voxels."""
    x = image.data.astype(np.float64)
    t = truth.astype(np.float64)
    k = float((x * t).sum() / max(float((x * x).sum()), 1e-30))
    return float(np.sqrt(np.mean((k * x - t) ** 2)) / t[t > 0].mean())


def _summary(values: list[float]) -> str:
    if not values:
        return "–"
    a = np.asarray(values, dtype=float)
    sd = float(a.std(ddof=1)) if a.size > 1 else 0.0
    return f"{a.mean():.2f} ± {sd:.2f} ({a.min():.2f}–{a.max():.2f})"


def report(ctx: Any) -> None:
    region = ObjectRegion.from_image(ctx.inputs["object"], threshold=0.05)
    activity = read_volume(ctx.inputs["activity"]).data

    def get(name: str) -> dict[tuple[int, str], Path]:
        return {
            (int(k[0]), str(k[1])): v
            for k, v in by_case(ctx.inputs[name], ctx.input_matrix[name], ("replicate", "case")).items()
        }

    schedules, given, detect = get("schedule"), get("given"), get("detect")
    mcs = {m: get(f"{m}_mc") for m in ("none", "true", "given", "detect")}
    cases = sorted(k for k in schedules if k[1] != "static")
    estimates: list[dict[str, Any]] = []
    detections: list[dict[str, Any]] = []
    rmse: list[dict[str, Any]] = []
    est_rows, det_rows, rmse_rows, weak_rows = [], [], [], []
    errs: dict[str, list[Any]] = {
        f"{mode}_{what}": [] for mode in ("given", "detect") for what in ("rot", "disp", "acq")
    }
    bounds: list[dict[str, Any]] = []
    rmse_ratio: dict[str, list[float]] = {"none": [], "given": [], "detect": []}
    images: list[tuple[str, dict[str, Any]]] = []
    for r, fam in cases:
        true_sched = read_schedule(schedules[(r, fam)])  # its states: the true motions, state 0 the identity
        truths = list(true_sched.states)
        true_steps = list(schedule_step_views(view_states(true_sched)))
        case = f"{fam}-step r{r} (K={','.join(map(str, true_steps))})"
        for mode, files in (("given", given), ("detect", detect)):
            ms = read_motion_file(files[(r, fam)])
            info = ms.extra.get("estimate_projections", {})
            if mode == "detect":
                found = [int(v) for v in info.get("step_at_views", [])]
                ok = len(found) == len(true_steps) and all(
                    abs(a - b) <= 1 for a, b in zip(found, true_steps, strict=True)
                )
                det = info.get("detection", {})
                detections.append(
                    {
                        "study": STUDY,
                        "case": f"{fam}-step",
                        "replicate": r,
                        "true_steps": true_steps,
                        "detected_steps": found,
                        "within_one_view": ok,
                        "ranges_95": det.get("ranges_95"),
                        "delta_chi2": det.get("delta_chi2"),
                    }
                )
                det_rows.append(
                    [
                        case,
                        ",".join(map(str, true_steps)),
                        ",".join(map(str, found)) or "none",
                        "yes" if ok else "NO",
                        ", ".join(f"{c:.0f}" for c in det.get("delta_chi2", [])),
                    ]
                )
                if len(ms.frames) != len(truths):
                    continue  # a wrong number of segments: no state-by-state errors
            for s in range(1, len(truths)):
                rec = ms.frames[s]
                e = motion_error(rec.motion, truths[s], points_mm=region.points_mm, center_mm=region.center_mm)
                n_views = int(rec.extra.get("views", 0))
                estimates.append(
                    {
                        "study": STUDY,
                        "case": f"{fam}-step state {s}",
                        "method": f"projections ({mode})",
                        "matrix": rec.motion.matrix,
                        "truth_matrix": truths[s].matrix,
                        "rotation_error_deg": e.rotation_error_deg,
                        "mean_displacement_error_mm": e.mean_displacement_error_mm,
                        "segment_views": n_views,
                        "step_at_views": true_steps,
                        "replicate": r,
                    }
                )
                est_rows.append(
                    [case, s, mode, n_views, round(e.rotation_error_deg, 3), round(e.mean_displacement_error_mm, 3)]
                )
                if n_views >= int(ctx.params["views"]) / 3:
                    errs[f"{mode}_rot"].append(e.rotation_error_deg)
                    errs[f"{mode}_disp"].append(e.mean_displacement_error_mm)
                    errs[f"{mode}_acq"].append(f"{fam}-r{r}")
                if mode == "given":
                    sd_r = rec.extra.get("cramer_rao_sd_rotation_deg") or [float("nan")] * 3
                    sd_t = rec.extra.get("cramer_rao_sd_translation_mm") or [float("nan")] * 3
                    c = np.asarray(
                        rec.center_mm, dtype=float
                    )  # the fit's centre: the bounds' translations are about it
                    t_err = float(np.linalg.norm(rec.motion.apply(c) - truths[s].apply(c)))
                    bound_r = float(np.sqrt(np.sum(np.square(sd_r))))
                    bound_t = float(np.sqrt(np.sum(np.square(sd_t))))
                    ratio_r, ratio_t = e.rotation_error_deg / bound_r, t_err / bound_t
                    bounds.append(
                        {
                            "case": f"{fam}-step state {s}",
                            "replicate": r,
                            "segment_views": n_views,
                            "cramer_rao_sd_rotation_deg": [float(v) for v in sd_r],
                            "cramer_rao_sd_translation_mm": [float(v) for v in sd_t],
                            "rotation_error_deg": e.rotation_error_deg,
                            "translation_error_at_center_mm": t_err,
                            "rotation_error_over_bound": ratio_r,
                            "translation_error_over_bound": ratio_t,
                        }
                    )
                    weak_rows.append(
                        [
                            case,
                            s,
                            n_views,
                            *[round(float(v), 3) for v in sd_r],
                            *[round(float(v), 3) for v in sd_t],
                            round(ratio_r, 1),
                            round(ratio_t, 1),
                        ]
                    )
        recs = {m: read_volume(mcs[m][(r, fam)]) for m in ("none", "true", "given", "detect")}
        row: list[Any] = [case]
        for m in ("none", "given", "detect"):
            err_abs, rel = image_rmse(recs[m], recs["true"])
            rmse.append(
                {
                    "study": STUDY,
                    "case": f"{fam}-step",
                    "replicate": r,
                    "reconstruction": m,
                    "truth": "true-motion recon-mc",
                    "rmse": err_abs,
                    "relative_rmse": rel,
                }
            )
            row.append(rel)
        # The goal: the corrected recon-mc's error against the phantom within 1.5x the true-motion one's.
        obj = {m: _object_rmse(recs[m], activity) for m in ("true", "none", "given", "detect")}
        for m in ("none", "given", "detect"):
            rmse_ratio[m].append(obj[m] / obj["true"])
            rmse.append(
                {
                    "study": STUDY,
                    "case": f"{fam}-step",
                    "replicate": r,
                    "reconstruction": m,
                    "truth": "phantom activity (scaled)",
                    "relative_rmse": obj[m],
                    "ratio_to_true_motion": obj[m] / obj["true"],
                }
            )
        row += [obj["true"], obj["none"] / obj["true"], obj["given"] / obj["true"], obj["detect"] / obj["true"]]
        rmse_rows.append(row)
        images.append((case, recs))

    # motion-free acquisitions: no step may be found
    false_steps = []
    for (r, fam), path in sorted(detect.items()):
        if fam != "static":
            continue
        info = read_motion_file(path).extra.get("estimate_projections", {})
        found = [int(v) for v in info.get("step_at_views", [])]
        false_steps.append(found)
        detections.append(
            {
                "study": STUDY,
                "case": "motion-free",
                "true_steps": [],
                "detected_steps": found,
                "within_one_view": not found,
                "replicate": r,
            }
        )
        det_rows.append(
            [f"motion-free r{r}", "none", ",".join(map(str, found)) or "none", "yes" if not found else "NO", ""]
        )

    # figures: transaxial slices through the heart, and LV polar maps, of the first case
    first_case, first = images[0]
    labels = read_labels(ctx.inputs["labels"])
    check_same_grid(labels.volume, first["true"], what="the label image and the reconstructions")
    order = [
        ("true", "true motion"),
        ("none", "no correction"),
        ("given", "segments given"),
        ("detect", "segments detected"),
    ]
    at = center_of_mass_mm(read_volume(ctx.inputs["object"]))
    fig_slices = grid_figure(
        [[first[m] for m, _ in order]], row_titles=[first_case], col_titles=[t for _, t in order], at_mm=at, scale="all"
    )
    lv_mask = labels.mask("lv_wall")
    geometry = find_lv(first["true"], mask=lv_mask)
    maps = []
    base_mm = None
    for m, _ in order:
        pm = polar_map(first[m].with_data(np.where(lv_mask, first[m].data, 0.0)), geometry=geometry, base_mm=base_mm)
        base_mm = pm.geometry.length_mm if base_mm is None else base_mm
        maps.append(pm)
    fig_polar = polar_figure(maps, [t for _, t in order])

    n_static = len(false_steps)
    n_false = sum(1 for f in false_steps if f)
    n_det_ok = sum(1 for d in detections if d["true_steps"] and d["within_one_view"])
    n_det = sum(1 for d in detections if d["true_steps"])
    min_views = int(np.ceil(int(ctx.params["views"]) / 3))

    def cluster_line(mode: str, what: str, unit: str, goal: float) -> tuple[str, dict[str, Any]]:
        v, acq = errs[f"{mode}_{what}"], errs[f"{mode}_acq"]
        if not v:
            return "–", {}
        mean = cluster_bootstrap_mean(v, acq, seed=CI_SEED)
        within = cluster_bootstrap_mean([float(x <= goal) for x in v], acq, seed=CI_SEED)
        rec = {"mean": mean.as_dict(), "fraction_within_goal": within.as_dict(), "goal": goal, "unit": unit}
        text = (
            f"{_summary(v)} {unit}; mean {mean.text()} {unit} (95 % cluster-bootstrap CI over "
            f"{mean.n_clusters} acquisitions, {mean.n_values} segments); within {goal:g} {unit} "
            f"{sum(x <= goal for x in v)} of {len(v)} (fraction {within.text()})"
        )
        return text, rec

    goal_records: dict[str, Any] = {}
    goal_lines = []
    for mode, title in (("given", "Segments given"), ("detect", "Segments detected")):
        for what, unit, goal, name in (
            ("rot", "deg", 1.0, "rotation error"),
            ("disp", "mm", 1.0, "mean displacement error"),
        ):
            text, goal_records[f"{mode}_{what}"] = cluster_line(mode, what, unit, goal)
            v = errs[f"{mode}_{what}"]
            verdict = (
                ""
                if not v
                else (
                    " **met**"
                    if all(x <= goal for x in v)
                    else f" **missed** in {sum(x > goal for x in v)} of {len(v)}"
                )
            )
            goal_lines.append(
                f"- {title}, {name} of each moving segment of ≥ {min_views} views (goal ≤ {goal:g} {unit}):"
                f"{verdict}. {text}."
            )
    ratios_r = [b["rotation_error_over_bound"] for b in bounds if np.isfinite(b["rotation_error_over_bound"])]
    ratios_t = [b["translation_error_over_bound"] for b in bounds if np.isfinite(b["translation_error_over_bound"])]
    bound_line = (
        f"- Errors over the Cramér–Rao bounds (segments given, every moving segment): rotation error / √(Σ σ²) "
        f"median {np.median(ratios_r):.3g} (range {min(ratios_r):.3g}–{max(ratios_r):.3g}), translation error at the "
        f"fit's centre / √(Σ σ²) median {np.median(ratios_t):.3g} (range {min(ratios_t):.3g}–{max(ratios_t):.3g}); "
        "1 would mean the bounds were the errors' size."
        if ratios_r and ratios_t
        else "- Errors over the Cramér–Rao bounds: –"
    )
    goals = [
        *goal_lines,
        f"- Detection within ±1 view of every true step: {n_det_ok} of {n_det} acquisitions; false steps on "
        f"motion-free data: {n_false} of {n_static} replicates.",
        f"- recon-mc relative RMSE against the true-motion recon-mc: no correction "
        f"{_summary([r[1] for r in rmse_rows])}, segments given {_summary([r[2] for r in rmse_rows])}, "
        f"segments detected {_summary([r[3] for r in rmse_rows])}.",
        f"- RMSE against the phantom over that of the true-motion recon-mc (goal ≤ 1.5): no correction "
        f"{_summary(rmse_ratio['none'])}, segments given {_summary(rmse_ratio['given'])}, segments detected "
        f"{_summary(rmse_ratio['detect'])}.",
        bound_line,
    ]
    md = [
        "# Patient motion inside one acquisition (estimate-projections)",
        "",
        f"MCAT phantom, {ctx.params['size']}³, {ctx.params['views']} views over 180° (LPO 45° → RAO 45°), "
        f"1M counts in the heart, {ctx.params['rounds']} rounds of fit ⇄ recon-mc. State 1: rotation "
        f"{STATE1['rotation_deg']}° (Euler) and translation {STATE1['translation_mm']} mm about the heart's "
        f"centre of mass; state 2 (two-step variant): {STATE2['rotation_deg']}°, {STATE2['translation_mm']} mm. "
        "Errors: rotation angle of R_trueᵀR_est, mean displacement over the heart's voxels.",
        "",
        FORWARD_MODEL,
        "",
        "**Unit of replication: the acquisition.** Each replicate has three acquisitions (one step, two steps, "
        "motion-free), each with its own Poisson seed and step views: they are independent. The segments of one "
        "acquisition are not: they share its noise and its reference image, estimated jointly. So the intervals "
        "below resample whole acquisitions (cluster bootstrap, percentile, 10 000 resamples, seed "
        f"{CI_SEED}); a goal on every segment is **met** when every segment of the run meets it, and the "
        "interval on the fraction within the goal says how far that generalises.",
        "",
        "## Summary (mean ± SD (range) over the segments; intervals over the acquisitions)",
        "",
        *goals,
        "",
        "## Motion errors per state",
        "",
        md_table(["case", "state", "segments", "views", "rot. err. (deg)", "mean displ. err. (mm)"], est_rows),
        "",
        "## Detected steps",
        "",
        md_table(["acquisition", "true step views", "detected", "within ±1", "Δχ² of each step"], det_rows),
        "",
        "## recon-mc RMSE",
        "",
        md_table(
            [
                "case",
                "no correction",
                "segments given",
                "segments detected",
                "true motion vs phantom",
                "no corr. / true",
                "given / true",
                "detected / true",
            ],
            rmse_rows,
        ),
        "",
        "Columns 2–4: relative RMSE against the true-motion recon-mc. Columns 5–8: relative RMSE against the "
        "phantom's activity (least-squares scale) of the true-motion recon-mc, and each reconstruction's over it "
        "(the goal: at most 1.5 with the estimated motion).",
        "",
        "## What the arc leaves weak: Cramér–Rao lower bounds of the final fit (segments given)",
        "",
        "Cramér–Rao SDs of the rotation vector (deg, about x, y, z) and of the translation (mm, about the fit's "
        "centre) at the solution, for the segment's views with the reference image held fixed "
        "(`cramer_rao_sd_rotation_deg`, `cramer_rao_sd_translation_mm` in the motion file). They are **lower "
        "bounds**, not the errors' SDs: the reference image is estimated from the same data and can absorb part of "
        "a segment's motion along the directions its arc does not see, so the errors are larger. They rank the "
        "weak degrees of freedom. The last two columns: the measured error over the bound (rotation angle / "
        "√(Σ σ²), translation error at the fit's centre / √(Σ σ²)).",
        "",
        md_table(
            [
                "case",
                "state",
                "views",
                "σ rot x",
                "σ rot y",
                "σ rot z",
                "σ tx",
                "σ ty",
                "σ tz",
                "rot. err. / bound",
                "transl. err. / bound",
            ],
            weak_rows,
        ),
        "",
        "Figures: fig_slices.png (transaxial slices through the heart, first case), fig_polar.png (LV polar maps).",
        "",
    ]
    write_outputs(
        ctx,
        study=STUDY,
        report_md="\n".join(md),
        results={
            "estimates": estimates,
            "detections": detections,
            "rmse": rmse,
            "goals": goal_records,
            "cramer_rao_bounds": bounds,
            "unit_of_replication": "acquisition",
            "parameters": study_parameters(ctx.params, ("size", "views", "rounds")),
        },
        figures={"slices": fig_slices, "polar": fig_polar},
    )
