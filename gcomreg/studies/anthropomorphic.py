"""Report of the anthropomorphic phantom study (``workflows/anthropomorphic.yaml``):
Table IV, Figs. 3–5.

Feng et al. (2006), sec. II.C and III.B. The torso phantom with cardiac insert was acquired in
four positions; the motions of positions 2–4 from the baseline (position 1) were estimated from
the four reconstructions by GCOM points and by principal axes and compared with a Polaris
tracker (Table IV); the reconstructions were summed with and without compensation (Fig. 3); a
mixed acquisition, a new position at every angle, was reconstructed with the tracker's motion,
without compensation and with the GCOM motion (Fig. 4), and their LV polar maps compared
(Fig. 5). The paper's table values did not survive in the text we have; its findings are quoted
beside ours. Here the tracker is simulated (``simulate acquisition --tracker-jitter``), so every
estimate is also compared with the exact motion of the phantom.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcomreg.errors import InputError
from gcomreg.estimate.principal_axes import DEGENERACY_RTOL
from gcomreg.io.images import read_volume
from gcomreg.io.labels import read_labels
from gcomreg.io.motionfile import MotionRecord, MotionSet, read_motion_file, write_motion_file
from gcomreg.metrics import MotionError, motion_error
from gcomreg.motion import RigidMotion, mean_displacement_mm
from gcomreg.report.figures import grid_figure, polar_figure
from gcomreg.report.polar import SEGMENT_NAMES, LvGeometry, PolarMap, find_lv, polar_map
from gcomreg.studies.common import (
    EstimateRow,
    ObjectRegion,
    by_case,
    estimate_row,
    image_rmse,
    md_table,
    timing_lines,
    write_outputs,
)
from gcomreg.volume import Volume, check_same_grid, grid_points_mm

STUDY = "anthropomorphic"

#: Image-based methods of Table IV: motion-file input name → method label.
METHODS = {"gcom": "gcom", "pa": "pa", "refine": "gcom+refine"}
METHOD_TITLE = {"exact": "exact", "tracker": "Polaris (simulated)", "gcom": "GCOM", "pa": "PA",
                "gcom+refine": "GCOM + refine", "none": "no compensation"}

PAPER_TABLE_IV = (
    "the generalized center-of-mass points method more closely approximated the motion as "
    "estimated by Polaris than the principle-axes method in datasets 2 and 4"
)
PAPER_DISCUSSION = (
    "the principle-axes method in most cases gave more accurate estimate of the rotation than our "
    "method. In two of three cases, our method estimated the translations which agreed better with "
    "those measured by the Polaris system than the principle-axes method"
)
PAPER_FIG5 = (
    "In each approach, compensation for the rigid-body motion greatly reduced the motion artifact, "
    "as shown on the polar maps in Fig. 5"
)


def exact_motion(ctx: Any) -> None:
    """Write the exact motions of positions 2..n from position 1 as one motion file.

    ``inputs["truths"]``: the ``motion.json`` of each position's phantom folder (reference pose
    → that position, one frame), position 1 first. Frame ``k-1`` of the output is
    ``M_k · M_1⁻¹`` (position-1 points → position-k points, world mm RAS+), described about
    position 1's centre of mass, in the order ``gcomreg sum`` and ``recon-mc --states-from``
    take frames when a file has one frame fewer than the images (the first is the reference).
    """
    records = [read_motion_file(p).frames[0] for p in ctx.inputs["truths"]]
    base = records[0]
    base_inv = base.motion.inverse()
    frames = [
        MotionRecord(motion=rec.motion @ base_inv, index=k - 1, moving=f"position{k + 1}", method="exact",
                     center_mm=base.center_mm)
        for k, rec in enumerate(records)
        if k > 0
    ]
    write_motion_file(ctx.outputs["motion"], MotionSet(frames=frames, reference="position1",
                                                        extra={"source": "exact phantom motions"}))


@dataclass(frozen=True)
class TableRow:
    """One line of Table IV: a motion (estimated, tracked or exact) of one dataset, with its
    errors against the exact motion (``row``) and its differences from the tracker's motion."""

    row: EstimateRow
    vs_tracker: MotionError

    def results_entry(self) -> dict[str, Any]:
        """The ``estimates`` entry (DESIGN.md), plus the comparison with the tracker and the error
        at the method's own centre (the reference centre of mass for PA and GCOM, which both
        methods map onto the moving one whatever the rotation)."""
        v = self.vs_tracker
        rec = self.row.record
        at_center = mean_displacement_mm(rec.motion, self.row.truth, [rec.center_mm])
        return {
            **self.row.results_entry(),
            "center_mm": list(rec.center_mm),
            "displacement_error_at_center_mm": at_center,
            "rotation_error_vs_tracker_deg": v.rotation_error_deg,
            "translation_error_vs_tracker_mm": v.translation_error_mm,
            "mean_displacement_error_vs_tracker_mm": v.mean_displacement_error_mm,
        }


