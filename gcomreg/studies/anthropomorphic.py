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
from gcomreg.report.figures import cardiac_figure, grid_figure, polar_figure
from gcomreg.report.polar import SEGMENT_NAMES, LvGeometry, PolarMap, find_lv, polar_map
from gcomreg.simulate.acquisition import seed_from_text, tracker_motions
from gcomreg.studies.common import (
    MU_ORDER,
    EstimateRow,
    ObjectRegion,
    estimate_row,
    forward_model_line,
    image_errors,
    md_table,
    mu_map_estimates,
    pose_columns,
    study_parameters,
    timing_lines,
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
    replicate_note,
    stats_table,
    verdict_rule,
)
from gcomreg.studies.stats import PairedComparison, group_by, paired, paired_by, summarize
from gcomreg.volume import Volume, check_same_grid, grid_points_mm

STUDY = "anthropomorphic"

#: Image-based methods of Table IV: motion-file input name → method label.
METHODS = {"gcom": "gcom", "pa": "pa", "refine": "gcom+refine"}
METHOD_TITLE = {
    "exact": "exact",
    "tracker": "Polaris (simulated)",
    "gcom": "GCOM",
    "pa": "PA",
    "gcom+refine": "GCOM + refine",
    "none": "no compensation",
}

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


#: The workflow parameters results.json records (with ``oversample``).
_RECORDED = (
    "size",
    "views",
    "arc",
    "heads",
    "start",
    "iterations",
    "subsets",
    "counts",
    "replicates",
    "seed",
    "jitter",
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
        MotionRecord(
            motion=rec.motion @ base_inv,
            index=k - 1,
            moving=f"position{k + 1}",
            method="exact",
            center_mm=base.center_mm,
        )
        for k, rec in enumerate(records)
        if k > 0
    ]
    write_motion_file(
        ctx.outputs["motion"],
        MotionSet(frames=frames, reference="position1", extra={"source": "exact phantom motions"}),
    )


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


def _exact_row(
    case: str, truth: MotionRecord, tracker: RigidMotion, region: ObjectRegion, *, replicate: int
) -> TableRow:
    t = truth.motion.translation_mm(region.center_mm)
    r = truth.motion.euler_deg()
    row = EstimateRow(
        study=STUDY,
        case=case,
        method="exact",
        record=truth,
        truth=truth.motion,
        rotation_error_deg=0.0,
        mean_displacement_error_mm=0.0,
        translation_mm=(float(t[0]), float(t[1]), float(t[2])),
        rotation_deg=(float(r[0]), float(r[1]), float(r[2])),
        replicate=replicate,
    )
    return _table_row(row, tracker, region)


def _polar(
    name: str,
    title: str,
    volume: Volume,
    *,
    geometry: LvGeometry,
    lv_wall: NDArray[np.bool_],
    base_mm: float | None = None,
) -> PolarResult:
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
            raise InputError(
                f"{source}: tracker frame {k + 1} is not the pose of {truth.moving} acquired "
                "separately (the acquisitions and the tracker must use the same states)"
            )


def _table_iv_rows(
    exact: MotionSet, tracker_path: Path, paths: dict[str, Path], *, region: ObjectRegion, replicate: int
) -> tuple[list[TableRow], list[dict[str, Any]]]:
    """Per dataset: the exact motion, the tracker's, and the estimates of ``paths`` (frame k of
    each motion file is dataset k + 2); and the tracker's errors against the exact motion."""
    tracker = read_motion_file(tracker_path)
    rows: list[TableRow] = []
    tracker_errors = []
    for k, truth in enumerate(exact.frames):
        case = str(truth.moving)
        tracked = tracker.frames[k + 1].motion
        rows.append(_exact_row(case, truth, tracked, region, replicate=replicate))
        tr = estimate_row(
            STUDY, case, "tracker", tracker_path, truth=truth.motion, region=region, frame=k + 1, replicate=replicate
        )
        rows.append(_table_row(tr, tracked, region))
        tracker_errors.append(
            {
                "study": STUDY,
                "case": case,
                "replicate": replicate,
                "matrix": tr.record.motion.matrix.tolist(),
                "truth_matrix": truth.motion.matrix.tolist(),
                "rotation_error_deg": tr.rotation_error_deg,
                "mean_displacement_error_mm": tr.mean_displacement_error_mm,
            }
        )
        for key, method in METHODS.items():
            er = estimate_row(
                STUDY, case, method, paths[key], truth=truth.motion, region=region, frame=k, replicate=replicate
            )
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
    return (
        f" The baseline image's inertia eigenvalues are {', '.join(f'{v:.0f}' for v in ev)} mm²: two differ by "
        f"{100 * gap:.1f} % of the largest, so its principal axes are poorly defined and principal-axes "
        "rotations follow the noise."
    )


