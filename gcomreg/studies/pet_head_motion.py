"""Report of the dynamic PET head-motion study (``workflows/pet_head_motion.yaml``), and its peers.

The data: the dynamic brain phantom (:mod:`gcomreg.simulate.brain_phantom`; image domain, no PET physics),
30 frames of 10 s to 5 min, the head drifting and jumping, at two count levels (``doses``), each
replicate with its own noise and its own head motion; the same phantom motion-free for the
time-activity curves. Every method estimates every frame against the late-mean reference (each
builds its own; elastix and ANTs register to the reference image of ``gcom + refine``).

Per frame, the error is the mean displacement (mm) over the brain's voxels between the estimated
motion and the true one, relative to the true pose of the frame the reference has (its anchor):
``T_k · T_anchor⁻¹``. Region time-activity curves are region means (core masks: voxels at least
90 % inside the region, at the reference's pose) of the frames moved back, against the same
regions of the motion-free series. Goals of issue 23 and how each is measured: docs/studies.md.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcomreg.compensate.summation import correct_series
from gcomreg.io.atomic import atomic_write_text
from gcomreg.io.dynamic import read_dynamic
from gcomreg.io.elastix import RIGID_REGISTRATION
from gcomreg.io.lps import ras_to_lps
from gcomreg.io.motionfile import MotionRecord, MotionSet, read_motion_file, write_motion_file
from gcomreg.motion import RigidMotion, mean_displacement_mm, rotation_error_deg
from gcomreg.report.frames import error_counts_figure, motion_traces_figure, tac_figure
from gcomreg.simulate.brain_phantom import BRAIN_REGIONS, HEAD_CENTER_MM, region_fractions
from gcomreg.studies.common import study_parameters, write_outputs
from gcomreg.studies.replicates import (
    COMPARISON_NOTE,
    Claim,
    Component,
    claim_test,
    claims_markdown,
    comparison_table,
    decide,
    labelled,
    replicate_note,
    stats_table,
    verdict_rule,
)
from gcomreg.studies.stats import cluster_bootstrap_mean, group_by, paired_by, summarize
from gcomreg.volume import grid_points_mm

STUDY = "pet_head_motion"
#: The goals of issue 23.
GOAL_COUNTS = 4e5
GOAL_MM = 1.0
GOAL_FRACTION = 0.95
GOAL_TAC_PERCENT = 2.0
#: The seed of the report's cluster-bootstrap intervals (reproducible reports).
CI_SEED = 2023
#: Regions whose time-activity curves are compared.
TAC_REGIONS = ("grey_matter", "white_matter", "cerebellum", "striatum_left", "thalamus_right")
#: Brain regions (labels) whose voxels the mean displacement is averaged over.
BRAIN = (
    "grey_matter",
    "white_matter",
    "cerebellum",
    "brain_stem",
    "striatum_right",
    "striatum_left",
    "thalamus_right",
    "thalamus_left",
    "ventricle_right",
    "ventricle_left",
)

#: elastix rigid registration of one frame to the reference: Euler transform, normalised correlation
#: (insensitive to the frames' different scales), three resolutions.
ELASTIX_PARAMS = RIGID_REGISTRATION.format(metric="AdvancedNormalizedCorrelation", iterations="{iterations}")


# ----------------------------------------------------------------------------- peers
def _elastix_motion(tp: Path) -> RigidMotion:
    """elastix's TransformParameters.0.txt (Euler, LPS, fixed → moving) as a RAS motion."""
    text = tp.read_text()

    def values(key: str) -> list[float]:
        m = re.search(rf"\({key} ([^)]*)\)", text)
        if m is None:
            raise ValueError(f"{tp}: no {key}")
        return [float(v) for v in m.group(1).split()]

    rx, ry, rz, tx, ty, tz = values("TransformParameters")
    center = np.array(values("CenterOfRotationPoint"))
    c, s = np.cos, np.sin
    mx = np.array([[1, 0, 0], [0, c(rx), -s(rx)], [0, s(rx), c(rx)]])
    my = np.array([[c(ry), 0, s(ry)], [0, 1, 0], [-s(ry), 0, c(ry)]])
    mz = np.array([[c(rz), -s(rz), 0], [s(rz), c(rz), 0], [0, 0, 1]])
    zyx = re.search(r'\(ComputeZYX "true"\)', text) is not None
    r = mz @ my @ mx if zyx else mz @ mx @ my
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = np.array([tx, ty, tz]) + center - r @ center
    return RigidMotion.from_matrix(ras_to_lps(m), orthonormalize=True)


