"""Benchmark for motion estimation (issue 2): GCOM search, principal axes, estimate --refine vs elastix.

The pair: the MCAT-like torso phantom (gcomreg.simulate.phantoms.mcat) at 128³, 3.125 mm voxels, blurred
to a SPECT-like resolution (Gaussian, FWHM 8 mm) and given Poisson noise with a mean of 123
counts in the LV wall (about 9% noise there); the moving image is the phantom moved
analytically by the paper's MCAT motion (15 degrees about y plus a translation), with its own
noise realisation. Times are wall-clock on this machine; accuracy is against the exact motion.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import ndimage as ndi
from timing import md_table, median_time

from gcomreg.errors import MethodWarning
from gcomreg.estimate import EstimationSettings, estimate_motion
from gcomreg.estimate.gcom import DEFAULT_SIGMAS_VOX, estimate_gcom
from gcomreg.estimate.principal_axes import estimate_principal_axes
from gcomreg.io.elastix import RIGID_REGISTRATION
from gcomreg.io.motionfile import read_motion_file
from gcomreg.io.nifti import write_nifti
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.studies.pet_head_motion import _elastix_motion
from gcomreg.volume import Volume, grid_points_mm

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

TRUTH = RigidMotion.from_euler((0.0, 15.0, 0.0), translation_mm=(12.0, -8.0, 10.0), center_mm=(0.0, 0.0, 0.0))
LV_WALL_COUNTS = 123.0  # mean counts per voxel in the LV wall: 1/sqrt(123) = 9% noise
FWHM_MM = 8.0

ELASTIX_PARAMS = RIGID_REGISTRATION.format(metric="AdvancedMeanSquares", iterations=250)


def make_pair(size: int = 128, seed: int = 2006) -> tuple[Volume, Volume, np.ndarray]:
    from gcomreg.simulate.phantoms import mcat

    ref_ph = mcat(size=size)
    mov_ph = mcat(size=size, motion=TRUTH)
    vox = float(ref_ph.activity.spacing_mm[0])
    sigma = FWHM_MM / (2.0 * np.sqrt(2.0 * np.log(2.0))) / vox
    lv = ref_ph.mask(*[c.name for c in ref_ph.compartments if c.name.startswith("lv")])
    blurred_ref = ndi.gaussian_filter(ref_ph.activity.data, sigma)
    scale = LV_WALL_COUNTS / float(blurred_ref[lv].mean())
    rng = np.random.default_rng(seed)
    ref = ref_ph.activity.with_data(rng.poisson(blurred_ref * scale).astype(np.float32))
    blurred_mov = ndi.gaussian_filter(mov_ph.activity.data, sigma)
    mov = mov_ph.activity.with_data(rng.poisson(blurred_mov * scale).astype(np.float32))
    obj = grid_points_mm(ref, ref_ph.activity.data > 0)
    return ref, mov, obj


def elastix_motion(out_dir: Path) -> RigidMotion:
    """Read elastix's TransformParameters.0.txt (Euler, LPS, fixed -> moving) as a RAS motion."""
    return _elastix_motion(out_dir / "TransformParameters.0.txt")


