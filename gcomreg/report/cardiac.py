"""Cardiac standard views: short-axis, vertical and horizontal long-axis slices (pure numpy/scipy).

The image is resampled on planes of the LV's own frame — the long axis, *anterior* and *septal*
directions that :func:`gcomreg.report.polar.find_lv` finds for the polar maps (same mask option) —
and every slice is returned in display orientation (row 0 at the top of the panel, column 0 at
its left).

Display convention: the standardized myocardial segmentation and nomenclature of the American
Heart Association (Cerqueira et al., Circulation 105:539–542, 2002, endorsed by the American
Society of Nuclear Cardiology) and the ASNC imaging guideline for SPECT (Holly et al., J Nucl
Cardiol 17:941–973, 2010), as nuclear-cardiology displays lay it out:

===============  ===========================  ================  ================
view             slices run                   top / bottom      left / right
===============  ===========================  ================  ================
short axis (SA)  apex → base                  anterior/inferior septal/lateral
vertical long    septal → lateral             anterior/inferior base/apex
axis (VLA)
horizontal long  inferior → anterior          apex/base         septal/lateral
axis (HLA)
===============  ===========================  ================  ================

The short-axis panels are seen from the apex, as are the polar maps (anterior at the top,
septum on the left; same frame, so a defect lies at the same clock position in both). Neither
guideline fixes a slice spacing; here the slices are evenly spaced — short axis from the apex
wall (mid-wall, one LV radius beyond the apical cap centre) to the base, long axes across the
cavity from mid-wall to mid-wall — and the spacing (mm) is returned with them. In-plane samples
are trilinear, half a voxel apart, on a square field of view centred on the LV centre (the
midpoint between the apex wall and the base on the long axis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from gcomreg.errors import InputError
from gcomreg.report.polar import LvGeometry, find_lv, sample_mm
from gcomreg.volume import Volume, voxel_to_world, world_to_voxel

__all__ = [
    "CARDIAC_VIEWS",
    "LV_PRIOR_DIR",
    "VIEW_LETTERS",
    "CardiacView",
    "cardiac_views",
    "find_lv_geometry",
    "find_lv_region",
    "lv_center_mm",
]

#: The three standard views, in the order they are shown.
CARDIAC_VIEWS = ("short_axis", "vertical_long_axis", "horizontal_long_axis")

#: Orientation letters at the (top, bottom, left, right) edges of a panel of each view.
VIEW_LETTERS: dict[str, tuple[str, str, str, str]] = {
    "short_axis": ("ANT", "INF", "SEPT", "LAT"),
    "vertical_long_axis": ("ANT", "INF", "BASE", "APEX"),
    "horizontal_long_axis": ("APEX", "BASE", "SEPT", "LAT"),
}

_ORDER = {
    "short_axis": "apex → base",
    "vertical_long_axis": "septal → lateral",
    "horizontal_long_axis": "inferior → anterior",
}
_SHORT = {"short_axis": "SA", "vertical_long_axis": "VLA", "horizontal_long_axis": "HLA"}


@dataclass(frozen=True)
class CardiacView:
    """Slices of one standard view, in display orientation.

    ``slices[k]`` is the k-th slice (rows top to bottom, columns left to right), in the view's
    slice order; ``offsets_mm[k]`` its position along the stepping direction (mm from the LV
    centre: along the apex direction for SA, the septal direction for VLA, the anterior one for
    HLA); ``spacing_mm`` the distance between neighbouring slices; ``pixel_mm`` the in-plane
    sample spacing.
    """

    name: str  # one of CARDIAC_VIEWS
    slices: NDArray[np.float32]  # (n_slices, n_rows, n_cols)
    offsets_mm: NDArray[np.float64]
    spacing_mm: float
    pixel_mm: float

    @property
    def letters(self) -> tuple[str, str, str, str]:
        """Orientation letters at the top, bottom, left and right edges of every slice."""
        return VIEW_LETTERS[self.name]

    @property
    def order(self) -> str:
        """How the slices run, e.g. ``'apex → base'``."""
        return _ORDER[self.name]

    @property
    def short_name(self) -> str:
        return _SHORT[self.name]


def lv_center_mm(geometry: LvGeometry) -> NDArray[np.float64]:
    """The LV centre (world mm): midway on the long axis between the apex wall and the base.

    The apex wall (mid-wall) lies one LV radius beyond the apical cap centre; the base
    ``length_mm`` behind it.
    """
    g = geometry
    return np.asarray(g.cap_center_mm + g.apex_dir * (g.radius_mm - g.length_mm) / 2.0, dtype=np.float64)


#: Thresholds (fractions of the smoothed image's maximum) tried in turn by :func:`find_lv_region`.
LV_THRESHOLDS = (0.5, 0.6, 0.4, 0.7, 0.3, 0.8)


def find_lv_region(
    volume: Volume,
    *,
    smooth_vox: float = 1.0,
    min_voxels: int = 20,
    max_length_mm: float = 180.0,
    hollow_ratio: float = 0.8,
    max_fill: float = 0.8,
) -> NDArray[np.bool_]:
    """The LV (myocardium, with the RV wall where it touches) as a mask: a hot, hollow region.

    :func:`gcomreg.report.polar.find_lv` takes, by default, the connected region above half the
    maximum that holds the hottest voxel. In a torso that is often the liver: in the 64³ MCAT
    reconstructions of the README tour the smoothed liver peaks above the thin LV wall, and in
    their two-frame sum the two regions join at half the maximum. Here the image is smoothed
    (``smooth_vox``, Gaussian σ in voxels) and cut at each of :data:`LV_THRESHOLDS` in turn;
    a connected region is an LV candidate when

    * it is *hollow*: the smoothed image at the region's count-weighted centroid is below
      ``hollow_ratio`` times the region's mean (the cavity; a solid organ is hottest inside);
    * it does not fill the ellipsoid of its own second moments (voxel volume below ``max_fill``
      times ``4/3·π·5^{3/2}·sqrt(det C)``, which a solid uniform ellipsoid equals);
    * it is at least ``min_voxels`` voxels and at most ``max_length_mm`` long (the full length
      ``2·sqrt(5·λ_max)`` of that ellipsoid; a heart joined to the liver is longer).

    The first threshold with a candidate gives the answer: its candidate with the most counts.
    Raises :class:`InputError` when no threshold gives one (pass a myocardium mask instead).
    """
    data = np.asarray(volume.data, dtype=np.float32)
    sm = ndi.gaussian_filter(data, smooth_vox) if smooth_vox > 0 else data
    top = float(sm.max())
    if not top > 0:
        raise InputError("the image has no positive voxel: no LV to find")
    vox_ml = volume.voxel_volume_ml
    for level in LV_THRESHOLDS:
        lab, n = ndi.label(sm >= level * top)
        if n == 0:
            continue
        idx = np.arange(1, n + 1)
        sizes = ndi.sum_labels(np.ones_like(sm), lab, idx)
        best, best_counts = 0, -1.0
        for k in idx[sizes >= min_voxels]:
            region = lab == k
            ijk = np.argwhere(region).astype(np.float64)
            w = sm[region].astype(np.float64)
            pts = voxel_to_world(volume.affine, ijk)
            c = (w @ pts) / w.sum()
            cov = ((pts - c) * w[:, None]).T @ (pts - c) / w.sum()
            det = float(np.linalg.det(cov))
            lam = float(np.linalg.eigvalsh(cov)[-1])
            if det <= 0 or 2.0 * np.sqrt(5.0 * lam) > max_length_mm:
                continue
            ellipsoid_ml = 4.0 / 3.0 * np.pi * 5.0**1.5 * np.sqrt(det) / 1000.0
            if region.sum() * vox_ml > max_fill * ellipsoid_ml:
                continue
            c_ijk = world_to_voxel(volume.affine, c)
            at_c = float(ndi.map_coordinates(sm, c_ijk[:, None], order=1, mode="constant")[0])
            if at_c >= hollow_ratio * float(w.mean()):
                continue
            if float(w.sum()) > best_counts:
                best, best_counts = int(k), float(w.sum())
        if best:
            return np.asarray(lab == best)
    raise InputError("no hot, hollow region like an LV in the image; give a myocardium mask (--lv-mask)")


#: Where the LV apex points in a supine patient (world RAS+): left, anterior and inferior.
LV_PRIOR_DIR = np.array([-1.0, 1.0, -1.0]) / np.sqrt(3.0)


def find_lv_geometry(volume: Volume, *, mask: NDArray[np.bool_] | None = None) -> LvGeometry:
    """The LV frame for the cardiac views, the polar maps and ``--at heart``.

    With a myocardium ``mask`` this is :func:`gcomreg.report.polar.find_lv` itself. Without one,
    the region is :func:`find_lv_region`'s and the long axis is the principal axis of that
    region (count-weighted) closest to :data:`LV_PRIOR_DIR`, pointing the same way; ``find_lv``
    then places the apical cap and the short-axis directions along it. (``find_lv``'s own rule,
    the axis whose spread differs most from the other two, is kept for masks; on a thresholded
    region of a blurred 64³ image, whose basal wall falls below the threshold, it can pick a
    short axis.) An axis found without a mask is rougher than one from a mask: docs/compare.md
    gives the measured errors.
    """
    if mask is not None:
        return find_lv(volume, mask=mask)
    region = find_lv_region(volume)
    pts = voxel_to_world(volume.affine, np.argwhere(region))
    w = np.clip(volume.data[region].astype(np.float64), 0.0, None) + 1e-12
    c = (w @ pts) / w.sum()
    cov = ((pts - c) * w[:, None]).T @ (pts - c) / w.sum()
    _, evecs = np.linalg.eigh(cov)
    dots = evecs.T @ LV_PRIOR_DIR
    k = int(np.argmax(np.abs(dots)))
    axis = evecs[:, k] * np.sign(dots[k])
    return find_lv(volume, mask=region, apex_dir=axis)


def cardiac_views(
    volume: Volume,
    geometry: LvGeometry,
    *,
    n_short_axis: int = 7,
    n_long_axis: int = 5,
    pixel_mm: float | None = None,
    half_width_mm: float | None = None,
) -> dict[str, CardiacView]:
    """The short-axis, vertical and horizontal long-axis slices of ``volume`` (module docstring).

    ``geometry`` is the LV frame (from :func:`gcomreg.report.polar.find_lv`, usually of the
    first of several images, so that all are cut on the same planes). ``pixel_mm`` is the
    in-plane sample spacing (default half the smallest voxel size); ``half_width_mm`` half the
    side of the square field of view of every panel (default: half the LV's length plus one LV
    radius and two voxels, so the whole LV and the RV beside it fit). Returns the views keyed by
    :data:`CARDIAC_VIEWS`.
    """
    if n_short_axis < 1 or n_long_axis < 1:
        raise InputError("each cardiac view needs at least one slice")
    g = geometry
    a, ant, sep = (np.asarray(v, dtype=np.float64) for v in (g.apex_dir, g.anterior, g.septal))
    frame = np.stack([a, ant, sep])
    if not np.allclose(frame @ frame.T, np.eye(3), atol=1e-6):
        raise InputError("the LV frame (apex, anterior, septal directions) must be orthonormal")
    vox = float(volume.spacing_mm.min())
    px = 0.5 * vox if pixel_mm is None else float(pixel_mm)
    if not px > 0:
        raise InputError(f"the pixel size must be positive, got {pixel_mm}")
    center = lv_center_mm(g)
    u_apex = (g.radius_mm + g.length_mm) / 2.0  # apex mid-wall, from the centre along +a
    u_base = -u_apex  # the base
    half = (
        (u_apex + g.radius_mm + 2.0 * float(volume.spacing_mm.max())) if half_width_mm is None else float(half_width_mm)
    )
    n_px = max(int(np.ceil(half / px)), 1)
    s = (np.arange(-n_px, n_px + 1) * px).astype(np.float64)  # display coordinate, left→right / top→bottom
    r_wall = float(g.radius_mm)

    def plane(
        offsets: NDArray[np.float64], normal: NDArray[np.float64], down: NDArray[np.float64], right: NDArray[np.float64]
    ) -> NDArray[np.float32]:
        pts = (
            center[None, None, None, :]
            + offsets[:, None, None, None] * normal
            + s[None, :, None, None] * down
            + s[None, None, :, None] * right
        )
        return sample_mm(volume, pts).astype(np.float32)

    def spacing(off: NDArray[np.float64]) -> float:
        return float(abs(off[1] - off[0])) if len(off) > 1 else 0.0

    views: dict[str, CardiacView] = {}
    # Short axis, seen from the apex: anterior up, septal to the left; apex → base.
    off = np.linspace(u_apex, u_base, n_short_axis)
    views["short_axis"] = CardiacView("short_axis", plane(off, a, -ant, -sep), off, spacing(off), px)
    # Vertical long axis: anterior up, base left, apex right; septal → lateral.
    off = np.linspace(r_wall, -r_wall, n_long_axis)
    views["vertical_long_axis"] = CardiacView("vertical_long_axis", plane(off, sep, -ant, a), off, spacing(off), px)
    # Horizontal long axis: apex up, septal left; inferior → anterior.
    off = np.linspace(-r_wall, r_wall, n_long_axis)
    views["horizontal_long_axis"] = CardiacView(
        "horizontal_long_axis", plane(off, ant, -a, -sep), off, spacing(off), px
    )
    return views