def tracker(ctx: Any) -> None:
    """A simulated Polaris measuring the poses of ``inputs["poses"]`` (the exact tracker file of a
    noise-free ``simulate acquisition``: frame k's ``truth_matrix`` is state k relative to the
    baseline) with a fresh measurement error per replicate: ``params["jitter"]`` = (SD of the
    rotation per axis in deg, SD of the translation per axis in mm), ``params["seed"]`` an
    integer or text. The model is ``simulate acquisition --tracker-jitter``'s
    (:func:`gcomreg.simulate.acquisition.tracker_motions`, about the frames' centre, the baseline's centre of
    mass); the file has the same layout, so ``recon-mc --states-from`` and ``sum`` read it."""
    poses = read_motion_file(ctx.inputs["poses"])
    truths = []
    for k, f in enumerate(poses.frames):
        tm = f.extra.get("truth_matrix")
        if tm is None:
            raise InputError(f"{ctx.inputs['poses']}: frame {k} has no truth_matrix (not a simulated tracker file)")
        truths.append(RigidMotion.from_matrix(tm, orthonormalize=True))
    rot_sd, trans_sd = (float(v) for v in ctx.params["jitter"])
    seed = seed_from_text(ctx.params["seed"])
    center = poses.frames[0].center_mm
    measured = tracker_motions(truths, rotation_sd_deg=rot_sd, translation_sd_mm=trans_sd, center_mm=center, seed=seed)
    frames = [
        MotionRecord(
            motion=m,
            index=k,
            moving=f.moving,
            method="baseline" if k == 0 else "tracker",
            center_mm=f.center_mm,
            extra={"truth_matrix": t.matrix},
        )
        for k, (f, m, t) in enumerate(zip(poses.frames, measured, truths, strict=True))
    ]
    extra = {
        **poses.extra,
        "source": "simulated tracker (gcomreg.studies.anthropomorphic:tracker)",
        "jitter": {
            "rotation_sd_deg": rot_sd,
            "translation_sd_mm": trans_sd,
            "seed": seed,
            "model": "each pose measured with Gaussian errors; frame k = J_k T_k (J_0 T_0)^-1",
        },
    }
    write_motion_file(ctx.outputs["motion"], MotionSet(frames=frames, reference=poses.reference, extra=extra))


def _replicate_paths(ctx: Any, name: str, key: str | None = None) -> dict[Any, Path]:
    """``{replicate: path}`` (or ``{(replicate, key value): path}``) of a replicate step's outputs."""
    out: dict[Any, Path] = {}
    for combo, path in labelled(ctx.inputs[name], ctx.input_matrix[name]):
        rep = int(combo["replicate"])
        out[rep if key is None else (rep, combo[key])] = path
    return out


def _entry(t: TableRow) -> dict[str, Any]:
    """A Table IV record: the ``estimates`` entry, with the views the table shows; errors that
    do not apply (the exact motion against itself, the tracker against itself) are None."""
    e = t.results_entry()
    if t.row.method == "exact":
        e["rotation_error_deg"] = e["mean_displacement_error_mm"] = None
    if t.row.method == "tracker":
        e["rotation_error_vs_tracker_deg"] = e["mean_displacement_error_vs_tracker_mm"] = None
        e["translation_error_vs_tracker_mm"] = None
    e["dataset"] = t.row.case.replace("position", "")
    e["motion"] = METHOD_TITLE.get(t.row.method, t.row.method)
    return e