@dataclass(frozen=True)
class PolarResult:
    """A polar map and its 17 AHA segment means (image units), also in percent of the map's
    maximum (as displayed) and in percent of the mean of the 17 (the map's shape)."""

    name: str
    title: str
    map: PolarMap
    segment_means: dict[int, float]
    segment_percent: dict[int, float]
    segment_shape: dict[int, float]

    @property
    def cv_pct(self) -> float:
        """Non-uniformity: the coefficient of variation of the 17 segment means (percent)."""
        v = np.array(list(self.segment_means.values()))
        return float(100.0 * v.std() / v.mean())


def _table_row(study_row: EstimateRow, tracker: RigidMotion, region: ObjectRegion) -> TableRow:
    vs = motion_error(study_row.record.motion, tracker, points_mm=region.points_mm, center_mm=region.center_mm)
    return TableRow(row=study_row, vs_tracker=vs)


def _exact_row(case: str, truth: MotionRecord, tracker: RigidMotion, region: ObjectRegion) -> TableRow:
    t = truth.motion.translation_mm(region.center_mm)
    r = truth.motion.euler_deg()
    row = EstimateRow(
        study=STUDY, case=case, method="exact", record=truth, truth=truth.motion, rotation_error_deg=0.0,
        mean_displacement_error_mm=0.0, translation_mm=(float(t[0]), float(t[1]), float(t[2])),
        rotation_deg=(float(r[0]), float(r[1]), float(r[2])),
    )
    return _table_row(row, tracker, region)


def table_iv(rows: Sequence[TableRow]) -> str:
    """Table IV layout: translations (cm) and Euler rotations (deg) about the phantom's centre,
    errors against the exact motion and differences from the tracker."""
    body = []
    for t in rows:
        r = t.row
        exact = r.method == "exact"
        tracker = r.method == "tracker"
        body.append([
            r.case.replace("position", ""),
            METHOD_TITLE.get(r.method, r.method),
            *[round(v / 10.0, 3) + 0.0 for v in r.translation_mm],  # + 0.0: no "-0"
            *[round(v, 2) + 0.0 for v in r.rotation_deg],
            None if exact else round(r.rotation_error_deg, 3),
            None if exact else round(r.mean_displacement_error_mm, 3),
            None if tracker else round(t.vs_tracker.rotation_error_deg, 3),
            None if tracker else round(t.vs_tracker.mean_displacement_error_mm, 3),
            r.record.rmsd,
            r.record.extra.get("seconds"),
        ])
    return md_table(["dataset", "motion", "X (cm)", "Y (cm)", "Z (cm)", "Rx (deg)", "Ry (deg)", "Rz (deg)",
                     "rot. err. (deg)", "mean displ. err. (mm)", "rot. vs Polaris (deg)",
                     "displ. vs Polaris (mm)", "RMSD", "time (s)"], body)


def _closer(rows: Sequence[TableRow], key: str) -> list[str]:
    """Datasets where GCOM is closer to the tracker than PA by ``key`` of the difference."""
    out = []
    for case in dict.fromkeys(r.row.case for r in rows):
        got = {r.row.method: getattr(r.vs_tracker, key) for r in rows if r.row.case == case}
        if got["gcom"] < got["pa"]:
            out.append(case.replace("position", ""))
    return out


