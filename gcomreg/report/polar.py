"""Polar maps (bull's-eye) of the left ventricle, as in the paper's Fig. 5 (pure numpy/scipy).

1. **LV geometry** (:func:`find_lv`): the myocardium is the connected region above half the
   maximum that holds the hottest voxel (or a given mask). Its long axis is the principal axis
   whose spread differs most from the other two (the LV is close to a body of revolution); the
   apex is the end where the axis itself passes through the wall (the base
   is open). Short-axis directions: *anterior* is world +y projected onto the short-axis plane,
   *septal* world +x (patient's right, towards the RV) made perpendicular to it. A centre and
   axis may also be given.
2. **Sampling** (:func:`polar_map`): hybrid sampling, standard in myocardial perfusion SPECT. The
   apical cap is sampled on rays from a centre inside the cavity, one radius from the apex wall,
   at polar angles 0–90° from the apex direction; the rest of the LV on rays perpendicular to the
   long axis from short-axis planes between that centre and the base. Each ray gives its maximum
   count (maximum-count circumferential profiles, trilinear sampling every half voxel).
3. **Display**: rings from the apex (centre) to the base (edge), angle ``ψ`` counter-clockwise
   from 3 o'clock with anterior at the top (ψ = 90°) and septal at the left (ψ = 180°). The AHA
   17-segment model (Cerqueira et al., Circulation 105:539, 2002): apex cap = 17; the rest in
   thirds along the long axis: apical (13–16, 90° sectors centred on anterior, septal, inferior,
   lateral), mid (7–12) and basal (1–6, 60° sectors starting with anterior centred at the top,
   then anteroseptal, inferoseptal, inferior, inferolateral, anterolateral).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage as ndi

from gcomreg.errors import InputError
from gcomreg.volume import Volume, voxel_to_world, world_to_voxel

__all__ = [
    "SEGMENT_NAMES",
    "LvGeometry",
    "PolarMap",
    "find_lv",
    "polar_map",
    "raster",
    "segment_of",
]

SEGMENT_NAMES = {
    1: "basal anterior",
    2: "basal anteroseptal",
    3: "basal inferoseptal",
    4: "basal inferior",
    5: "basal inferolateral",
    6: "basal anterolateral",
    7: "mid anterior",
    8: "mid anteroseptal",
    9: "mid inferoseptal",
    10: "mid inferior",
    11: "mid inferolateral",
    12: "mid anterolateral",
    13: "apical anterior",
    14: "apical septal",
    15: "apical inferior",
    16: "apical lateral",
    17: "apex",
}


@dataclass(frozen=True)
class LvGeometry:
    """Where the LV is (world mm): cap centre, unit apex direction, short-axis unit vectors."""

    cap_center_mm: NDArray[np.float64]  # centre of the apical cap rays (inside the cavity)
    apex_dir: NDArray[np.float64]  # unit vector from base to apex
    anterior: NDArray[np.float64]  # unit, perpendicular to apex_dir
    septal: NDArray[np.float64]  # unit, perpendicular to both
    radius_mm: float  # typical distance from the axis to the mid-wall
    length_mm: float  # from the cap centre to the base along the axis


@dataclass(frozen=True)
class PolarMap:
    """Maximum counts on rays: ``values[ring, angle]``; rings run from the apex to the base."""

    values: NDArray[np.float64]  # (n_rings, n_angles)
    rho: NDArray[np.float64]  # (n_rings,) display radius of each ring centre, 0 (apex) .. 1 (base)
    psi_deg: NDArray[np.float64]  # (n_angles,) display angle of each ray
    cap_rings: int  # the first cap_rings rings are the apical cap (segment 17)
    geometry: LvGeometry

    def segments(self) -> NDArray[np.int64]:
        """AHA segment (1..17) of every sample, shape ``values.shape``."""
        ring = np.arange(self.values.shape[0])
        return segment_of(ring[:, None], self.psi_deg[None, :], n_rings=self.values.shape[0], cap_rings=self.cap_rings)

    def segment_means(self) -> dict[int, float]:
        """Mean of the samples in each of the 17 segments."""
        seg = self.segments()
        return {s: float(self.values[seg == s].mean()) for s in range(1, 18)}


def segment_of(ring: ArrayLike, psi_deg: ArrayLike, *, n_rings: int, cap_rings: int) -> NDArray[np.int64]:
    """AHA segment numbers for ring indices (apex = 0) and display angles (deg)."""
    r = np.asarray(ring)
    psi = np.mod(np.asarray(psi_deg, dtype=float), 360.0)
    body = n_rings - cap_rings
    pos = (r - cap_rings) / max(body, 1)  # 0 at the apical end of the body, 1 at the base
    third = np.clip((pos * 3).astype(int), 0, 2)  # 0 apical, 1 mid, 2 basal (for pos >= 0)
    six = ((psi - 60.0) // 60.0).astype(int) % 6  # 0: [60,120) anterior, 1: anteroseptal, ...
    four = ((psi - 45.0) // 90.0).astype(int) % 4  # 0: [45,135) anterior, 1 septal, 2 inferior, 3 lateral
    out = np.where(third == 2, 1 + six, np.where(third == 1, 7 + six, 13 + four))
    return np.where(r < cap_rings, 17, out).astype(np.int64)


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        raise InputError("degenerate LV direction")
    return v / n


def sample_mm(volume: Volume, points_mm: NDArray[np.float64]) -> NDArray[np.float64]:
    """Trilinear values of ``volume`` at world points (mm, shape ``(..., 3)``); 0 outside the grid."""
    flat = world_to_voxel(volume.affine, points_mm).reshape(-1, 3).T
    vals = ndi.map_coordinates(volume.data, flat, order=1, mode="constant", cval=0.0)
    return vals.reshape(points_mm.shape[:-1]).astype(np.float64)


def find_lv(
    volume: Volume,
    *,
    mask: NDArray[np.bool_] | None = None,
    center_mm: ArrayLike | None = None,
    apex_dir: ArrayLike | None = None,
) -> LvGeometry:
    """LV geometry from the image (or from a myocardium mask / a given centre and apex direction)."""
    data = volume.data
    if mask is None:
        sm = ndi.gaussian_filter(data.astype(np.float32), 1.0)
        if sm.max() <= 0:
            raise InputError("the image has no positive voxel: no LV to find")
        lab, _ = ndi.label(sm >= 0.5 * sm.max())
        hottest = np.unravel_index(int(np.argmax(sm)), sm.shape)
        mask = lab == lab[hottest]
    if int(mask.sum()) < 20:
        raise InputError("the LV region is too small (under 20 voxels) for a polar map")
    pts = voxel_to_world(volume.affine, np.argwhere(mask))
    w = data[mask].astype(np.float64)
    w = np.clip(w, 0, None) + 1e-12
    centroid = (w @ pts) / w.sum()
    if center_mm is not None:
        centroid = np.asarray(center_mm, dtype=float)
    cov = ((pts - centroid) * w[:, None]).T @ (pts - centroid) / w.sum()
    evals, evecs = np.linalg.eigh(cov)
    # The LV is close to a body of revolution: two spreads about equal (across the axis), one
    # distinct (along it; larger for a long LV, smaller for a squat one).
    distinct = [abs(evals[k] - np.mean(np.delete(evals, k))) for k in range(3)]
    axis = evecs[:, int(np.argmax(distinct))] if apex_dir is None else _unit(np.asarray(apex_dir, dtype=float))
    t = (pts - centroid) @ axis
    t_lo, t_hi = float(t.min()), float(t.max())
    radial = np.linalg.norm((pts - centroid) - np.outer(t, axis), axis=1)
    radius = float(np.median(radial))
    if apex_dir is None:
        # The apex is the end where the axis line runs through the wall; the base is open.
        span = t_hi - t_lo
        ts = np.linspace(t_lo, t_hi, 200)
        prof = sample_mm(volume, centroid + np.outer(ts, axis))
        lo_part = prof[ts < t_lo + 0.3 * span].max(initial=0.0)
        hi_part = prof[ts > t_hi - 0.3 * span].max(initial=0.0)
        if lo_part > hi_part:
            axis, t, (t_lo, t_hi) = -axis, -t, (-t_hi, -t_lo)
    # Apex wall position along the axis: the hottest point of the axis profile on the apex side.
    ts = np.linspace(0.0, t_hi + 2.0 * float(volume.spacing_mm.max()), 200)
    prof = sample_mm(volume, centroid + np.outer(ts, axis))
    t_wall = float(ts[int(np.argmax(prof))])
    cap_center = centroid + axis * max(t_wall - radius, 0.0)
    length = float(((cap_center - centroid) @ axis) - t_lo)
    anterior = _unit(np.array([0.0, 1.0, 0.0]) - axis * axis[1])
    right = np.array([1.0, 0.0, 0.0]) - axis * axis[0]
    septal = _unit(right - anterior * (right @ anterior))
    return LvGeometry(
        cap_center_mm=cap_center,
        apex_dir=axis,
        anterior=anterior,
        septal=septal,
        radius_mm=radius,
        length_mm=max(length, 1.0),
    )


def _max_rays(volume: Volume, origins: NDArray[np.float64], dirs: NDArray[np.float64], r: NDArray[np.float64]):
    """Maximum of the image along rays ``origins + r·dirs`` (broadcast over leading axes)."""
    pts = origins[..., None, :] + dirs[..., None, :] * r[:, None]
    return sample_mm(volume, pts).max(axis=-1)


def polar_map(
    volume: Volume,
    *,
    geometry: LvGeometry | None = None,
    n_angles: int = 72,
    cap_rings: int = 8,
    body_rings: int = 24,
    base_level: float = 0.9,
    base_mm: float | None = None,
) -> PolarMap:
    """Maximum-count polar map of the LV in ``volume`` (see the module docstring).

    The base (valve plane) is placed where the mean maximum count of a short-axis ring falls
    below ``base_level`` times the median ring of the body, searching from the apex outwards;
    ``base_mm`` (distance from the cap centre to the base along the long axis, mm) places it
    instead, e.g. ``other_map.geometry.length_mm``, so that maps of several images sample the
    same rays (the search would find another base in an image whose LV is blurred or moved).
    """
    g = geometry if geometry is not None else find_lv(volume)
    step = 0.5 * float(volume.spacing_mm.min())
    reach = 2.0 * g.radius_mm + 2.0 * float(volume.spacing_mm.max())
    r = np.arange(0.0, reach, step, dtype=np.float64)
    psi = (np.arange(n_angles) + 0.5) * 360.0 / n_angles
    pr = np.deg2rad(psi)
    # In-plane unit directions for each display angle: psi=90 anterior, psi=180 septal.
    d_sa = np.sin(pr)[:, None] * g.anterior[None, :] - np.cos(pr)[:, None] * g.septal[None, :]
    # Apical cap: polar angle theta from the apex direction, 0 (apex) .. 90 degrees.
    theta = np.deg2rad((np.arange(cap_rings) + 0.5) * 90.0 / cap_rings)
    dirs_cap = np.cos(theta)[:, None, None] * g.apex_dir + np.sin(theta)[:, None, None] * d_sa[None, :, :]
    cap_vals = _max_rays(volume, np.broadcast_to(g.cap_center_mm, dirs_cap.shape), dirs_cap, r)

    def body(length: float, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        depth = (np.arange(n) + 0.5) / n * length
        centers = g.cap_center_mm[None, :] - depth[:, None] * g.apex_dir[None, :]
        origins = np.broadcast_to(centers[:, None, :], (n, n_angles, 3))
        dirs = np.broadcast_to(d_sa[None, :, :], (n, n_angles, 3))
        return depth, _max_rays(volume, origins, dirs, r)

    if base_mm is not None:
        if not base_mm > 0:
            raise InputError(f"the base must lie beyond the cap centre, got base_mm={base_mm}")
        length = float(base_mm)
    else:
        # Find the base on a fine profile over the whole extent, then sample the body up to it.
        probe_depth, probe = body(g.length_mm * 1.2, 4 * body_rings)
        ring_mean = probe.mean(axis=1)
        ref_level = float(np.median(ring_mean[: max(len(ring_mean) // 2, 1)]))
        below = np.flatnonzero(ring_mean < base_level * ref_level)
        length = float(probe_depth[below[0]]) if below.size else g.length_mm * 1.2
        length = max(length, 2.0 * step)
    depth, body_vals = body(length, body_rings)
    values = np.concatenate([cap_vals, body_vals], axis=0)
    cap_arc = g.radius_mm * np.pi / 2.0
    total = cap_arc + length
    rho_cap = (np.arange(cap_rings) + 0.5) / cap_rings * cap_arc / total
    rho_body = (cap_arc + depth) / total
    geom = LvGeometry(
        cap_center_mm=g.cap_center_mm,
        apex_dir=g.apex_dir,
        anterior=g.anterior,
        septal=g.septal,
        radius_mm=g.radius_mm,
        length_mm=length,
    )
    return PolarMap(
        values=values, rho=np.concatenate([rho_cap, rho_body]), psi_deg=psi, cap_rings=cap_rings, geometry=geom
    )


def raster(pm: PolarMap, *, size: int = 256) -> NDArray[np.float64]:
    """The polar map as a ``size x size`` image (NaN outside the disc), for display.

    Row 0 is the top of the display (anterior), column 0 its left (septal).
    """
    c = (size - 1) / 2.0
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    x = (xx - c) / c
    y = (c - yy) / c
    rho = np.hypot(x, y)
    psi = np.mod(np.rad2deg(np.arctan2(y, x)), 360.0)
    edges = np.concatenate([[0.0], (pm.rho[1:] + pm.rho[:-1]) / 2.0, [1.0]])
    ring = np.clip(np.searchsorted(edges, rho, side="right") - 1, 0, len(pm.rho) - 1)
    ang = np.clip((psi / 360.0 * len(pm.psi_deg)).astype(int), 0, len(pm.psi_deg) - 1)
    img = pm.values[ring, ang]
    return np.where(rho <= 1.0, img, np.nan)
