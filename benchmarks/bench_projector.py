"""SPECT projector, OSEM and motion-modelled OSEM: speed, against a plain numpy/scipy baseline.

Times gcomreg.system.projector (attenuation + distance-dependent Gaussian collimator response) for
one forward and one back projection at 64³ / 60 views and 128³ / 120 views, one OSEM
iteration at 64³ / 60 views (10 and 8 subsets) and 128³ / 60 views (8 subsets), recon-mc
with two motion states against plain OSEM, and a plain rotate–attenuate–blur–sum forward
pass written here with scipy.ndimage (rotate, order 1; gaussian_filter per depth plane),
timed in the same run. The PyTomography figures are the external reference numbers quoted
in the reconstruction issue (PyTomography 3.4.0, torch on this machine's 2 CPU threads,
attenuation + Gaussian PSF); bench_peers.py measures PyTomography itself in the same run.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from scipy import ndimage as ndi
from timing import md_table, median_time

from gcomreg._helpers import default_threads
from gcomreg.geometry import AcquisitionGeometry, orbit
from gcomreg.motion import RigidMotion
from gcomreg.recon.osem import MotionModelledSystem, osem
from gcomreg.schedule import alternating
from gcomreg.system.cache import system_cache
from gcomreg.system.projector import BLUR_BLOCK_BINS, DEFAULT_KERNEL_TRUNCATE, SpectProjector, depth_planes_mm

RADIUS_MM = 250.0
FOV_MM = 409.6  # 64 × 6.4 mm or 128 × 3.2 mm
MU_CM = 0.15

PYTOMOGRAPHY = {  # seconds, external reference (issue 4)
    "fwd64": "0.82",
    "back64": "1.28",
    "iter64": "2.1–2.2",
    "fwd128": "about 13",
    "back128": "14–15",
    "iter128": "about 30",
}
BASELINE_QUOTED = {"fwd64": "1.1–1.5", "fwd128": "6.5–13.5"}


def geometry(n: int, n_views: int, arc_deg: float) -> AcquisitionGeometry:
    angles, heads = orbit(n_views=n_views, arc_deg=arc_deg)
    return AcquisitionGeometry(angles_deg=angles, radius_mm=(RADIUS_MM,), head=heads, n_u=n, n_v=n, bin_mm=FOV_MM / n)


def phantom(g: AcquisitionGeometry) -> tuple[np.ndarray, np.ndarray]:
    """An elliptical water body (μ = 0.15 cm⁻¹) with a hot ellipsoid, on the image grid."""
    n, b = g.n_u, g.bin_mm
    c = (np.arange(n) - (n - 1) / 2.0) * b
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    body = (x / 150.0) ** 2 + (y / 110.0) ** 2 + (z / 160.0) ** 2 <= 1.0
    hot = ((x - 30.0) / 40.0) ** 2 + ((y + 10.0) / 35.0) ** 2 + (z / 45.0) ** 2 <= 1.0
    act = body.astype(np.float32) + 4.0 * hot.astype(np.float32)
    return act, (MU_CM * body).astype(np.float32)


class PlainProjector:
    """Baseline: per view, scipy.ndimage.rotate (order 1) the image, multiply by attenuation
    factors (precomputed per view from the rotated μ-map, not timed), blur each depth plane
    with scipy.ndimage.gaussian_filter (σ from FWHM = a + b·d, truncate 4), sum over depth."""

    def __init__(self, g: AcquisitionGeometry, mu_cm: np.ndarray) -> None:
        self.g = g
        n, b = g.n_u, g.bin_mm
        depth = (np.arange(n) - (n - 1) / 2.0) * b  # along axis 1 after rotation, detector at +
        self.sigma = g.collimator.sigma_mm(RADIUS_MM - depth) / b
        self.att = []
        for a in g.angles_deg:
            m = ndi.rotate(mu_cm, a, axes=(0, 1), reshape=False, order=1, mode="constant") * (b / 10.0)
            tail = np.cumsum(m[:, ::-1], axis=1)[:, ::-1] - 0.5 * m
            self.att.append(np.exp(-tail).astype(np.float32))

    def forward(self, image: np.ndarray) -> np.ndarray:
        g = self.g
        out = np.empty((g.n_views, g.n_u, g.n_v), np.float32)
        for v, a in enumerate(g.angles_deg):
            r = ndi.rotate(image, a, axes=(0, 1), reshape=False, order=1, mode="constant")
            r *= self.att[v]
            acc = np.zeros((g.n_u, g.n_v), np.float32)
            for c in range(g.n_u):
                acc += ndi.gaussian_filter(r[:, c, :], self.sigma[c], mode="constant", truncate=DEFAULT_KERNEL_TRUNCATE)
            out[v] = acc
        return out


def _projector(n: int, n_views: int, arc_deg: float) -> tuple[np.ndarray, SpectProjector, float, np.ndarray]:
    """The phantom, its precomputed projector, the projector's set-up time (s, uncached: the
    system-model cache is emptied first) and its projections."""
    system_cache.clear()
    g = geometry(n, n_views, arc_deg)
    act, mu = phantom(g)
    t0 = time.perf_counter()
    p = SpectProjector(g, mu_map_cm=mu)
    p.precompute()
    setup = time.perf_counter() - t0
    return act, p, setup, p.forward(act)


def bench_projection(n: int, n_views: int, arc_deg: float, repeat: int) -> dict[str, float]:
    act, p, setup, y = _projector(n, n_views, arc_deg)
    fwd = median_time(lambda: p.forward(act), repeat=repeat, warmup=0)[0]
    back = median_time(lambda: p.back(y), repeat=repeat, warmup=0)[0]
    return {"setup": setup, "fwd": fwd, "back": back}


def bench_osem(n: int, n_views: int, subsets: int, iterations: int) -> dict[str, float]:
    _, p, setup, y = _projector(n, n_views, 180.0)
    res = osem(y, p, iterations=iterations, subsets=subsets)
    return {
        "setup": setup + res.seconds_setup,
        "iter": statistics.median(res.seconds_per_iteration),
    }


def bench_recon_mc(n: int, n_views: int, subsets: int, iterations: int) -> dict[str, float]:
    _, p, _, y = _projector(n, n_views, 180.0)
    plain = osem(y, p, iterations=iterations, subsets=subsets)
    out = {"plain": statistics.median(plain.seconds_per_iteration)}
    moved = RigidMotion.from_euler((2.0, -3.0, 6.0), translation_mm=(8.0, -5.0, 4.0))
    other = RigidMotion.from_euler((-2.0, 1.0, -4.0), translation_mm=(-6.0, 3.0, -2.0))
    for key, states in (
        ("ref+moved", (RigidMotion.identity(), moved)),
        ("both moved", (other, moved)),
    ):
        t0 = time.perf_counter()
        system = MotionModelledSystem(p, alternating(states, n_views=n_views), interp="gaussian")
        setup = time.perf_counter() - t0
        res = osem(y, system, iterations=iterations, subsets=subsets)
        out[key] = statistics.median(res.seconds_per_iteration)
        out[key + " setup"] = setup
    return out


def bench_baseline(n: int, n_views: int, repeat: int) -> dict[str, float]:
    g = geometry(n, n_views, 180.0)
    act, mu = phantom(g)
    base = PlainProjector(g, mu)
    t = median_time(lambda: base.forward(act), repeat=repeat, warmup=0)[0]
    ours = SpectProjector(g, mu_map_cm=mu).forward(act)
    ref = base.forward(act)
    diff = float(np.sqrt(np.mean((ours - ref) ** 2)) / np.sqrt(np.mean(ref**2)))
    return {"fwd": t, "rel_diff": diff}


def run() -> str:
    threads = default_threads()
    p64 = bench_projection(64, 60, 180.0, repeat=5)
    p128 = bench_projection(128, 120, 360.0, repeat=3)
    p128_60 = bench_projection(128, 60, 180.0, repeat=3)
    o64_10 = bench_osem(64, 60, 10, iterations=5)
    o64_8 = bench_osem(64, 60, 8, iterations=5)
    o128 = bench_osem(128, 60, 8, iterations=3)
    mc64 = bench_recon_mc(64, 60, 10, iterations=4)
    mc128 = bench_recon_mc(128, 60, 8, iterations=2)
    b64 = bench_baseline(64, 60, repeat=3)
    b128 = bench_baseline(128, 60, repeat=1)
    n_c64, n_c128 = len(depth_planes_mm(64, 1.0)), len(depth_planes_mm(128, 1.0))

    rows = [
        [
            "forward, 64³ / 60 views",
            p64["fwd"],
            PYTOMOGRAPHY["fwd64"],
            f"{b64['fwd']:.3g} (quoted {BASELINE_QUOTED['fwd64']})",
        ],
        ["back, 64³ / 60 views", p64["back"], PYTOMOGRAPHY["back64"], ""],
        ["forward + back, 64³ / 60 views", p64["fwd"] + p64["back"], "2.1 (0.82 + 1.28)", ""],
        ["forward, 128³ / 120 views", p128["fwd"], "", ""],
        ["back, 128³ / 120 views", p128["back"], "", ""],
        ["forward + back, 128³ / 120 views", p128["fwd"] + p128["back"], "", ""],
        [
            "forward, 128³ / 60 views",
            p128_60["fwd"],
            PYTOMOGRAPHY["fwd128"],
            f"{b128['fwd']:.3g} (quoted {BASELINE_QUOTED['fwd128']})",
        ],
        ["back, 128³ / 60 views", p128_60["back"], PYTOMOGRAPHY["back128"], ""],
        ["OSEM iteration, 64³ / 60 views, 10 subsets", o64_10["iter"], PYTOMOGRAPHY["iter64"], ""],
        ["OSEM iteration, 64³ / 60 views, 8 subsets", o64_8["iter"], PYTOMOGRAPHY["iter64"], ""],
        ["OSEM iteration, 128³ / 60 views, 8 subsets", o128["iter"], PYTOMOGRAPHY["iter128"], ""],
    ]
    table = md_table(
        [
            "operation (attenuation + collimator PSF)",
            "gcomreg (s)",
            "PyTomography 3.4 (s, quoted)",
            "plain numpy/scipy (s, this run)",
        ],
        rows,
    )
    mc_rows = []
    for label, mc in (("64³ / 60 views, 10 subsets", mc64), ("128³ / 60 views, 8 subsets", mc128)):
        for key in ("ref+moved", "both moved"):
            mc_rows.append(
                [
                    label,
                    key,
                    mc["plain"],
                    mc[key],
                    f"{mc[key] / mc['plain']:.2f}x",
                    mc[key + " setup"],
                ]
            )
    mc_table = md_table(
        [
            "grid",
            "two states",
            "plain OSEM (s/iter)",
            "recon-mc (s/iter)",
            "ratio",
            "recon-mc setup (s)",
        ],
        mc_rows,
    )
    return f"""## SPECT projector and OSEM

