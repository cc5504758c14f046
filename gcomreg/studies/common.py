"""Shared pieces of the study reports: motion errors, tables, results.json, report.md."""

from __future__ import annotations

import json
import platform
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcomreg import __version__
from gcomreg.estimate.gcom import point_set_conditioning, point_set_spread
from gcomreg.io.atomic import atomic_write_text
from gcomreg.io.images import read_volume
from gcomreg.io.motionfile import MotionRecord, _jsonable, read_motion_file
from gcomreg.io.tables import save_figure
from gcomreg.metrics import image_rmsd, motion_error
from gcomreg.motion import RigidMotion
from gcomreg.studies.replicates import Column, brief, labelled
from gcomreg.volume import Volume, grid_points_mm

__all__ = [
    "IMAGE_MEASURES",
    "MU_INPUTS",
    "MU_ORDER",
    "PAPER_TIMING_S",
    "EstimateRow",
    "ObjectRegion",
    "by_case",
    "estimate_row",
    "forward_model_line",
    "image_errors",
    "image_rmse",
    "md_table",
    "mu_map_estimates",
    "pose_columns",
    "study_parameters",
    "write_outputs",
]

#: The μ-map dimension (issue 13): report input → (μ-map, method); ``None``: the method is a matrix key.
MU_INPUTS: dict[str, tuple[str, str | None]] = {
    "mu_reference": ("reference", None),
    "mu_reference_refine": ("reference", "gcom+refine"),
    "mu_realigned_pa": ("realigned", "pa"),
    "mu_realigned_refine": ("realigned", "gcom+refine"),
}
#: Row order of the μ-map dimension.
MU_ORDER = {"own": 0, "reference": 1, "realigned": 2}


def mu_map_estimates(ctx: Any) -> Iterator[tuple[str, str, dict[str, Any], Path, dict[str, Any] | None]]:
    """The one-μ-map motion files a report step was given (:data:`MU_INPUTS`), each as ``(mu,
    method, combo, path, realign)``: ``combo`` its matrix combination, ``realign`` the motion
    file's ``realign`` history (``{}`` if it has none) for a realigned estimate, else ``None``."""
    for key, (mu, method) in MU_INPUTS.items():
        if key not in ctx.inputs:
            continue
        paths = ctx.inputs[key] if isinstance(ctx.inputs[key], list) else [ctx.inputs[key]]
        for combo, path in labelled(paths, ctx.input_matrix.get(key, [])):
            hist = read_motion_file(path).extra.get("realign", {}) if mu == "realigned" else None
            yield mu, method or str(combo["method"]), combo, path, hist


#: The paper's timings on a 2.8 GHz Xeon for a pair of 128³ images (sec. III.A).
PAPER_TIMING_S = {"gcom": 50.0, "pa": 14.0}


@dataclass(frozen=True)
class ObjectRegion:
    """The object's voxels (world mm) over which displacement errors are averaged, and their centre."""

    points_mm: NDArray[np.float64]
    center_mm: NDArray[np.float64]

    @classmethod
    def from_image(cls, path: Path, *, threshold: float = 0.0) -> ObjectRegion:
        vol = read_volume(path)
        pts = grid_points_mm(vol, vol.data > threshold * float(vol.data.max()))
        return cls(points_mm=pts, center_mm=pts.mean(axis=0))