def run_cmd(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(args, check=True, capture_output=True, text=True)
    return time.perf_counter() - t0


def run() -> str:
    from reference_gcom import plain_search

    warnings.simplefilter("ignore", MethodWarning)
    ref, mov, obj = make_pair()
    rows = []

    def err(m: RigidMotion) -> tuple[float, float]:
        e = motion_error(m, TRUTH, points_mm=obj, center_mm=obj.mean(axis=0))
        return e.rotation_error_deg, e.mean_displacement_error_mm

    t_fast, t_min, t_max = median_time(lambda: estimate_gcom(ref, mov), repeat=5)
    fast = estimate_gcom(ref, mov)
    t0 = time.perf_counter()
    plain = plain_search(ref.data, ref.affine, mov.data, mov.affine, sigmas=DEFAULT_SIGMAS_VOX)
    t_plain = time.perf_counter() - t0
    best = plain[0][0]
    rows.append(
        [
            "GCOM search, gcomreg (12 sigmas x 10 triples)",
            f"{t_fast:.2f} ({t_min:.2f}-{t_max:.2f})",
            *[f"{v:.3f}" for v in err(fast.motion)],
            f"{fast.rmsd:.5g}",
        ]
    )
    rows.append(
        [
            "GCOM search, plain numpy/scipy reference (all 120 at full size)",
            f"{t_plain:.1f}",
            *[f"{v:.3f}" for v in err(RigidMotion(plain[0][3]))],
            f"{best:.5g}",
        ]
    )
    t_pa, pa_min, pa_max = median_time(lambda: estimate_principal_axes(ref, mov), repeat=5)
    pa = estimate_principal_axes(ref, mov)
    rows.append(
        [
            "principal axes, gcomreg",
            f"{t_pa:.3f} ({pa_min:.3f}-{pa_max:.3f})",
            *[f"{v:.3f}" for v in err(pa.motion)],
            "-",
        ]
    )
    est = estimate_motion(ref, mov, estimation=EstimationSettings(method="gcom", refine=True))
    rows_cmd = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_nifti(d / "ref.nii.gz", ref)
        write_nifti(d / "mov.nii.gz", mov)
        exe = shutil.which("gcomreg", path=str(Path(sys.executable).parent)) or "gcomreg"
        cmd = [
            exe,
            "estimate",
            str(d / "ref.nii.gz"),
            str(d / "mov.nii.gz"),
            "-o",
            str(d / "m.json"),
            "--method",
            "gcom",
            "--refine",
            "--quiet",
        ]
        times = sorted(run_cmd(cmd) for _ in range(3))
        ours = read_motion_file(d / "m.json").frames[0].motion
        rows_cmd.append(
            [
                "`gcomreg estimate --method gcom --refine` (whole command)",
                f"{times[1]:.2f} ({times[0]:.2f}-{times[2]:.2f})",
                *[f"{v:.3f}" for v in err(ours)],
            ]
        )
        if shutil.which("elastix"):
            (d / "p.txt").write_text(ELASTIX_PARAMS)
            (d / "ex").mkdir()
            env = dict(os.environ)  # elastix uses its own threads (-threads 2)
            ecmd = [
                "elastix",
                "-f",
                str(d / "ref.nii.gz"),
                "-m",
                str(d / "mov.nii.gz"),
                "-p",
                str(d / "p.txt"),
                "-out",
                str(d / "ex"),
                "-threads",
                "2",
            ]
            et = []
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run(ecmd, check=True, capture_output=True, env=env)
                et.append(time.perf_counter() - t0)
            et.sort()
            e_rot, e_disp = err(elastix_motion(d / "ex"))
            rows_cmd.append(
                [
                    "elastix 5 rigid (Euler, AdvancedMeanSquares, 3 levels, 4096 random samples)",
                    f"{et[1]:.2f} ({et[0]:.2f}-{et[2]:.2f})",
                    f"{e_rot:.3f}",
                    f"{e_disp:.3f}",
                ]
            )
        else:
            rows_cmd.append(["elastix (not installed: scripts/install-system-tools.sh --bench)", "-", "-", "-"])
    chosen_ratio = fast.rmsd / best
    text = [
        "## Motion estimation (issue 2)",
        "",
        "Pair: MCAT-like torso, 128³ × 3.125 mm, blurred to FWHM 8 mm, Poisson noise (mean 123 counts in the",
        "LV wall, about 9%), moved by 15° about y and (12, −8, 10) mm; both images noisy (independent",
        "realisations). Errors against the exact motion: rotation angle (deg) and mean displacement over the",
        "object's voxels (mm). Times: median (min–max) seconds of 5 runs (commands: 3 runs, including",
        "Python start-up and reading the NIfTI files).",
        "",
        md_table(["method", "time (s)", "rot. err. (deg)", "mean displ. err. (mm)", "RMSD (eq. 3)"], rows),
        "",
        f"The fast search's choice: σ = {fast.sigma_vox:g} voxels, powers {fast.powers}; its full-grid RMSD is "
        f"{100 * (chosen_ratio - 1):+.3f}% from the best of all 120 candidates of the plain search "
        f"(σ = {plain[0][1]:g}, powers {plain[0][2]}); the requirement is within 1%. "
        f"Speed-up over the plain search (same machine, same run): {t_plain / t_fast:.0f}x. The paper's "
        f"50 s for its search was measured on another machine (a 2.8 GHz Xeon of 2006) with another "
        f"implementation: {50.0 / t_fast:.0f}x that time is not a like-for-like speed-up.",
        "",
        md_table(["command", "time (s)", "rot. err. (deg)", "mean displ. err. (mm)"], rows_cmd),
        "",
        "In-process `estimate_motion(..., estimation=EstimationSettings(refine=True))`: "
        f"{est.seconds:.2f} s; refine levels "
        f"{est.refine.levels if est.refine else '-'}, iterations {est.refine.iterations if est.refine else '-'}, "
        f"eq. 3 RMSD {est.refine.rmsd_start:.5g} → {est.refine.rmsd_end:.5g}."
        if est.refine
        else "",
    ]
    return "\n".join(text)


if __name__ == "__main__":
    print(run())