TABLE_IV_COLUMNS: list[Column | Measure] = [
    *pose_columns(("X (cm)", "Y (cm)", "Z (cm)"), {"Rx (deg)": 0, "Ry (deg)": 1, "Rz (deg)": 2}),
    ("rot. err. (deg)", "rotation_error_deg"),
    ("mean displ. err. (mm)", "mean_displacement_error_mm"),
    ("rot. vs Polaris (deg)", "rotation_error_vs_tracker_deg"),
    ("displ. vs Polaris (mm)", "mean_displacement_error_vs_tracker_mm"),
    ("RMSD", "rmsd"),
    brief("time (s)", "seconds"),
]


def _by_dataset(records: list[dict[str, Any]], a: str, b: str, key: str) -> dict[str, PairedComparison]:
    got = paired_by(records, keys=("dataset",), contrast="method", a=a, b=b, value=key)
    return {g[0]: c for g, c in got.items()}


def _datasets_claim(
    claim: str,
    source: str,
    comps: dict[str, PairedComparison],
    *,
    first: str,
    second: str,
    what: str,
    unit: str,
    paper: str,
    need: int = 2,
) -> Claim:
    """The claim that ``first`` is lower than ``second`` in at least ``need`` datasets (the
    paper's claims: two of three): one component per dataset (``first − second``), combined by
    :func:`gcomreg.studies.replicates.claim_test`."""
    components = [Component(f"dataset {d}", c, unit) for d, c in comps.items()]
    better = [d for d, c in comps.items() if c.interval is not None and c.interval.estimate < 0]
    return Claim(
        claim=claim,
        source=source,
        test=claim_test(components, need=min(need, len(components))),
        evidence=f"{what}, {first} − {second}: "
        + "; ".join(comp.text(first=first) for comp in components)
        + f". {first} lower (Hodges–Lehmann estimate below 0) in {len(better)} of {len(comps)} datasets "
        f"({', '.join(better) or 'none'}); {paper}",
        numbers={d: c.as_dict() for d, c in comps.items()},
    )


def _per_replicate_counts(records: list[dict[str, Any]], key: str) -> str:
    """How many replicates had GCOM closer than PA in 0, 1, 2, 3 datasets."""
    wins: dict[int, int] = {}
    for (_rep,), recs in group_by(records, ("replicate",)).items():
        got = {(r["dataset"], r["method"]): r[key] for r in recs if r["method"] in ("gcom", "pa")}
        n = sum(1 for d in {d for d, _ in got} if got[(d, "gcom")] < got[(d, "pa")])
        wins[n] = wins.get(n, 0) + 1
    return ", ".join(f"{k} of 3 datasets in {v} replicate{'s' if v != 1 else ''}" for k, v in sorted(wins.items()))