def _closer_to_exact(rows: Sequence[TableRow], key: str) -> list[str]:
    out = []
    for case in dict.fromkeys(r.row.case for r in rows):
        got = {r.row.method: getattr(r.row, key) for r in rows if r.row.case == case}
        if got["gcom"] < got["pa"]:
            out.append(case.replace("position", ""))
    return out


def _listing(cases: Sequence[str], n: int) -> str:
    if not cases:
        return "none of the datasets"
    if len(cases) == n:
        return "every dataset"
    return "dataset" + ("s " if len(cases) > 1 else " ") + ", ".join(cases)


def _polar(name: str, title: str, volume: Volume, *, geometry: LvGeometry, lv_wall: NDArray[np.bool_],
           base_mm: float | None = None) -> PolarResult:
    """Polar map of ``volume`` sampled within the LV wall mask (zero elsewhere): the rays reach two
    LV radii from the axis, and the hot liver lies within one voxel or two of the inferoseptal wall.
    ``base_mm``: the base's distance from the cap centre (default: found in this image)."""
    pm = polar_map(volume.with_data(np.where(lv_wall, volume.data, 0.0)), geometry=geometry, base_mm=base_mm)
    means = pm.segment_means()
    top = float(np.max(pm.values))
    mean = float(np.mean(list(means.values())))
    pct = {s: 100.0 * v / top for s, v in means.items()}
    shape = {s: 100.0 * v / mean for s, v in means.items()}
    return PolarResult(name=name, title=title, map=pm, segment_means=means, segment_percent=pct, segment_shape=shape)


def _shape_difference(a: PolarResult, b: PolarResult) -> tuple[float, float]:
    """Mean and largest absolute difference of the segment means of two maps, each scaled to the
    mean of its 17 segments (percent of the mean): differences in shape, not in scale or in the
    hottest sample's noise."""
    d = np.abs(np.array([a.segment_shape[s] - b.segment_shape[s] for s in range(1, 18)]))
    return float(d.mean()), float(d.max())


def _check_tracker(tracker: MotionSet, exact: MotionSet, *, source: Path) -> None:
    """The tracker must have measured the positions that were acquired separately: frame 0 the
    baseline, frame k the exact motion of position k + 1 (its ``truth_matrix``, within 1e-6 mm)."""
    if len(tracker.frames) != len(exact.frames) + 1:
        raise InputError(f"{source}: {len(tracker.frames)} tracker frames for {len(exact.frames) + 1} positions")
    for k, truth in enumerate(exact.frames):
        tm = tracker.frames[k + 1].extra.get("truth_matrix")
        if tm is None or not RigidMotion.from_matrix(tm, orthonormalize=True).allclose(truth.motion, atol=1e-6):
            raise InputError(f"{source}: tracker frame {k + 1} is not the pose of {truth.moving} acquired "
                             "separately (the acquisitions and the tracker must use the same states)")


def _table_iv_rows(exact: MotionSet, tracker_path: Path, paths: dict[str, Path], *,
                   region: ObjectRegion) -> tuple[list[TableRow], list[dict[str, Any]]]:
    """Per dataset: the exact motion, the tracker's, and the estimates of ``paths`` (frame k of
    each motion file is dataset k + 2); and the tracker's errors against the exact motion."""
    tracker = read_motion_file(tracker_path)
    rows: list[TableRow] = []
    tracker_errors = []
    for k, truth in enumerate(exact.frames):
        case = str(truth.moving)
        tracked = tracker.frames[k + 1].motion
        rows.append(_exact_row(case, truth, tracked, region))
        tr = estimate_row(STUDY, case, "tracker", tracker_path, truth=truth.motion, region=region, frame=k + 1)
        rows.append(_table_row(tr, tracked, region))
        tracker_errors.append({"study": STUDY, "case": case, "matrix": tr.record.motion.matrix.tolist(),
                               "truth_matrix": truth.motion.matrix.tolist(),
                               "rotation_error_deg": tr.rotation_error_deg,
                               "mean_displacement_error_mm": tr.mean_displacement_error_mm})
        for key, method in METHODS.items():
            er = estimate_row(STUDY, case, method, paths[key], truth=truth.motion, region=region, frame=k)
            rows.append(_table_row(er, tracked, region))
    return rows, tracker_errors