def _peer_file(path: Path, peer: str, motions: list[RigidMotion | None], series_path: Path, seconds: float) -> None:
    recs = [
        MotionRecord(
            motion=m if m is not None else RigidMotion.identity(),
            index=k,
            moving=f"{series_path}#{k}",
            method=peer if m is not None else "excluded",
            extra={"status": "estimated" if m is not None else "excluded"},
        )
        for k, m in enumerate(motions)
    ]
    write_motion_file(path, MotionSet(recs, reference="reference.nii.gz", extra={"peer": peer, "seconds": seconds}))


def _unavailable(path: Path, peer: str, why: str) -> None:
    atomic_write_text(path, json.dumps({"schema": "gcomreg-peer-unavailable/1", "peer": peer, "note": why}) + "\n")


def elastix_frames(ctx: Any) -> None:
    """A ``python:`` step: elastix (the Debian binary) registers every frame of ``series`` to
    ``reference``; writes a motion file (or, without elastix, a note the report shows)."""
    import time

    out = Path(ctx.outputs["motion"])
    exe = shutil.which("elastix")
    if exe is None:
        _unavailable(out, "elastix", "elastix is not installed (scripts/install-system-tools.sh --bench)")
        return
    series = read_dynamic(ctx.inputs["series"])
    from gcomreg.io.nifti import write_nifti

    motions: list[RigidMotion | None] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "p.txt").write_text(ELASTIX_PARAMS.format(iterations=int(ctx.params.get("iterations", 250))))
        for k, v in enumerate(series.volumes):
            if not np.any(v.data > 0):
                motions.append(None)
                continue
            write_nifti(d / "f.nii.gz", v)
            od = d / f"o{k}"
            od.mkdir()
            cmd = [exe, "-f", str(ctx.inputs["reference"]), "-m", str(d / "f.nii.gz"), "-p", str(d / "p.txt")]
            run = subprocess.run([*cmd, "-out", str(od), "-threads", "1"], capture_output=True, text=True)
            motions.append(_elastix_motion(od / "TransformParameters.0.txt") if run.returncode == 0 else None)
    _peer_file(out, "elastix", motions, Path(ctx.inputs["series"]), time.perf_counter() - t0)


def ants_frames(ctx: Any) -> None:
    """A ``python:`` step: ANTs (antspyx, an optional extra) rigid registration of every frame to the
    reference; without antspyx, a note the report shows."""
    import time

    out = Path(ctx.outputs["motion"])
    try:
        import ants
    except ImportError:
        _unavailable(out, "ants", "antspyx is not installed (pip install antspyx: an optional peer)")
        return
    series = read_dynamic(ctx.inputs["series"])
    fixed = ants.image_read(str(ctx.inputs["reference"]))
    motions: list[RigidMotion | None] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        from gcomreg.io.itk import read_itk_mat
        from gcomreg.io.nifti import write_nifti

        for v in series.volumes:
            if not np.any(v.data > 0):
                motions.append(None)
                continue
            write_nifti(Path(tmp) / "f.nii.gz", v)
            mov = ants.image_read(str(Path(tmp) / "f.nii.gz"))
            reg = ants.registration(fixed, mov, type_of_transform="Rigid")
            motions.append(read_itk_mat(reg["fwdtransforms"][0]))
    _peer_file(out, "ants", motions, Path(ctx.inputs["series"]), time.perf_counter() - t0)


# ----------------------------------------------------------------------------- report
def _masks(shape: tuple[int, int, int], affine: np.ndarray, pose: RigidMotion) -> dict[str, np.ndarray]:
    """Core masks (≥ 90 % inside) of the TAC regions, and the brain, at ``pose``."""
    frac = region_fractions(shape, affine, motion=pose, supersample=2)
    names = [r.name for r in BRAIN_REGIONS]
    out = {n: frac[names.index(n)] >= 0.9 for n in TAC_REGIONS}
    out["brain"] = np.sum([frac[names.index(n)] for n in BRAIN], axis=0) >= 0.5
    return out