def _claims(table: list[dict[str, Any]], rmse: list[dict[str, Any]], polar: list[dict[str, Any]]) -> list[Claim]:
    closer = _by_dataset(table, "gcom", "pa", "mean_displacement_error_vs_tracker_mm")
    closer_t = _by_dataset(table, "gcom", "pa", "translation_error_vs_tracker_mm")
    rot = _by_dataset(table, "pa", "gcom", "rotation_error_deg")
    claims = [
        _datasets_claim(
            "GCOM approximates the Polaris' motion more closely than principal axes in two of three "
            "datasets (here: lower mean displacement from the tracker's motion on average)",
            "sec. III.B, Table IV",
            closer,
            first="GCOM",
            second="PA",
            what="mean displacement from the Polaris (mm)",
            unit="mm",
            paper="the paper: datasets 2 and 4. Per replicate, GCOM was closer in "
            + _per_replicate_counts(table, "mean_displacement_error_vs_tracker_mm")
            + ".",
        ),
        _datasets_claim(
            "GCOM's translations agree better with the Polaris than principal axes' in two of three cases",
            "sec. IV",
            closer_t,
            first="GCOM",
            second="PA",
            what="translation difference from the Polaris (mm)",
            unit="mm",
            paper="the paper: two of three.",
        ),
        _datasets_claim(
            "Principal axes estimate the rotation more accurately than GCOM in most cases (here: lower "
            "rotation error against the exact motion on average in at least two of three datasets)",
            "sec. IV",
            rot,
            first="PA",
            second="GCOM",
            what="rotation error (deg)",
            unit="deg",
            paper="the paper compared with the Polaris; the exact motion is the truth here.",
        ),
    ]
    # "Compensation greatly reduced the motion artifact" (Fig. 5): the GCOM-compensated polar
    # map's largest segment difference from the tracker-compensated one at most half the
    # uncompensated map's, and the same for the reconstruction's RMSE against the
    # tracker-compensated one: log(GCOM) − log(none / 2) below 0 for both (two components).
    pm = {(r["replicate"], r["reconstruction"]): r for r in polar}
    mc = {(r["replicate"], r["reconstruction"]): r["relative_rmse"] for r in rmse}
    reps = sorted(rep for rep, name in pm if name == "gcom")
    key = "max_abs_shape_difference_vs_tracker_pct"
    ratio = [pm[(rep, "gcom")][key] / pm[(rep, "none")][key] for rep in reps]
    rreps = sorted(rep for rep, name in mc if name == "gcom")
    rratio = [mc[(rep, "gcom")] / mc[(rep, "none")] for rep in rreps]
    great = [
        Component(
            "largest polar-map segment difference",
            paired(np.log([pm[(r, "gcom")][key] for r in reps]), np.log([0.5 * pm[(r, "none")][key] for r in reps])),
            "(log of the ratio to 0.5)",
        ),
        Component(
            "relative RMSE",
            paired(np.log([mc[(r, "gcom")] for r in rreps]), np.log([0.5 * mc[(r, "none")] for r in rreps])),
            "(log of the ratio to 0.5)",
        ),
    ]
    sp, sr = summarize(ratio), summarize(rratio)

    claims.append(
        Claim(
            claim="Compensation for the rigid-body motion (GCOM motion modelled in OSEM) greatly reduces the motion "
            "artefact on the polar maps (here: the largest segment difference from the Polaris-compensated map "
            "at most half the uncompensated map's, and likewise the RMSE: log(ratio / 0.5) below 0 for both)",
            source="sec. III.B, Fig. 5",
            test=claim_test(great),
            evidence="ratio GCOM / none (Hodges–Lehmann on the log scale): "
            + "; ".join(c.half_ratio_text(sep=" ") for c in great)
            + f"; mean ± SD (min–max) over {sp.n} replicates: segment difference {sp.text(digits=2)}, relative "
            f"RMSE {sr.text(digits=2)}.",
            numbers={
                "polar_ratio": sp.as_dict(),
                "rmse_ratio": sr.as_dict(),
                **{c.label: c.comparison.as_dict() for c in great},
            },
        )
    )
    return decide(claims)


