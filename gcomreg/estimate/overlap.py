"""What both fields of view see: overlap masks, support weights and smoothing inside a field of view.

An image was measured only inside its field of view (:mod:`gcomreg.fov`) and its grid box. For a
motion ``M`` (reference point → moving point, world mm) a reference voxel centre ``x`` is *seen
by both* when ``x`` lies in the reference's field of view and ``M·x`` in the moving image's field
of view and grid box. Every estimator uses only such samples (docs/conventions.md, "Field of
view"; docs/methods.md, "Truncation and the field of view"):

* the refinement and the RMSD of the GCOM search sum over the valid samples only and divide by
  their number (:func:`overlap_mask`), as ITK's and elastix's metrics do;
* GCOM points and principal axes weigh each image by the *common support* — the part of its
  field of view whose counterpart lies in the other's — with partial-volume weights at the
  boundary (:func:`support_weights`), so that the two weighted images hold the same part of the
  object and their moments move with it;
* presmoothing is normalised inside the field of view (:func:`smooth_in_fov`): beyond the edge
  of a field of view nothing was measured, so a Gaussian average there uses the measured voxels
  only instead of counting the unmeasured ones as zeros.

Pure numpy/scipy. Arrays are ``(i, j, k)`` voxel order; world coordinates mm RAS+.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from gcomreg.estimate.common import GAUSSIAN_TRUNCATE, SmoothingBank
from gcomreg.fov import FieldOfView, grid_box_contains, grid_coordinates_mm
from gcomreg.motion import RigidMotion
from gcomreg.resample import GAUSSIAN_SIGMA_VOX, resample_onto
from gcomreg.volume import Volume

__all__ = [
    "EDGE_WARN_FRACTION",
    "FovSmoother",
    "edge_fraction",
    "fov_is_box",
    "move_back",
    "overlap_mask",
    "overlap_weights",
    "relative_blur_vox",
    "smooth_in_fov",
    "support_weights",
    "truncated_mass_fraction",
]


#: An image whose values on the edge of its field of view reach this fraction of its maximum is
#: cut by it (the estimators then warn, with the size of the bias the overlap rules removed).
EDGE_WARN_FRACTION = 0.05


def edge_fraction(volume: Volume) -> float:
    """Largest value on the edge of the image's field of view (its outermost layer of voxels:
    the grid's six faces, and the boundary of a cylinder, axial range or mask), as a fraction of
    the largest value inside it."""
    return _edge_fraction(volume.data, volume.fov_mask())


def _edge_fraction(image: NDArray[np.floating], inside: NDArray[np.bool_]) -> float:
    d = np.where(inside, image, np.float32(0))
    mx = float(d.max())
    if mx <= 0:
        return 0.0
    edge = inside & ~ndi.binary_erosion(inside, border_value=0)
    return float(d[edge].max()) / mx if edge.any() else 0.0


def fov_is_box(volume: Volume) -> bool:
    """True when the volume's field of view is its grid box alone (no cylinder, range or mask)."""
    return volume.fov is None or volume.fov.is_unbounded