Projector model (gcomreg.system.projector): bilinear transaxial rotation (one sparse matrix per view,
applied to all axial slices at once), attenuation exp(−∫μ) to the detector (factors computed once
per view), distance-dependent Gaussian collimator response FWHM(d) = 4.0 mm + 0.035·d
(LEHR-like), **bin-integrated and truncated at {DEFAULT_KERNEL_TRUNCATE:g} σ**, per depth plane,
applied as banded BLAS products in blocks of {BLUR_BLOCK_BINS} bins on chunks of planes;
{n_c64} (64³) and {n_c128} (128³) depth planes cover the whole square
grid; float32; {threads} threads over views with OpenBLAS single-threaded. Geometry: radius
{RADIUS_MM:g} mm, detector {FOV_MM:g} mm wide ({FOV_MM / 64:g} mm bins at 64, {FOV_MM / 128:g} mm at
128); 60 views over 180° (the MCAT study) unless 120 views (360°); an elliptical water phantom
(μ = {MU_CM} cm⁻¹). Median of 3–5 runs (one for the 128³ baseline); setup (rotation matrices,
kernels, attenuation factors; uncached, the system-model cache emptied first) not included:
{p64["setup"]:.2g} s at 64³ / 60 views,
{p128["setup"]:.2g} s at 128³ / 120 views, {o128["setup"]:.2g} s at 128³ / 60 views including the
8 sensitivity images.