def _one_replicate(
    ctx: Any, rep: int, *, exact: MotionSet, region: ObjectRegion, labels: Any, paths: dict[str, dict[Any, Path]]
) -> dict[str, Any]:
    """Table IV rows, sum RMSDs, mixed-data RMSEs, polar maps and the figure images of replicate ``rep``."""
    tracker_path = paths["trackers"][rep]
    _check_tracker(read_motion_file(tracker_path), exact, source=tracker_path)
    est = {
        "gcom": paths["estimates"][(rep, "gcom")],
        "pa": paths["estimates"][(rep, "pa")],
        "refine": paths["refined"][rep],
    }
    rows, tracker_errors = _table_iv_rows(exact, tracker_path, est, region=region, replicate=rep)

    sum_exact = read_volume(paths["sum_exact"][rep])
    sum_imgs = {
        "none": read_volume(paths["sum_none"][rep]),
        "gcom": read_volume(paths["sums"][(rep, "gcom")]),
        "pa": read_volume(paths["sums"][(rep, "pa")]),
        "gcom+refine": read_volume(paths["sums"][(rep, "refine")]),
        "tracker": read_volume(paths["sum_tracker"][rep]),
    }
    keys: dict[str, Any] = {"study": STUDY, "replicate": rep}
    sums = image_errors(sum_exact, sum_imgs, kind="sum", truth_name="sum with the exact motion", **keys)

    mc_tracker = read_volume(paths["mc_tracker"][rep])
    mc_imgs = {
        "none": read_volume(paths["mc_none"][rep]),
        "gcom": read_volume(paths["mc_est"][(rep, "gcom")]),
        "gcom+refine": read_volume(paths["mc_est"][(rep, "refine")]),
        "exact": read_volume(paths["mc_exact"][rep]),
    }
    rmse = image_errors(
        mc_tracker, mc_imgs, kind="reconstruction", truth_name="recon-mc with the tracker's motion", **keys
    )

    # Polar maps: one LV geometry and one base per replicate, found on its tracker-compensated
    # image within the LV wall label (in the uncompensated one the base search stops near the apex).
    check_same_grid(labels.volume, mc_tracker, what="the label image and the reconstructions")
    lv_mask = labels.mask("lv_wall")
    geometry = find_lv(mc_tracker, mask=lv_mask)
    polar_inputs = [
        ("tracker", "Polaris motion", mc_tracker),
        ("none", "no compensation", mc_imgs["none"]),
        ("gcom", "GCOM motion", mc_imgs["gcom"]),
        ("gcom+refine", "GCOM + refine", mc_imgs["gcom+refine"]),
        ("exact", "exact motion", mc_imgs["exact"]),
    ]
    first = _polar(*polar_inputs[0], geometry=geometry, lv_wall=lv_mask)
    base = first.map.geometry.length_mm
    polars = [
        first,
        *[_polar(n, t, v, geometry=geometry, lv_wall=lv_mask, base_mm=base) for n, t, v in polar_inputs[1:]],
    ]
    polar = []
    for p in polars:
        mean_d, max_d = _shape_difference(p, polars[0])
        polar.append(
            {
                "study": STUDY,
                "replicate": rep,
                "reconstruction": p.name,
                "title": p.title,
                "segment_means": p.segment_means,
                "segment_percent_of_max": p.segment_percent,
                "segment_percent_of_mean": p.segment_shape,
                "cv_pct": p.cv_pct,
                "lowest_segment_pct_of_max": min(p.segment_percent.values()),
                "mean_abs_shape_difference_vs_tracker_pct": mean_d,
                "max_abs_shape_difference_vs_tracker_pct": max_d,
            }
        )
    return {
        "rows": rows,
        "tracker": tracker_errors,
        "rmsd": sums,
        "rmse": rmse,
        "polar": polar,
        "polars": polars,
        "sum_imgs": sum_imgs,
        "mc_tracker": mc_tracker,
        "mc_imgs": mc_imgs,
        "at": grid_points_mm(labels.volume, lv_mask).mean(axis=0),
    }


def _mu_estimates(
    ctx: Any, own: list[dict[str, Any]], *, exact: MotionSet, region: ObjectRegion
) -> list[dict[str, Any]]:
    """Positions 2–4 with one μ-map (position 1's): ``reference`` (no realignment) and
    ``realigned`` (``gcomreg realign``, with its rounds), beside ``own`` (Table IV's estimates)."""
    out: list[dict[str, Any]] = [{**e, "mu": "own"} for e in own]
    for mu, m, combo, path, hist in mu_map_estimates(ctx):
        for k, truth in enumerate(exact.frames):
            case = str(truth.moving)
            e = estimate_row(
                STUDY, case, m, path, truth=truth.motion, region=region, frame=k, replicate=int(combo["replicate"])
            ).results_entry()
            e.update(mu=mu, dataset=case.replace("position", ""))
            if hist:
                e["rounds"] = hist.get("rounds_run")
                e["converged"] = hist.get("converged")
            out.append(e)
    out.sort(key=lambda e: (e["method"], e["dataset"], MU_ORDER[e["mu"]], e["replicate"]))
    return out