@dataclass(frozen=True)
class EstimateRow:
    """One estimated motion against the truth, with the views the paper's tables show."""

    study: str
    case: str
    method: str
    record: MotionRecord
    truth: RigidMotion
    rotation_error_deg: float
    mean_displacement_error_mm: float
    translation_mm: tuple[float, float, float]  # about the object's centre of mass
    rotation_deg: tuple[float, float, float]  # Euler Rz·Ry·Rx
    replicate: int = 0  # the noise replicate (0 for a case computed once, e.g. noise-free)

    @property
    def conditioning(self) -> tuple[float | None, float | None]:
        """The chosen GCOM points' spread (largest distance between two, mm) and RMS distance
        from their best-fit line (mm); ``(None, None)`` when the estimate has no GCOM points."""
        g = self.record.extra.get("gcom") or {}
        pts, powers = g.get("points_reference_mm"), g.get("powers")
        if not pts or not powers:
            return None, None
        chosen = np.asarray(pts, dtype=float)[[int(p) - 1 for p in powers]]
        return point_set_spread(chosen), point_set_conditioning(chosen)

    def results_entry(self) -> dict[str, Any]:
        """The ``estimates`` entry of results.json (docs/formats.md), plus details."""
        g = self.record.extra.get("gcom") or {}
        spread, line = self.conditioning
        return {
            "study": self.study,
            "case": self.case,
            "method": self.method,
            "replicate": self.replicate,
            "matrix": self.record.motion.matrix.tolist(),
            "truth_matrix": self.truth.matrix.tolist(),
            "rotation_error_deg": self.rotation_error_deg,
            "mean_displacement_error_mm": self.mean_displacement_error_mm,
            "translation_cm": [v / 10.0 for v in self.translation_mm],
            "rotation_deg": list(self.rotation_deg),
            "rmsd": self.record.rmsd,
            "relative_rmsd": self.record.relative_rmsd,
            "sigma_vox": g.get("sigma_vox"),
            "powers": g.get("powers"),
            "points_spread_mm": spread,
            "points_line_distance_mm": line,
            "seconds": self.record.extra.get("seconds"),
        }


def estimate_row(
    study: str,
    case: str,
    method: str,
    path: Path,
    *,
    truth: RigidMotion,
    region: ObjectRegion,
    frame: int = -1,
    replicate: int = 0,
) -> EstimateRow:
    """Read frame ``frame`` of a motion file and compare it with ``truth``."""
    rec = read_motion_file(path).frames[frame]
    err = motion_error(rec.motion, truth, points_mm=region.points_mm, center_mm=region.center_mm)
    t = rec.motion.translation_mm(region.center_mm)
    r = rec.motion.euler_deg()
    return EstimateRow(
        study=study,
        case=case,
        method=method,
        record=rec,
        truth=truth,
        rotation_error_deg=err.rotation_error_deg,
        mean_displacement_error_mm=err.mean_displacement_error_mm,
        translation_mm=(float(t[0]), float(t[1]), float(t[2])),
        rotation_deg=(float(r[0]), float(r[1]), float(r[2])),
        replicate=replicate,
    )


def image_rmse(image: Volume, truth: Volume) -> tuple[float, float]:
    """RMSE of an image against a truth image (paper Table III) and the relative RMSE (RMSE
    divided by the truth's mean voxel value, "scaled by counts"), over the voxels both fields of
    view hold (:func:`gcomreg.metrics.image_rmsd`)."""
    return image_rmsd(image, truth)


#: The error measure of each kind of image :func:`image_errors` compares.
IMAGE_MEASURES = {"reconstruction": "rmse", "sum": "rmsd"}


def image_errors(
    truth: Volume, images: Mapping[str, Volume], *, kind: str, truth_name: str, **keys: Any
) -> list[dict[str, Any]]:
    """One results.json record per image: ``keys`` (study, case, replicate, ...), the image's name
    under ``kind`` ("reconstruction", "sum"), and its measure (:data:`IMAGE_MEASURES` of ``kind``:
    "rmse" or "rmsd") against ``truth`` with the relative value ``relative_<measure>`` (over the
    truth's mean voxel)."""
    measure = IMAGE_MEASURES[kind]
    out = []
    for name, img in images.items():
        e, rel = image_rmse(img, truth)
        out.append({**keys, kind: name, "truth": truth_name, measure: e, f"relative_{measure}": rel})
    return out