def overlap_mask(
    reference: Volume,
    moving: Volume,
    motion: RigidMotion,
    *,
    stride: int = 1,
    shape: tuple[int, int, int] | None = None,
    affine: NDArray[np.float64] | None = None,
    erode: int = 0,
    margin_vox: float = 0.0,
) -> NDArray[np.bool_]:
    """The reference voxels (every ``stride``-th per axis) that both fields of view see.

    A voxel centre ``x`` is valid when ``x`` is in the reference's field of view and ``M·x`` is
    in the moving image's field of view and inside its grid box (voxel index in ``[0, n − 1]``:
    trilinear interpolation then reads stored voxels only). ``shape``/``affine`` give the sampled
    grid directly (a sub-lattice whose affine is already scaled) instead of ``stride``.
    ``margin_vox`` (voxels of the images) keeps only samples at least that far inside both fields
    of view and grid boxes: where the images were presmoothed, samples nearer an edge than the
    kernel's reach hold values the edge has changed, differently in each image. ``erode`` removes
    that many layers of voxels (6-connected) from the boundary of the valid set, so that finite
    differences across a valid voxel stay inside it.
    """
    if shape is None or affine is None:
        a = reference.affine.copy()
        a[:3, :3] = a[:3, :3] * stride
        shape = tuple(-(-n // stride) for n in reference.shape)  # type: ignore[assignment]
        affine = a
    assert shape is not None and affine is not None
    xr, yr, zr = grid_coordinates_mm(shape, affine)
    valid = _inside(reference, xr, yr, zr, margin_vox)
    xm, ym, zm = grid_coordinates_mm(shape, affine, motion_matrix=motion.matrix)
    valid &= _inside(moving, xm, ym, zm, margin_vox)
    if erode > 0 and valid.any():
        valid = ndi.binary_erosion(valid, iterations=erode, border_value=0)
    return valid


def overlap_weights(
    reference: Volume,
    moving: Volume,
    motion: RigidMotion,
    *,
    shape: tuple[int, int, int],
    affine: NDArray[np.float64],
    margin_vox: float = 1.0,
) -> NDArray[np.float32]:
    """:func:`overlap_mask` made continuous in the motion: a weight 0–1 per sampled reference
    voxel (``shape``/``affine``: the sampled grid), 0 up to ``margin_vox`` voxels inside either
    image's grid box or field of view and rising linearly to 1 over the next voxel.

    An objective summed with these weights changes smoothly as the motion moves samples in and
    out of the overlap, where a 0/1 mask makes it jump by a whole sample's residual; a margin of
    at least one voxel keeps the finite differences of the warped image inside the data.
    """
    xr, yr, zr = grid_coordinates_mm(shape, affine)
    w = _ramp_inside(reference, xr, yr, zr, margin_vox)
    xm, ym, zm = grid_coordinates_mm(shape, affine, motion_matrix=motion.matrix)
    w *= _ramp_inside(moving, xm, ym, zm, margin_vox)
    return w


def _ramp_inside(
    volume: Volume, x: NDArray[np.float32], y: NDArray[np.float32], z: NDArray[np.float32], margin_vox: float
) -> NDArray[np.float32]:
    """0 up to ``margin_vox`` voxels inside the volume's grid box and field of view, rising to 1
    one voxel further in (a mask field of view: eroded by the margin, then 0 or 1)."""
    inv = np.linalg.inv(volume.affine).astype(np.float32)
    m = np.float32(margin_vox)
    w = np.ones(np.shape(x), dtype=np.float32)
    for row in range(3):
        t = inv[row, 0] * x + inv[row, 1] * y + inv[row, 2] * z + inv[row, 3]
        w *= np.clip(np.minimum(t - m, (volume.shape[row] - 1) - m - t), 0.0, 1.0)
    if fov_is_box(volume):
        return w
    assert volume.fov is not None
    vox = float(np.min(volume.spacing_mm))
    fov = volume.fov.shrunk(margin_vox * vox)
    if fov is None:
        return np.zeros(np.shape(x), dtype=np.float32)
    if fov.radius_mm is not None:
        cx, cy = fov.center_xy_mm
        rho = np.sqrt((x - np.float32(cx)) ** 2 + (y - np.float32(cy)) ** 2)
        w *= np.clip((fov.radius_mm - rho) / vox, 0.0, 1.0).astype(np.float32)
    if fov.z_range_mm is not None:
        lo, hi = fov.z_range_mm
        w *= np.clip(np.minimum(z - lo, hi - z) / vox, 0.0, 1.0).astype(np.float32)
    if fov.mask is not None:
        w *= FieldOfView(mask=fov.mask, mask_affine=fov.mask_affine).contains_xyz(x, y, z)
    return w


def _inside(
    volume: Volume, x: NDArray[np.float32], y: NDArray[np.float32], z: NDArray[np.float32], margin_vox: float
) -> NDArray[np.bool_]:
    """Which world points lie ``margin_vox`` voxels inside the volume's grid box and field of view."""
    inside = grid_box_contains(x, y, z, shape=volume.shape, affine=volume.affine, margin_vox=margin_vox)
    if not fov_is_box(volume):
        assert volume.fov is not None
        fov = volume.fov.shrunk(margin_vox * float(np.min(volume.spacing_mm)))
        if fov is None:
            return np.zeros(np.shape(x), dtype=bool)
        inside &= fov.contains_xyz(x, y, z)
    return inside


def _soft_box(t: NDArray[np.float32], n: int) -> NDArray[np.float32]:
    """Fraction of a unit voxel centred at index ``t`` inside ``[−0.5, n − 0.5]``."""
    return np.clip(np.minimum(t + 1.0, n - t), 0.0, 1.0).astype(np.float32)


def _soft_inside(
    fov: FieldOfView | None,
    shape: tuple[int, ...],
    affine: NDArray[np.float64],
    x: NDArray[np.float32],
    y: NDArray[np.float32],
    z: NDArray[np.float32],
    voxel_mm: float,
) -> NDArray[np.float32]:
    """Partial-volume weight (0–1) of unit voxels centred at world ``(x, y, z)`` inside the grid
    box of ``(shape, affine)`` and the field of view ``fov``: the fraction of the voxel's extent
    along each boundary's normal that lies inside (mask fields of view: nearest voxel, 0 or 1)."""
    inv = np.linalg.inv(affine).astype(np.float32)
    w = np.ones(x.shape, dtype=np.float32)
    for row in range(3):
        t = inv[row, 0] * x + inv[row, 1] * y + inv[row, 2] * z + inv[row, 3]
        w *= _soft_box(t, shape[row])
    if fov is None or fov.is_unbounded:
        return w
    if fov.radius_mm is not None:
        cx, cy = fov.center_xy_mm
        rho = np.sqrt((x - np.float32(cx)) ** 2 + (y - np.float32(cy)) ** 2)
        w *= np.clip((fov.radius_mm - rho) / voxel_mm + 0.5, 0.0, 1.0).astype(np.float32)
    if fov.z_range_mm is not None:
        lo, hi = fov.z_range_mm
        w *= np.clip(np.minimum(z - lo, hi - z) / voxel_mm + 0.5, 0.0, 1.0).astype(np.float32)
    if fov.mask is not None:
        w *= FieldOfView(mask=fov.mask, mask_affine=fov.mask_affine).contains_xyz(x, y, z)
    return w


def support_weights(
    volume: Volume,
    other: Volume,
    motion: RigidMotion,
) -> NDArray[np.float32]:
    """Weights (0–1) on ``volume``'s grid: the part of its field of view that the other image's
    field of view also covers, when a point ``x`` of ``volume`` is at ``motion·x`` in ``other``.

    For the reference pass ``motion`` = ``M`` (reference → moving), for the moving image
    ``M⁻¹``. The weights are the volume's own field of view (1 inside, 0 outside) times the
    partial-volume fraction of each voxel inside the other's grid box and field of view, so that
    the two weighted images hold the same part of the object.
    """
    voxel = float(np.min(other.spacing_mm))
    own = np.ones(volume.shape, dtype=np.float32) if fov_is_box(volume) else volume.fov_mask().astype(np.float32)
    x, y, z = grid_coordinates_mm(volume.shape, volume.affine, motion_matrix=motion.matrix)
    return own * _soft_inside(other.fov, other.shape, other.affine, x, y, z, voxel)


def truncated_mass_fraction(volume: Volume, weights: NDArray[np.float32]) -> float:
    """The share of the volume's non-negative mass that ``weights`` leave out (0–1)."""
    d = np.clip(volume.data, 0.0, None)
    total = float(d.sum(dtype=np.float64))
    if total <= 0:
        return 0.0
    return float(1.0 - float((d * weights).sum(dtype=np.float64)) / total)


class FovSmoother:
    """Gaussian presmoothing of one image, normalised inside its field of view.

    ``smooth(σ)`` is ``G∗(I·m) / G∗m`` with ``m`` the field-of-view mask (for the grid box alone:
    all ones on the grid, zero beyond), and 0 outside the field of view. Where the whole kernel
    lies inside the field of view this equals plain smoothing; near its edge it is the
    Gaussian-weighted mean of the measured voxels only, instead of counting the unmeasured ones
    beyond the edge as zeros. That holds where the edge cuts the object; where it does not
    (``normalise=None``, the default: the largest value on the edge is at most
    :data:`EDGE_WARN_FRACTION` of the largest inside, the rule of the truncation warning) the
    zeros beyond the edge are the truth, and ``smooth(σ)`` is plain smoothing ``G∗(I·m)``.
    The kernel is ``scipy.ndimage``'s (truncated at 4σ, σ in voxels);
    ``σ = 0`` gives the masked image itself. One FFT of the image is shared by every σ
    (:class:`~gcomreg.estimate.common.SmoothingBank`); the mask's own smoothing is separable
    for the grid box and for a cylinder times an axial range (the usual fields of view).
    """

    def __init__(
        self,
        image: NDArray[np.floating],
        volume: Volume,
        *,
        max_sigma_vox: float,
        normalise: bool | None = None,
        threads: int | None = None,
    ):
        self.shape = volume.shape
        self.mask = None if fov_is_box(volume) else volume.fov_mask()
        img = np.asarray(image, dtype=np.float32)
        self.src = img if self.mask is None else np.where(self.mask, img, np.float32(0))
        if normalise is None:
            inside = np.ones(self.shape, bool) if self.mask is None else self.mask
            normalise = _edge_fraction(self.src, inside) > EDGE_WARN_FRACTION
        self.normalise = bool(normalise)
        self.bank = SmoothingBank(self.src, max_sigma_vox=max_sigma_vox, threads=threads) if max_sigma_vox > 0 else None
        self.mask_bank = None
        if self.mask is not None and self.bank is not None and not _separable(self.mask):
            self.mask_bank = SmoothingBank(self.mask.astype(np.float32), max_sigma_vox=max_sigma_vox, threads=threads)

    def smooth(self, sigma_vox: float) -> NDArray[np.float32]:
        """The image smoothed with a Gaussian of ``sigma_vox`` voxels, normalised in the field of view."""
        if sigma_vox <= 0 or self.bank is None:
            return np.array(self.src, dtype=np.float32, copy=True)
        num = self.bank.smooth(sigma_vox)
        if not self.normalise:  # nothing cut at the edge: plain smoothing, zeros beyond the field of view
            out = num if self.mask is None else np.where(self.mask, num, np.float32(0))
            return np.maximum(out, 0, out=out)
        if self.mask is None:
            den = _box_weight(self.shape, sigma_vox)
        elif self.mask_bank is None:
            den = _separable_weight(self.mask, sigma_vox)
        else:
            den = self.mask_bank.smooth(sigma_vox)
        out = np.zeros_like(num)
        keep = den > 1e-3 if self.mask is None else self.mask & (den > 1e-3)
        np.divide(num, den, out=out, where=keep)
        np.maximum(out, 0, out=out)  # FFT round-off can leave tiny negatives
        return out


def smooth_in_fov(
    image: NDArray[np.floating],
    volume: Volume,
    sigmas_vox: tuple[float, ...],
    *,
    threads: int | None = None,
) -> dict[float, NDArray[np.float32]]:
    """``image`` (on ``volume``'s grid) smoothed with each σ (voxels) by :class:`FovSmoother`."""
    positive = [s for s in sigmas_vox if s > 0]
    sm = FovSmoother(image, volume, max_sigma_vox=max(positive, default=0.0), threads=threads)
    return {s: sm.smooth(s) for s in sigmas_vox}


def _smooth_1d(n: int, sigma: float, profile: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
    p = np.ones(n, dtype=np.float32) if profile is None else profile.astype(np.float32)
    return ndi.gaussian_filter1d(p, sigma, mode="constant", cval=0.0, truncate=GAUSSIAN_TRUNCATE).astype(np.float32)


def _box_weight(shape: tuple[int, ...], sigma: float) -> NDArray[np.float32]:
    """``G∗1`` of the grid box: the separable product of three smoothed 1-D boxes."""
    a, b, c = (_smooth_1d(n, sigma) for n in shape[:3])
    return (a[:, None, None] * b[None, :, None]) * c[None, None, :]


def _separable(mask: NDArray[np.bool_]) -> bool:
    """True when ``mask`` is (a 2-D mask in i, j) × (a 1-D range in k): a cylinder times a slab."""
    cols = np.asarray(mask.any(axis=2))
    rows = np.asarray(mask.any(axis=(0, 1)))
    return bool(np.array_equal(mask, cols[:, :, None] & rows[None, None, :]))


def _separable_weight(mask: NDArray[np.bool_], sigma: float) -> NDArray[np.float32]:
    cols = np.asarray(mask.any(axis=2), dtype=np.float32)
    rows = np.asarray(mask.any(axis=(0, 1)), dtype=np.float32)
    g2 = ndi.gaussian_filter(cols, sigma, mode="constant", cval=0.0, truncate=GAUSSIAN_TRUNCATE).astype(np.float32)
    return g2[:, :, None] * _smooth_1d(mask.shape[2], sigma, rows)[None, None, :]


def _radial_power(bank: SmoothingBank, edges: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean power ``|F|²`` of the bank's image in bins of radial frequency (cycles per voxel)."""
    lx, ly, lz = bank.padded
    fx, fy = np.fft.fftfreq(lx), np.fft.fftfreq(ly)
    fz = np.fft.rfftfreq(lz)
    nu2 = (fx[:, None, None] ** 2 + fy[None, :, None] ** 2) + fz[None, None, :] ** 2
    power = np.abs(bank._spectrum) ** 2
    idx = np.digitize(np.sqrt(nu2).ravel(), edges) - 1
    ok = (idx >= 0) & (idx < len(edges) - 1)
    sums = np.bincount(idx[ok], weights=power.ravel()[ok], minlength=len(edges) - 1)
    counts = np.bincount(idx[ok], minlength=len(edges) - 1)
    return np.asarray(sums / np.maximum(counts, 1), dtype=np.float64)


def relative_blur_vox(reference: FovSmoother, moving: FovSmoother) -> float:
    """How much smoother the moving image is than the reference, as a Gaussian σ (voxels):
    ``> 0`` the moving image is the smoother one (the reference needs that much more smoothing to
    match it), ``< 0`` the reference is.

    For ``g = G_s ∗ f`` the power spectra satisfy ``|G|² / |F|² = exp(−4π² s² ν²)`` (ν in cycles
    per voxel), independent of where the object lies. ``ln(P_mov / P_ref)`` is fitted by
    ``−4π² Δ ν²`` over the frequencies where both images stand above their noise floor (the
    mean power at ν ≥ 0.4); ``Δ = s_mov² − s_ref²`` and the result is ``sign(Δ)·sqrt(|Δ|)``.
    0 when either image has no such band (no smoothing difference can be told from noise).
    """
    if reference.bank is None or moving.bank is None:
        return 0.0
    edges = np.linspace(0.0, 0.5, 41)
    centres = 0.5 * (edges[:-1] + edges[1:])
    pr, pm = _radial_power(reference.bank, edges), _radial_power(moving.bank, edges)
    floor_r, floor_m = (float(np.mean(p[centres >= 0.4])) for p in (pr, pm))
    band = (centres > 0.02) & (pr > 10.0 * floor_r) & (pm > 10.0 * floor_m)
    if np.count_nonzero(band) < 3:
        return 0.0
    nu2 = centres[band] ** 2
    y = np.log(pm[band] / pr[band])
    y = y - y[0]  # the ratio of the two images' total powers is not a blur
    x = -4.0 * np.pi**2 * (nu2 - nu2[0])
    delta = float(np.dot(x, y) / max(float(np.dot(x, x)), 1e-30))
    return float(np.sign(delta) * np.sqrt(abs(delta)))


def move_back(
    frame: Volume,
    grid: Volume,
    motion: RigidMotion | None,
    *,
    interp: str = "gaussian",
    gaussian_sigma_vox: float = GAUSSIAN_SIGMA_VOX,
    threads: int | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """``frame`` moved back onto ``grid`` (sampled at ``M·x``; ``None``: as it is) and the voxels of
    ``grid`` it covers (gcomreg.compensate.summation's docstring, "Field of view"); the moved image is 0 elsewhere."""
    m = RigidMotion.identity() if motion is None else motion
    still = m.allclose(RigidMotion.identity(), atol=1e-12)
    if still:
        moved = np.asarray(frame.data, dtype=np.float32)
    else:
        moved = resample_onto(
            frame, grid, motion=m, interp=interp, gaussian_sigma_vox=gaussian_sigma_vox, threads=threads
        )
    # a 3x3x3 kernel reads one voxel beyond the sample: it covers only one voxel inside the data
    margin = 0.0 if still or interp in ("nearest", "linear") else 1.0
    covered = overlap_mask(grid, frame, m, margin_vox=margin)
    return np.where(covered, moved, np.float32(0)), covered