{table}

Targets (issue 4): at most 0.7 s per OSEM iteration at 64³ / 60 views and 10 s at 128³ / 60 views.
The PyTomography column is the issue's reference measurement (PyTomography 3.4.0, torch, 2 threads,
attenuation + Gaussian collimator PSF), quoted; PyTomography is measured in the same run, on the
same phantom, in the "Peers side by side" section. The baseline column is the plain
rotate–attenuate–blur–sum forward pass in this file (scipy.ndimage.rotate order 1,
gaussian_filter per depth plane with truncate 4, attenuation factors precomputed and not timed),
timed in this run. Its projections differ from gcomreg's by {100 * b64["rel_diff"]:.1f} % (64³)
and {100 * b128["rel_diff"]:.1f} % (128³) RMS: it keeps n instead of {n_c64} / {n_c128} depth
planes (cutting the grid's corners) and samples its kernels instead of integrating them over
the bins.

Motion-modelled OSEM (recon-mc), two motion states present at every view with weight 0.5 (the
paper's MCAT mixed acquisition), 3-D Gaussian interpolation (27 taps) as sparse matrices split
over the threads; "ref+moved": one state is the reference pose (not resampled), "both moved":
neither is. The collimator blur is applied once per view for both states. Goals: at most 2.5x the
plain reconstruction (issue 4), 2.0x with both states moved (issue 24).

{mc_table}
"""