def pose_columns(translation: Sequence[str], rotation: Mapping[str, int]) -> list[Column]:
    """mean ± SD table columns of an estimate's pose: ``translation`` titles for x, y, z
    (``translation_cm``, about the object's centre of mass) and ``rotation`` title → Euler angle
    index (``rotation_deg``, 0 = about x)."""

    def component(key: str, i: int) -> Callable[[Mapping[str, Any]], float | None]:
        return lambda r: r[key][i]

    cols = [brief(t, component("translation_cm", i)) for i, t in enumerate(translation)]
    cols += [brief(t, component("rotation_deg", i)) for t, i in rotation.items()]
    return cols


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]], *, digits: int = 4) -> str:
    def cell(v: Any) -> str:
        if v is None:
            return "–"
        if isinstance(v, float):
            return f"{v:.{digits}g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def truth_line(truth: RigidMotion, region: ObjectRegion) -> str:
    t = truth.translation_mm(region.center_mm) / 10.0
    e = truth.euler_deg()
    return (
        f"True motion (about the object's centre of mass): translation ({t[0]:.3f}, {t[1]:.3f}, "
        f"{t[2]:.3f}) cm, rotation ({e[0]:.2f}, {e[1]:.2f}, {e[2]:.2f}) deg (Euler Rz·Ry·Rx)."
    )


def timing_lines(rows: Sequence[EstimateRow], *, size: int) -> str:
    by: dict[str, list[float]] = {}
    for r in rows:
        s = r.record.extra.get("seconds")
        if isinstance(s, int | float):
            by.setdefault(r.method, []).append(float(s))
    parts = [f"{m}: {np.mean(v):.2f} s" for m, v in sorted(by.items())]
    return (
        f"Estimation time per pair on this machine ({size}³, in-process, mean): "
        + "; ".join(parts)
        + f". The paper (2.8 GHz Xeon, 128³): GCOM {PAPER_TIMING_S['gcom']:.0f} s, principal axes "
        f"{PAPER_TIMING_S['pa']:.0f} s. 128³ figures for gcomreg are in docs/benchmarks.md."
    )


def forward_model_line(oversample: int) -> str:
    """The report's sentence on how the data were simulated (the workflows' ``oversample``)."""
    k = int(oversample)
    if k == 1:
        return (
            "**Forward model.** Simulated with the reconstruction's own projector on its own grid "
            '(`oversample: 1`, the "inverse crime": the data are exactly what the reconstruction '
            "models, up to the noise)."
        )
    return (
        f"**Forward model.** Independent of the reconstruction's (`oversample: {k}`): the analytic phantom "
        f"evaluated on a {k}× finer grid, projected by the ray-driven projector (`gcomreg.simulate.raytrace`: "
        "attenuation along each ray, the collimator's response per depth) and binned to the detector; "
        "the reconstruction uses its rotation-based projector on the coarse grid."
    )


def study_parameters(params: Mapping[str, Any], keys: Sequence[str]) -> dict[str, Any]:
    """The workflow parameters a results.json records: ``keys`` as given, and ``oversample``
    (the simulation's forward-model grid factor K, 1 when the study did not set it)."""
    return {**{k: params[k] for k in keys}, "oversample": int(params.get("oversample", 1))}


def write_outputs(ctx: Any, *, study: str, report_md: str, results: dict[str, Any], figures: dict[str, Any]) -> None:
    """Write figures (PNG), results.json and report.md — each atomically, report last."""
    for name, fig in figures.items():
        save_figure(ctx.outputs[name], fig, dpi=90)
    doc = {
        "schema": "gcomreg-results/1",
        "study": study,
        "gcomreg_version": __version__,
        "python": platform.python_version(),
        **results,
    }
    atomic_write_text(ctx.outputs["results"], json.dumps(_jsonable(doc), indent=2) + "\n")
    atomic_write_text(ctx.outputs["report"], report_md)


def hot_point_mm(vol: Volume, *, fraction: float = 0.9) -> NDArray[np.float64]:
    """Centre (world mm) of the voxels above ``fraction`` of the maximum (e.g. the LV wall)."""
    pts = grid_points_mm(vol, vol.data >= fraction * float(vol.data.max()))
    return pts.mean(axis=0)


def by_case(paths: Sequence[Path], cases: Sequence[dict[str, Any]], key: str | tuple[str, ...]) -> dict[Any, Path]:
    """Map matrix combinations (one key's value, or a tuple of values) to the paths they produced."""
    keys = (key,) if isinstance(key, str) else key
    out: dict[Any, Path] = {}
    for p, c in zip(paths, cases, strict=True):
        k = tuple(c[x] for x in keys)
        out[k[0] if len(k) == 1 else k] = Path(p)
    return out