def _eigenvalue_note(pa_path: Path) -> str:
    """A sentence on the baseline's inertia eigenvalues when principal axes are ill-defined."""
    pa = read_motion_file(pa_path).frames[0].extra.get("pa") or {}
    ev = sorted(float(v) for v in pa.get("eigenvalues_reference_mm2") or [])
    if len(ev) != 3:
        return ""
    gap = min(b - a for a, b in itertools.pairwise(ev)) / ev[-1]
    if gap >= DEGENERACY_RTOL:
        return ""
    return (f" The baseline image's inertia eigenvalues are {', '.join(f'{v:.0f}' for v in ev)} mm²: two differ by "
            f"{100 * gap:.1f} % of the largest, so its principal axes are poorly defined and principal-axes "
            "rotations follow the noise.")


def report(ctx: Any) -> None:
    region = ObjectRegion.from_image(ctx.inputs["object"])
    exact_path = Path(ctx.inputs["exact"])
    tracker_path = Path(ctx.inputs["tracker"])
    exact = read_motion_file(exact_path)
    tracker = read_motion_file(tracker_path)
    _check_tracker(tracker, exact, source=tracker_path)
    est = by_case(ctx.inputs["estimates"], ctx.input_matrix["estimates"], "method")
    paths = {"gcom": est["gcom"], "pa": est["pa"], "refine": Path(ctx.inputs["refined"])}

    rows, tracker_errors = _table_iv_rows(exact, tracker_path, paths, region=region)
    estimated = [r for r in rows if r.row.method in METHODS.values()]
    n_sets = len(exact.frames)

    # Fig. 3: the four reconstructions summed; RMSD against the sum with the exact motion.
    recon = by_case(ctx.inputs["recon"], ctx.input_matrix["recon"], "position")
    baseline = read_volume(recon[min(recon)])
    sums = by_case(ctx.inputs["sums"], ctx.input_matrix["sums"], "motion")
    sum_exact = read_volume(sums["exact"])
    sum_imgs = {"none": read_volume(ctx.inputs["sum_none"]), "gcom": read_volume(sums["gcom"]),
                "pa": read_volume(sums["pa"]), "gcom+refine": read_volume(sums["refine"]),
                "tracker": read_volume(ctx.inputs["sum_tracker"])}
    sum_results = []
    for name, img in sum_imgs.items():
        e, rel = image_rmse(img, sum_exact)
        sum_results.append({"study": STUDY, "sum": name, "truth": "sum with the exact motion", "rmsd": e,
                            "relative_rmsd": rel})

    # Fig. 4: the mixed acquisition; RMSE against the reconstruction modelling the tracker's motion.
    mc_tracker = read_volume(ctx.inputs["mc_tracker"])
    mc_est = by_case(ctx.inputs["mc_est"], ctx.input_matrix["mc_est"], "motion")
    mc_imgs = {"none": read_volume(ctx.inputs["mc_none"]), "gcom": read_volume(mc_est["gcom"]),
               "gcom+refine": read_volume(mc_est["refine"]), "exact": read_volume(ctx.inputs["mc_exact"])}
    rmse_results = []
    for name, img in mc_imgs.items():
        e, rel = image_rmse(img, mc_tracker)
        rmse_results.append({"study": STUDY, "reconstruction": name, "truth": "recon-mc with the tracker's motion",
                             "rmse": e, "relative_rmse": rel})

    # Fig. 5: polar maps, one LV geometry (from the tracker-compensated image and the LV wall label).
    labels = read_labels(ctx.inputs["labels"])
    check_same_grid(labels.volume, mc_tracker, what="the label image and the reconstructions")
    lv_mask = labels.mask("lv_wall")
    geometry = find_lv(mc_tracker, mask=lv_mask)
    polar_inputs = [("tracker", "Polaris motion", mc_tracker), ("none", "no compensation", mc_imgs["none"]),
                    ("gcom", "GCOM motion", mc_imgs["gcom"]), ("gcom+refine", "GCOM + refine", mc_imgs["gcom+refine"]),
                    ("exact", "exact motion", mc_imgs["exact"])]
    # The base is found on the tracker-compensated image and shared: in the uncompensated one the
    # search would stop within a few mm of the apex, and its segments would be other rays.
    first = _polar(*polar_inputs[0], geometry=geometry, lv_wall=lv_mask)
    base = first.map.geometry.length_mm
    polars = [first, *[_polar(n, t, v, geometry=geometry, lv_wall=lv_mask, base_mm=base)
                       for n, t, v in polar_inputs[1:]]]
    polar_results = []
    polar_rows = []
    for p in polars:
        mean_d, max_d = _shape_difference(p, polars[0])
        polar_results.append({"study": STUDY, "reconstruction": p.name, "segment_means": p.segment_means,
                              "segment_percent_of_max": p.segment_percent,
                              "segment_percent_of_mean": p.segment_shape, "cv_pct": p.cv_pct,
                              "mean_abs_shape_difference_vs_tracker_pct": mean_d,
                              "max_abs_shape_difference_vs_tracker_pct": max_d})
        pct = np.array([p.segment_percent[s] for s in range(1, 18)])
        polar_rows.append([p.title, float(pct.min()), p.cv_pct, mean_d, max_d])

    # Figures: transaxial slices through the LV wall's centre.
    at = grid_points_mm(labels.volume, lv_mask).mean(axis=0)
    fig3 = grid_figure([[baseline, sum_imgs["none"], sum_imgs["gcom"]]], row_titles=["transaxial"],
                       col_titles=["baseline (position 1)", "sum, no compensation", "sum, GCOM compensation"],
                       at_mm=at, suptitle="Fig. 3: baseline and the sums of the four positions; no postsmoothing")
    fig4 = grid_figure([[mc_tracker, mc_imgs["none"], mc_imgs["gcom"]]], row_titles=["transaxial"],
                       col_titles=["Polaris motion", "no compensation", "GCOM motion"], at_mm=at, scale="all",
                       suptitle="Fig. 4: OSEM of the motion-present data; no postsmoothing")
    fig5 = polar_figure([p.map for p in polars[:3]], [p.title for p in polars[:3]])

    p = ctx.params
    size = int(p["size"])
    closer_md = _closer(estimated, "mean_displacement_error_mm")
    closer_tr = _closer(estimated, "translation_error_mm")
    closer_rot = _closer(estimated, "rotation_error_deg")
    exact_md = _closer_to_exact(estimated, "mean_displacement_error_mm")
    eig_text = _eigenvalue_note(paths["pa"])
    sum_table = md_table(["sum", "RMSD", "relative RMSD"],
                         [[METHOD_TITLE[str(r["sum"])], r["rmsd"], r["relative_rmsd"]] for r in sum_results])
    mc_table = md_table(["reconstruction", "RMSE", "relative RMSE"],
                        [[METHOD_TITLE[str(r["reconstruction"])], r["rmse"], r["relative_rmse"]] for r in rmse_results])
    polar_table = md_table(["reconstruction", "lowest segment (% of max)", "segment CV (%)",
                            "mean abs. diff. vs Polaris (%)", "max abs. diff. vs Polaris (%)"], polar_rows)
    seg_table = md_table(["segment", *[q.title for q in polars]],
                         [[f"{s} {SEGMENT_NAMES[s]}", *[round(q.segment_percent[s], 1) for q in polars]]
                          for s in range(1, 18)])
    jitter = tracker.extra.get("jitter") or {}
    orbit = (f"{float(p['arc']) / float(p['views']):.1f}° each ({float(p['arc']) * int(p['heads']):g}° in all, from "
             f"{p['start']}° over the heart's side)")
    md = f"""# Anthropomorphic phantom study (Feng et al. 2006, sec. II.C / III.B)

The Data Spectrum-like torso with cardiac insert (docs/phantoms.md) on a {size}³ grid (400 mm field
of view), acquired separately in each of its four positions: two heads, {p['views']} steps of
{orbit}, {p['counts']} expected primary counts from
the heart per acquisition, scatter in the photopeak and in a lower (120 keV) and an upper window.
OSEM, {p['iterations']} iterations × {p['subsets']} subsets, attenuation correction with each position's own μ-map,
resolution recovery, TEW scatter estimate; no postsmoothing. The motion-present acquisition takes a
new position at every time step (periodic schedule), and a simulated Polaris measures the four
positions with errors of SD {jitter.get('rotation_sd_deg', 0)}° and {jitter.get('translation_sd_mm', 0)} mm per axis
(each motion carries the errors of two measurements, the baseline's shared by all three).

## Table IV — motions of positions 2–4 from the baseline

Translations (cm) of the phantom's centre ({', '.join(f'{v:.1f}' for v in region.center_mm)} mm, the
centre of its voxels) and Euler rotations (deg, R = Rz·Ry·Rx). Errors: against the exact motion of
the phantom (residual rotation angle; mean displacement over the phantom's voxels); "vs Polaris":
the same measures against the simulated tracker's motion.

{table_iv(rows)}

The paper: "{PAPER_TABLE_IV}" (sec. III.B), and "{PAPER_DISCUSSION}" (sec. IV).

Ours: GCOM is closer to the tracker than PA in {_listing(closer_md, n_sets)} by mean
displacement, in {_listing(closer_tr, n_sets)} by translation and in {_listing(closer_rot, n_sets)} by
rotation; closer to the exact motion in {_listing(exact_md, n_sets)} (mean displacement).{eig_text}
The paper also notes sub-pixel translations left unreported for its datasets 3 and 4; our positions
(gcomreg.phantoms.paper_states) all translate by 1.5–3 cm.

{timing_lines([r.row for r in estimated], size=size)}

## Fig. 3 — summed images

![Fig. 3](fig3_sums.png)

RMSD of each sum of the four reconstructions against the sum compensated with the exact motion
(relative: RMSD / mean voxel of that sum). The summed images hold four times the counts of the
baseline.

{sum_table}

## Fig. 4 — the motion-present data reconstructed with and without the motion

![Fig. 4](fig4_mc.png)

RMSE against the reconstruction modelling the tracker's motion (the paper's reference image of
Fig. 4; relative: RMSE / its mean voxel).

{mc_table}

## Fig. 5 — polar maps

![Fig. 5](fig5_polar.png)

Maximum-count polar maps with one LV geometry and one base (found on the tracker-compensated image
within the phantom's LV wall label), sampled within that label (the liver lies next to the inferoseptal wall
and would otherwise enter the maximum-count rays), each in percent of its own maximum; AHA
segment means (table below) and, per map, the lowest segment, the coefficient of variation of the
17 segment means (the insert's wall is uniform) and the differences from the tracker-compensated
map after scaling both to the mean of their segments (percent of that mean):

{polar_table}

Segment means, percent of each map's maximum (as displayed):

{seg_table}

The paper: "{PAPER_FIG5}" (sec. III.B).
"""
    results = {
        "estimates": [r.results_entry() for r in estimated],
        "tracker": tracker_errors,
        "rmse": rmse_results,
        "rmsd": sum_results,
        "polar_maps": polar_results,
        "findings": {
            "gcom_closer_to_tracker_than_pa": {"mean_displacement": closer_md, "translation": closer_tr,
                                               "rotation": closer_rot},
            "gcom_closer_to_exact_than_pa": {"mean_displacement": exact_md},
            "paper": {"gcom_closer_to_tracker_than_pa": ["2", "4"]},
        },
        "parameters": {k: p[k] for k in ("size", "views", "arc", "heads", "start", "iterations", "subsets",
                                          "counts")},
    }
    write_outputs(ctx, study=STUDY, report_md=md, results=results,
                  figures={"fig3": fig3, "fig4": fig4, "fig5": fig5})


__all__ = ["exact_motion", "report"]