def _tacs(frames: Sequence[Any], masks: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Region means per frame (NaN for a region with no core voxel on a coarse grid)."""
    return {
        n: np.array([float(f.data[masks[n]].mean()) if masks[n].any() else np.nan for f in frames]) for n in TAC_REGIONS
    }


def report(ctx: Any) -> None:
    """The report step: per-frame errors against counts, the goals over the replicates, TACs."""
    p = ctx.params
    sims = labelled(ctx.inputs["series"], ctx.input_matrix["series"])  # folders of simulate pet-brain
    stills = {
        (c["replicate"], c["dose"]): Path(t) / "pet.nii.gz"
        for c, t in labelled(ctx.inputs["still"], ctx.input_matrix["still"])
    }
    est: dict[tuple[Any, Any, str], Path] = {}
    for key, method in (("gcom_pa", None), ("refine", "refine"), ("elastix", "elastix"), ("ants", "ants")):
        for c, path in labelled(ctx.inputs[key], ctx.input_matrix[key]):
            est[(c["replicate"], c["dose"], method or c["method"])] = Path(path)
    methods = ["none", "gcom", "pa", "refine", "elastix", "ants"]
    notes: list[str] = []
    frame_rows: list[dict[str, Any]] = []
    tac_rows: list[dict[str, Any]] = []
    series_rows: list[dict[str, Any]] = []
    example: dict[str, Any] = {}
    for case, folder in sims:
        r, dose = case["replicate"], case["dose"]
        series = read_dynamic(folder / "pet.nii.gz")
        times = series.require_times("the study")
        truth = read_motion_file(folder / "motion.json")
        true_poses = truth.motions()
        counts = [float(f.extra.get("counts", 0.0)) for f in truth.frames]
        ref_ms = read_motion_file(est[(r, dose, "refine")])
        anchor = int(ref_ms.extra["series"]["reference_frame"])
        A = true_poses[anchor]
        shape, affine = series.volumes[0].shape, series.volumes[0].affine
        masks = _masks(shape, affine, A)
        pts = grid_points_mm(series.volumes[0], masks["brain"])
        still = read_dynamic(stills[(r, dose)])
        still_masks = _masks(shape, affine, RigidMotion.identity())
        tac_still = _tacs(still.volumes, still_masks)
        for method in methods:
            if method == "none":
                motions = [RigidMotion.identity()] * len(series)
                statuses = ["none"] * len(series)
                ms = None
            else:
                path = est[(r, dose, method)]
                doc = json.loads(path.read_text())
                if doc.get("schema") == "gcomreg-peer-unavailable/1":
                    notes.append(f"{method}: {doc['note']}")
                    continue
                ms = read_motion_file(path)
                motions = ms.motions()
                statuses = [str(f.extra.get("status", "estimated")) for f in ms.frames]
                if "series" in ms.extra:
                    # each gcomreg method's reference has the pose of its own anchor frame
                    a_m = int(ms.extra["series"]["reference_frame"])
                else:
                    a_m = anchor
                series_rows.append(
                    {
                        "replicate": r,
                        "dose": dose,
                        "method": method,
                        "seconds": float(ms.extra.get("series", {}).get("seconds", ms.extra.get("seconds", 0.0))),
                    }
                )
            a_pose = true_poses[a_m] if method != "none" else A
            for k, m in enumerate(motions):
                rel_truth = true_poses[k] @ a_pose.inverse()
                err = mean_displacement_mm(m, rel_truth, pts)
                frame_rows.append(
                    {
                        "replicate": r,
                        "dose": dose,
                        "method": method,
                        "frame": k,
                        "counts": counts[k],
                        "start_s": float(times.start_s[k]),
                        "status": statuses[k],
                        "mean_displacement_error_mm": err,
                        "rotation_error_deg": rotation_error_deg(m, rel_truth),
                        "matrix": m.matrix.tolist(),
                        "truth_matrix": rel_truth.matrix.tolist(),
                    }
                )
            if method in ("none", "refine", "elastix", "pa", "gcom"):
                corr = correct_series(series.volumes, motions, interp=str(p.get("interp", "linear")))
                tac = _tacs(corr.frames, masks)
                for n in TAC_REGIONS:
                    for k in range(len(series)):
                        if tac_still[n][k] > 0 and np.isfinite(tac[n][k]):
                            tac_rows.append(
                                {
                                    "replicate": r,
                                    "dose": dose,
                                    "method": method,
                                    "region": n,
                                    "frame": k,
                                    "counts": counts[k],
                                    "percent": 100 * (tac[n][k] / tac_still[n][k] - 1),
                                }
                            )
                if r == 0 and dose == p["doses"][0]:
                    example[method] = (tac, motions)
        if r == 0 and dose == p["doses"][0]:
            example["still"] = tac_still
            example["times"] = series.times
            example["truth"] = [true_poses[k] @ A.inverse() for k in range(len(series))]
    results, md, figs = _summaries(frame_rows, tac_rows, series_rows, example, p, notes)
    write_outputs(ctx, study=STUDY, report_md=md, results=results, figures=figs)


def _goal_records(frame_rows: list[dict[str, Any]], *, estimated_only: bool) -> list[dict[str, Any]]:
    """Per replicate, dose and method: the fraction of frames of ≥ 4·10⁵ counts within 1 mm, and their mean error."""
    out = []
    for (r, dose, method), rows in group_by(frame_rows, ["replicate", "dose", "method"]).items():
        sel = [x for x in rows if x["counts"] >= GOAL_COUNTS and (not estimated_only or x["status"] == "estimated")]
        if not sel:
            continue
        e = np.array([x["mean_displacement_error_mm"] for x in sel])
        out.append(
            {
                "replicate": r,
                "dose": dose,
                "method": method,
                "frames": len(sel),
                "within_1mm": float(np.mean(e <= GOAL_MM)),
                "mean_error_mm": float(e.mean()),
                "p95_error_mm": float(np.percentile(e, 95)),
            }
        )
    return out


def _goal1_verdicts(
    frame_rows: list[dict[str, Any]], summaries: list[dict[str, Any]]
) -> tuple[list[str], list[dict[str, Any]]]:
    """Goal 1 per dose and gcomreg method: the pooled fraction of frames of ≥ 4·10⁵ counts within
    1 mm, with a cluster-bootstrap interval over the series (replicates), and its verdict."""
    lines, out = [], []
    per_rep = {(g["dose"], g["method"]): g for g in summaries if g["measure"].startswith("within")}
    for (dose, method), rows in group_by(frame_rows, ["dose", "method"]).items():
        if method not in ("gcom", "pa", "refine"):
            continue
        sel = [x for x in rows if x["counts"] >= GOAL_COUNTS]
        if not sel:
            continue
        ci = cluster_bootstrap_mean(
            [float(x["mean_displacement_error_mm"] <= GOAL_MM) for x in sel],
            [x["replicate"] for x in sel],
            seed=CI_SEED,
        )
        verdict = "met" if ci.low >= GOAL_FRACTION else ("missed" if ci.high < GOAL_FRACTION else "undecided")
        g = per_rep.get((dose, method))
        spread = f"; per series {g['min']:.3f}–{g['max']:.3f}" if g else ""
        lines.append(
            f"* {method} at dose {dose}: {ci.estimate:.3f} of the {ci.n_values} frames of ≥ 4·10⁵ counts within 1 mm "
            f"(95 % CI {ci.low:.3f}–{ci.high:.3f} over {ci.n_clusters} series{spread}): goal ≥ 0.95 **{verdict}**"
        )
        out.append({"dose": dose, "method": method, "verdict": verdict, **ci.as_dict()})
    return lines, out


def _goal3_claims(goal_all: list[dict[str, Any]]) -> list[Claim]:
    """Goal 3 as claims: each gcomreg method more accurate than elastix (its mean error over a
    series' frames of ≥ 4·10⁵ counts lower), at every dose; Holm across the three methods."""
    claims = []
    for method in ("gcom", "pa", "refine"):
        got = paired_by(goal_all, keys=("dose",), contrast="method", a=method, b="elastix", value="mean_error_mm")
        if not got:
            continue
        comps = [Component(f"dose {g[0]}", c, "mm") for g, c in got.items()]
        claims.append(
            Claim(
                claim=f"{method} estimates the frames more accurately than elastix at every dose (lower mean "
                "displacement error over the frames of ≥ 4·10⁵ counts of a series)",
                source="issue 23, goal 3",
                test=claim_test(comps),
                evidence=f"{method} − elastix: " + "; ".join(c.text(first=method) for c in comps) + ".",
                numbers={c.label: c.comparison.as_dict() for c in comps},
            )
        )
    return decide(claims) if claims else []


def _summaries(
    frame_rows: list[dict[str, Any]],
    tac_rows: list[dict[str, Any]],
    series_rows: list[dict[str, Any]],
    example: dict[str, Any],
    p: dict[str, Any],
    notes: list[str],
) -> tuple[dict[str, Any], str, dict[str, Any]]:
    goal_all = _goal_records(frame_rows, estimated_only=False)
    goal_est = _goal_records(frame_rows, estimated_only=True)
    by = [("dose (scan counts)", "dose"), ("method", "method")]
    cols = [
        ("frames ≥ 4·10⁵ counts", "frames"),
        ("within 1 mm (fraction)", "within_1mm"),
        ("mean error (mm)", "mean_error_mm"),
        ("95th pct error (mm)", "p95_error_mm"),
    ]
    t_all, s_all = stats_table(goal_all, by=by, columns=cols)
    t_est, _ = stats_table(goal_est, by=by, columns=cols)
    peers = sorted({g["method"] for g in goal_all} & {"elastix"})
    pairs = [(m, "elastix") for m in ("gcom", "pa", "refine") if peers]
    cmp_md, cmp = (
        comparison_table(
            goal_all,
            by=[("dose", "dose")],
            contrast="method",
            pairs=pairs,
            measures=[("mean error (mm), frames ≥ 4·10⁵ counts", "mean_error_mm")],
        )
        if pairs
        else ("(elastix not available: no paired comparison)", [])
    )
    # TACs: per replicate, dose, method and region, the mean |%| over frames of ≥ 4·10⁵ counts
    tac_sum = []
    for (r, dose, method, region), rows in group_by(tac_rows, ["replicate", "dose", "method", "region"]).items():
        sel = [abs(x["percent"]) for x in rows if x["counts"] >= GOAL_COUNTS]
        if sel:
            tac_sum.append(
                {
                    "replicate": r,
                    "dose": dose,
                    "method": method,
                    "region": region,
                    "mean_abs_percent": float(np.mean(sel)),
                    "max_abs_percent": float(np.max(sel)),
                }
            )
    t_tac, _ = stats_table(
        tac_sum,
        by=[("dose", "dose"), ("method", "method"), ("region", "region")],
        columns=[("mean |TAC difference| (%)", "mean_abs_percent"), ("max |TAC difference| (%)", "max_abs_percent")],
    )
    t_time, _ = stats_table(
        series_rows, by=[("dose", "dose"), ("method", "method")], columns=[("s per series", "seconds")]
    )
    n_rep = len({x["replicate"] for x in frame_rows})
    verdict, goal1 = _goal1_verdicts(frame_rows, s_all)
    claims = _goal3_claims(goal_all)
    figs = {}
    series_for_fig: dict[str, tuple[Any, Any]] = {}
    for method in ("none", "pa", "refine", "elastix"):
        rows = [x for x in frame_rows if x["method"] == method]
        if rows:
            series_for_fig[method] = (
                [x["counts"] for x in rows],
                [max(x["mean_displacement_error_mm"], 1e-3) for x in rows],
            )
    figs["fig_errors"] = error_counts_figure(series_for_fig, threshold_counts=GOAL_COUNTS, goal_mm=GOAL_MM)
    if "refine" in example:
        from gcomreg.io.confounds import confound_parameters

        t = example["times"]
        figs["fig_traces"] = motion_traces_figure(
            confound_parameters(example["refine"][1], center_mm=HEAD_CENTER_MM),
            start_s=t.start_s,
            duration_s=t.duration_s,
            title="Replicate 0: gcom + refine (frame relative to the reference)",
        )
        figs["fig_tacs"] = _tac_figure(example)
    md = "\n".join(
        [
            "# Dynamic PET head motion (issue 23)",
            "",
            "Data: the dynamic brain phantom, simulated in the image domain (no PET physics: no sinograms, "
            "attenuation or reconstruction; its noise is Poisson counts blurred by the resolution, lower than a "
            "reconstruction's at the same counts). 30 frames (10 s to 5 min, 75 min), head drift and jumps, "
            f"grid {p['size']}³, doses (scan counts) {p['doses']}, {n_rep} replicates (noise and motion each). "
            "Reference: the late mean (each method its own; elastix/ANTs register to gcom+refine's).",
            "",
            "## Goal 1: frames of ≥ 4·10⁵ counts within 1 mm mean displacement in ≥ 95 % of frames",
            "",
            "**Unit of replication: the series** (one replicate at one dose: its own noise and its own head "
            "motion). The frames of one series share its motion, its reference image and its estimates' "
            "errors, so they are not independent samples: every comparison uses one value per series, and the "
            "interval on the fraction of frames within 1 mm resamples whole series (cluster bootstrap, "
            f"percentile, 10 000 resamples, seed {CI_SEED}). Rule (fixed before the runs): the goal is **met** "
            "when the interval's lower end is at least 0.95, **missed** when its upper end is below 0.95, and "
            "**undecided** otherwise.",
            "",
            "All frames of ≥ 4·10⁵ counts (carried frames with the motion they were given):",
            "",
            t_all,
            "",
            "Only the frames each method estimated (not carried):",
            "",
            t_est,
            "",
            *verdict,
            "",
            "## Goal 3: never less accurate than elastix (paired over replicates)",
            "",
            "Each gcomreg method against elastix on the same series: the mean error over the frames of "
            "≥ 4·10⁵ counts of each series (one value per series), paired over the replicates at each dose. "
            "The goal is missed where a claim below is **refuted** (the method significantly less accurate "
            "than elastix at some dose); **confirmed** means significantly more accurate at every dose, "
            "**inconclusive** that neither could be shown.",
            "",
            verdict_rule(),
            "",
            claims_markdown(claims) if claims else "(elastix not available: no claim tested)",
            "",
            COMPARISON_NOTE,
            "",
            cmp_md,
            "",
            replicate_note(n_rep),
            "",
            "## Goal 2: region TACs within 2 % of the motion-free ones",
            "",
            f"Frames moved back with `{p.get('interp', 'linear')}` interpolation; core region masks; frames of "
            "≥ 4·10⁵ counts; the motion-free series has its own noise, so the difference holds noise as well.",
            "",
            t_tac,
            "",
            "## Time per series (this machine; inflated when busy, for decisions only)",
            "",
            t_time,
            "",
            *(f"* {n}" for n in dict.fromkeys(notes)),
        ]
    )
    results = {
        "parameters": study_parameters(p, ["size", "replicates", "doses", "seed"]),
        "frames": [{k: v for k, v in x.items() if k not in ("matrix", "truth_matrix")} for x in frame_rows],
        "goal_frames": goal_all,
        "goal_frames_estimated": goal_est,
        "comparisons": cmp,
        "goal_frames_pooled": goal1,
        "claims": [c.as_dict() for c in claims],
        "unit_of_replication": "series (replicate x dose)",
        "tacs": tac_sum,
        "timing": series_rows,
        "notes": list(dict.fromkeys(notes)),
        "estimates": [
            {
                "study": STUDY,
                "case": f"{x['dose']}-frame{x['frame']}",
                "method": x["method"],
                "replicate": x["replicate"],
                "matrix": x["matrix"],
                "truth_matrix": x["truth_matrix"],
                "rotation_error_deg": x["rotation_error_deg"],
                "mean_displacement_error_mm": x["mean_displacement_error_mm"],
            }
            for x in frame_rows
        ],
    }
    return results, md, figs


def _tac_figure(example: dict[str, Any]) -> Any:
    curves = {"motion-free": example["still"]}
    for method in ("none", "refine", "elastix"):
        if method in example:
            curves[method] = example[method][0]
    return tac_figure(
        example["times"].mid_s / 60.0,
        curves,
        regions=("grey_matter", "white_matter"),
        title="Replicate 0: region TACs, corrected against motion-free",
    )


__all__ = ["ELASTIX_PARAMS", "STUDY", "ants_frames", "elastix_frames", "report", "summarize"]