def _mu_section(mu_rows: list[dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    if not any(e["mu"] != "own" for e in mu_rows):
        return "", {}
    parts, tables = [], {}
    for method in ("gcom", "pa", "gcom+refine"):
        recs = [e for e in mu_rows if e["method"] == method]
        md, tables[method] = stats_table(
            recs,
            by=[("dataset", "dataset"), ("μ-map", "mu")],
            columns=[
                ("rot. err. (deg)", "rotation_error_deg"),
                ("mean displ. err. (mm)", "mean_displacement_error_mm"),
                ("rounds", "rounds"),
            ],
        )
        parts.append(f"**{METHOD_TITLE.get(method, method)}**\n\n{md}")
    text = """## Beyond the paper — one μ-map for every position (own / reference / realigned)

A clinic has one CT. *own*: each position reconstructed with its own μ-map (the paper's
idealisation, Table IV); *reference*: positions 2–4 reconstructed with position 1's μ-map;
*realigned*: `gcomreg realign` (position 1's μ-map moved into each position by its current
estimate, reconstruct ⇄ estimate until no motion changes by 0.05° / 0.05 mm, at most 4 rounds,
start from the non-attenuation-corrected estimates; TEW scatter as above; rounds: how many it
ran, for all three positions together). GCOM alone is not realigned: it diverges in the loop
(docs/methods.md).

""" + "\n\n".join(parts)
    return text, tables


def report(ctx: Any) -> None:
    region = ObjectRegion.from_image(ctx.inputs["object"])
    exact = read_motion_file(Path(ctx.inputs["exact"]))
    labels = read_labels(ctx.inputs["labels"])
    paths: dict[str, dict[Any, Path]] = {
        name: _replicate_paths(ctx, name)
        for name in ("trackers", "refined", "sum_exact", "sum_none", "sum_tracker", "mc_tracker", "mc_exact", "mc_none")
    }
    paths["estimates"] = _replicate_paths(ctx, "estimates", "method")
    paths["sums"] = _replicate_paths(ctx, "sums", "motion")
    paths["mc_est"] = _replicate_paths(ctx, "mc_est", "motion")
    paths["recon"] = _replicate_paths(ctx, "recon", "position")
    reps = sorted(paths["trackers"])
    per = [_one_replicate(ctx, r, exact=exact, region=region, labels=labels, paths=paths) for r in reps]

    rows = [t for x in per for t in x["rows"]]
    estimated = [t for t in rows if t.row.method in METHODS.values()]
    table = [_entry(t) for t in rows]
    rmse = [e for x in per for e in x["rmse"]]
    sums = [e for x in per for e in x["rmsd"]]
    polar = [e for x in per for e in x["polar"]]
    claims = _claims(table, rmse, polar)
    n_rep = len(reps)
    mu_rows = _mu_estimates(ctx, [_entry(t) for t in estimated], exact=exact, region=region)
    mu_md, mu_tables = _mu_section(mu_rows)

    by_dm = [("dataset", "dataset"), ("motion", "motion")]
    table_md, table_stats = stats_table(table, by=by_dm, columns=TABLE_IV_COLUMNS)
    comp_md, comparisons = comparison_table(
        [e for e in table if e["method"] in METHODS.values()],
        by=[("dataset", "dataset")],
        contrast="method",
        pairs=[("gcom", "pa"), ("gcom+refine", "pa")],
        measures=[
            ("rot. err. (deg)", "rotation_error_deg"),
            ("mean displ. err. (mm)", "mean_displacement_error_mm"),
            ("displ. vs Polaris (mm)", "mean_displacement_error_vs_tracker_mm"),
            ("RMSD", "rmsd"),
        ],
        title=lambda m: METHOD_TITLE.get(m, m),
    )
    for e in sums:
        e["title"] = METHOD_TITLE[str(e["sum"])]
    for e in rmse:
        e["title"] = METHOD_TITLE[str(e["reconstruction"])]
    sum_md, sum_stats = stats_table(
        sums, by=[("sum", "title")], columns=[("RMSD", "rmsd"), ("relative RMSD", "relative_rmsd")]
    )
    mc_md, mc_stats = stats_table(
        rmse, by=[("reconstruction", "title")], columns=[("RMSE", "rmse"), ("relative RMSE", "relative_rmse")]
    )
    polar_md, polar_stats = stats_table(
        polar,
        by=[("reconstruction", "title")],
        columns=[
            ("lowest segment (% of max)", "lowest_segment_pct_of_max"),
            ("segment CV (%)", "cv_pct"),
            ("mean abs. diff. vs Polaris (%)", "mean_abs_shape_difference_vs_tracker_pct"),
            ("max abs. diff. vs Polaris (%)", "max_abs_shape_difference_vs_tracker_pct"),
        ],
    )
    polars0 = per[0]["polars"]
    seg_table = md_table(
        ["segment", *[q.title for q in polars0]],
        [[f"{s} {SEGMENT_NAMES[s]}", *[round(q.segment_percent[s], 1) for q in polars0]] for s in range(1, 18)],
    )

    # Figures: replicate 0, transaxial slices through the LV wall's centre.
    r0 = per[0]
    baseline = read_volume(paths["recon"][(reps[0], min(p for _, p in paths["recon"]))])
    at = r0["at"]
    fig3 = grid_figure(
        [[baseline, r0["sum_imgs"]["none"], r0["sum_imgs"]["gcom"]]],
        row_titles=["transaxial"],
        col_titles=["baseline (position 1)", "sum, no compensation", "sum, GCOM compensation"],
        at_mm=at,
        suptitle="Fig. 3: baseline and the sums of the four positions, replicate 0; no postsmoothing",
    )
    fig4 = grid_figure(
        [[r0["mc_tracker"], r0["mc_imgs"]["none"], r0["mc_imgs"]["gcom"]]],
        row_titles=["transaxial"],
        col_titles=["Polaris motion", "no compensation", "GCOM motion"],
        at_mm=at,
        scale="all",
        suptitle="Fig. 4: OSEM of the motion-present data, replicate 0; no postsmoothing",
    )
    fig5 = polar_figure([q.map for q in polars0[:3]], [f"{q.title} (replicate 0)" for q in polars0[:3]])
    fig_cardiac = cardiac_figure(
        [r0["mc_tracker"], r0["mc_imgs"]["none"], r0["mc_imgs"]["gcom"]],
        ["Polaris motion", "no compensation", "GCOM motion"],
        geometry=polars0[0].map.geometry,
        n_short_axis=5,
        n_long_axis=3,
        suptitle="Cardiac views of Fig. 4's reconstructions, replicate 0 (the polar maps' LV frame)",
    )

    p = ctx.params
    size = int(p["size"])
    eig_text = _eigenvalue_note(paths["estimates"][(reps[0], "pa")])
    jitter = p.get("jitter") or [0, 0]
    orbit = (
        f"{float(p['arc']) / float(p['views']):.1f}° each ({float(p['arc']) * int(p['heads']):g}° in all, from "
        f"{p['start']}° over the heart's side)"
    )
    md = f"""# Anthropomorphic phantom study (Feng et al. 2006, sec. II.C / III.B)

The Data Spectrum-like torso with cardiac insert (docs/phantoms.md) on a {size}³ grid (400 mm field
of view), acquired separately in each of its four positions: two heads, {p["views"]} steps of
{orbit}, {p["counts"]} expected primary counts from
the heart per acquisition, scatter in the photopeak and in a lower (120 keV) and an upper window.
OSEM, {p["iterations"]} iterations × {p["subsets"]} subsets, attenuation correction with each position's own μ-map,
resolution modelling, TEW scatter estimate; no postsmoothing. The motion-present acquisition takes a
new position at every time step (periodic schedule), and a simulated Polaris measures the four
positions with errors of SD {jitter[0]}° and {jitter[1]} mm per axis
(each motion carries the errors of two measurements, the baseline's shared by all three).

{forward_model_line(p.get("oversample", 1))}

**Replicates.** The whole experiment ran {n_rep} times: every acquisition with its own Poisson
seeds (`{p["seed"]}-r<replicate>-pos<k>`, `...-mixed`) drawn on one set of noise-free projections,
and the tracker with its own measurement errors (`...-tracker`). Cells are mean ± SD (min–max)
over the replicates (poses: mean ± SD); `results.json` holds every replicate. The figures show
replicate 0.

**Unit of replication: the replicate** (one Poisson draw of each of the five acquisitions and
one draw of the tracker's errors). The three datasets of one replicate share its baseline
acquisition and the tracker's baseline measurement, so they are not independent samples: every
comparison is per dataset, with one difference per replicate (n = {n_rep}), and a claim over
datasets combines the per-dataset tests (verdict rule), never pools datasets as if they were
replicates.

## The paper's claims, tested

{verdict_rule()}

{claims_markdown(claims)}

{replicate_note(n_rep)}

## Table IV — motions of positions 2–4 from the baseline

Translations (cm) of the phantom's centre ({", ".join(f"{v:.1f}" for v in region.center_mm)} mm, the
centre of its voxels) and Euler rotations (deg, R = Rz·Ry·Rx). Errors: against the exact motion of
the phantom (residual rotation angle; mean displacement over the phantom's voxels); "vs Polaris":
the same measures against the simulated tracker's motion (of the same replicate).

{table_md}

The paper: "{PAPER_TABLE_IV}" (sec. III.B), and "{PAPER_DISCUSSION}" (sec. IV).{eig_text}
The paper also notes sub-pixel translations left unreported for its datasets 3 and 4; our positions
(gcomreg.simulate.phantoms.paper_states) all translate by 1.5–3 cm.

{timing_lines([r.row for r in estimated], size=size)}

{mu_md}

## Paired comparisons (same replicates; lower is better)

{COMPARISON_NOTE}

{comp_md}

## Fig. 3 — summed images

![Fig. 3](fig3_sums.png)

RMSD of each sum of the four reconstructions against the sum compensated with the exact motion
(relative: RMSD / mean voxel of that sum). The summed images hold four times the counts of the
baseline.

{sum_md}

## Fig. 4 — the motion-present data reconstructed with and without the motion

![Fig. 4](fig4_mc.png)

RMSE against the reconstruction modelling the tracker's motion (the paper's reference image of
Fig. 4; relative: RMSE / its mean voxel).

{mc_md}

## Cardiac views — Fig. 4's reconstructions

Short axis (apex → base), vertical and horizontal long axis (AHA/ASNC orientation,
docs/compare.md), replicate 0, cut along the polar maps' LV frame (found on the
tracker-compensated image within the LV wall label); the figure states the slice spacing and the
colour scaling.

![Cardiac views](fig_cardiac.png)

## Fig. 5 — polar maps

![Fig. 5](fig5_polar.png)

Maximum-count polar maps with one LV geometry and one base per replicate (found on the
tracker-compensated image within the phantom's LV wall label), sampled within that label (the
liver lies next to the inferoseptal wall and would otherwise enter the maximum-count rays), each
in percent of its own maximum; per map, the lowest segment, the coefficient of variation of the 17
segment means (the insert's wall is uniform) and the differences from the tracker-compensated map
after scaling both to the mean of their segments (percent of that mean):

{polar_md}

Segment means of replicate 0, percent of each map's maximum (as displayed):

{seg_table}

The paper: "{PAPER_FIG5}" (sec. III.B).
"""
    results = {
        "estimates": [_entry(t) for t in estimated],
        "mu_estimates": mu_rows,
        "mu_statistics": mu_tables,
        "tracker": [e for x in per for e in x["tracker"]],
        "rmse": rmse,
        "rmsd": sums,
        "polar_maps": polar,
        "statistics": {
            "table_iv": table_stats,
            "comparisons": comparisons,
            "rmsd": sum_stats,
            "rmse": mc_stats,
            "polar_maps": polar_stats,
        },
        "claims": [c.as_dict() for c in claims],
        "replicates": n_rep,
        "parameters": study_parameters(p, _RECORDED),
    }
    write_outputs(
        ctx,
        study=STUDY,
        report_md=md,
        results=results,
        figures={"fig3": fig3, "fig4": fig4, "fig5": fig5, "fig_cardiac": fig_cardiac},
    )


__all__ = ["exact_motion", "report", "tracker"]
