"""Truncated pairs (issue 22): estimation when the field of view cuts the object, against elastix.

The MCAT-like torso (the paper's two configurations: 15° about y plus a translation) acquired by
a camera whose axial field of view (150 mm) is shorter than the body: the liver is cut, and the
body continues beyond the cut (``simulate acquisition --axial-fov-mm``: attenuation and the
activity outside the field of view are simulated, the detector keeps the central rows). Each
configuration is simulated noise-free once with the independent forward model (``--grid-oversample
2``), then given Poisson noise at 1M counts in the heart per replicate, and reconstructed with
its own μ-map (OSEM 6 x 10, attenuation and collimator response). On every pair, in the same run:

* gcomreg (this checkout): GCOM, principal axes, GCOM + refine (whole commands, timed);
* gcomreg before issue 22 (``BASE``, the same three, from a checkout of that commit): today's bias;
* elastix 5 rigid (Euler, AdvancedMeanSquares, 3 levels, the parameter file of bench_estimate).

And the identity pair: one reconstruction against the same acquisition reconstructed with an
8 mm post-filter (truth: no motion), gcomreg refine and elastix.

Errors: rotation angle of the residual rotation (deg) and mean displacement over the object's
voxels (activity ≥ 0.1 × max, mm). Spread: mean ± SD (min–max) over the replicates; paired
comparisons: Wilcoxon signed-rank p, wins of the first method.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_estimate import ELASTIX_PARAMS, elastix_motion
from timing import md_table

from gcomreg.io.images import read_volume
from gcomreg.io.motionfile import read_motion_file
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.studies.stats import paired, summarize
from gcomreg.volume import center_of_mass_mm, grid_points_mm

ROOT = Path(__file__).resolve().parent.parent
#: The last commit before issue 22's field-of-view handling.
BASE = "6e949c6"
AXIAL_FOV_MM = 150.0
SIZES = {64: 5, 128: 3}  # grid N³ → noise replicates
COUNTS = "1M"
METHODS = {"gcom": ["--method", "gcom"], "pa": ["--method", "pa"], "refine": ["--method", "gcom", "--refine"]}


def _gcomreg(*args: Any, pythonpath: Path | None = None) -> float:
    env = dict(os.environ)
    if pythonpath is not None:  # ahead of the installed checkout (and run where no gcomreg/ folder is)
        env["PYTHONPATH"] = str(pythonpath)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "gcomreg.cli.main", *map(str, args)],
        check=True,
        capture_output=True,
        env=env,
        cwd=tempfile.gettempdir(),
    )
    return time.perf_counter() - t0


def _base_checkout(where: Path) -> Path | None:
    """The ``BASE`` commit's gcomreg package, unpacked (``None`` outside a git checkout)."""
    try:
        blob = subprocess.run(
            ["git", "-C", str(ROOT), "archive", "--format=tar", BASE, "gcomreg"], check=True, capture_output=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    out = where / "base"
    out.mkdir()
    tar = where / "base.tar"
    tar.write_bytes(blob)
    with tarfile.open(tar) as t:
        t.extractall(out, filter="data")
    return out


def _elastix(fixed: Path, moving: Path, work: Path) -> tuple[RigidMotion, float]:
    work.mkdir(parents=True, exist_ok=True)
    (work / "p.txt").write_text(ELASTIX_PARAMS)
    t0 = time.perf_counter()
    subprocess.run(
        ["elastix", "-f", str(fixed), "-m", str(moving), "-p", str(work / "p.txt"), "-out", str(work), "-threads", "2"],
        check=True,
        capture_output=True,
    )
    return elastix_motion(work), time.perf_counter() - t0


def _pair_files(d: Path, size: int, replicates: int) -> list[dict[str, Path]]:
    """Phantoms, noise-free projections, then per replicate the noisy pair and its reconstructions."""
    fov = ["--axial-fov-mm", AXIAL_FOV_MM]
    for k in (1, 2):
        _gcomreg("simulate", "phantom", "mcat", "--size", size, "--position", k, *fov, "-o", d / f"ph{k}", "-q")
        _gcomreg(
            "simulate", "acquisition", "mcat", "--size", size, "--position", k, *fov, "--counts-heart", COUNTS,
            "--noise-free", "--grid-oversample", 2, "-o", d / f"nf{k}.nii.gz", "-q",
        )  # fmt: skip
    out = []
    for r in range(replicates):
        files: dict[str, Path] = {}
        for k in (1, 2):
            proj = d / f"r{r}_p{k}.nii.gz"
            seed = f"trunc-{size}-{r}-{k}"
            _gcomreg(
                "simulate", "noise", d / f"nf{k}.nii.gz", "--counts-heart", COUNTS, "--seed", seed, "-o", proj, "-q"
            )
            files[f"recon{k}"] = d / f"r{r}_recon{k}.nii.gz"
            _gcomreg("reconstruct", proj, "--mu", d / f"ph{k}" / "mu.nii.gz", "-o", files[f"recon{k}"], "-q")
        files["smooth1"] = d / f"r{r}_recon1_pf8.nii.gz"
        mu1 = d / "ph1" / "mu.nii.gz"
        _gcomreg(
            "reconstruct", d / f"r{r}_p1.nii.gz", "--mu", mu1, "--postfilter-fwhm-mm", 8, "-o", files["smooth1"], "-q"
        )
        out.append(files)
    return out


def _errors(m: RigidMotion, truth: RigidMotion, pts: np.ndarray, com: np.ndarray) -> tuple[float, float]:
    e = motion_error(m, truth, points_mm=pts, center_mm=com)
    return e.rotation_error_deg, e.mean_displacement_error_mm


def _case(size: int, replicates: int, base: Path | None, d: Path) -> dict[str, Any]:
    pairs = _pair_files(d, size, replicates)
    truth = read_motion_file(d / "ph2" / "motion.json").frames[0].motion
    obj = read_volume(d / "ph1" / "activity.nii.gz")
    pts = grid_points_mm(obj, obj.data >= 0.1 * float(obj.data.max()))
    com = center_of_mass_mm(obj)
    res: dict[str, dict[str, list[float]]] = {}

    def add(name: str, m: RigidMotion, seconds: float, want: RigidMotion) -> None:
        rot, disp = _errors(m, want, pts, com)
        r = res.setdefault(name, {"rot": [], "disp": [], "s": []})
        r["rot"].append(rot)
        r["disp"].append(disp)
        r["s"].append(seconds)

    for i, f in enumerate(pairs):
        for name, args in METHODS.items():
            out = d / f"r{i}_{name}.json"
            t = _gcomreg("estimate", f["recon1"], f["recon2"], "-o", out, *args, "-q")
            add(name, read_motion_file(out).frames[0].motion, t, truth)
            if base is not None:
                out_b = d / f"r{i}_{name}_base.json"
                t = _gcomreg("estimate", f["recon1"], f["recon2"], "-o", out_b, *args, "-q", pythonpath=base)
                add(f"{name} (before)", read_motion_file(out_b).frames[0].motion, t, truth)
        out = d / f"r{i}_identity.json"
        t = _gcomreg("estimate", f["recon1"], f["smooth1"], "-o", out, *METHODS["refine"], "-q")
        add("identity: refine", read_motion_file(out).frames[0].motion, t, RigidMotion.identity())
        if shutil.which("elastix"):
            m, t = _elastix(f["recon1"], f["recon2"], d / f"r{i}_ex")
            add("elastix", m, t, truth)
            m, t = _elastix(f["recon1"], f["smooth1"], d / f"r{i}_exid")
            add("identity: elastix", m, t, RigidMotion.identity())
    return res


def run() -> str:
    lines = ["## Truncated pairs (issue 22)", "", __doc__.split("\n\n", 1)[1].strip(), ""]
    with tempfile.TemporaryDirectory(prefix="gcomreg-trunc-") as tmp:
        base = _base_checkout(Path(tmp))
        for size, reps in SIZES.items():
            d = Path(tmp) / f"n{size}"
            d.mkdir()
            res = _case(size, reps, base, d)
            rows = []
            for name, r in res.items():
                rows.append(
                    [
                        name,
                        summarize(r["rot"]).text(),
                        summarize(r["disp"]).text(),
                        f"{np.median(r['s']):.2f} ({min(r['s']):.2f}–{max(r['s']):.2f})",
                    ]
                )
            lines += [
                f"### {size}³ ({400 / size:g} mm voxels), axial field of view {AXIAL_FOV_MM:g} mm, {reps} replicates",
                "",
                md_table(["method", "rotation error (deg)", "mean displacement error (mm)", "time (s)"], rows),
                "",
            ]
            notes = []
            if "elastix" in res:
                e = np.asarray(res["elastix"]["disp"])
                ours = np.asarray(res["refine"]["disp"])
                pc = paired(ours, e)
                per_pair = ", ".join(f"{a / max(b, 1e-12):.2f}" for a, b in zip(ours, e, strict=True))
                t_ratio = np.median(res["refine"]["s"]) / np.median(res["elastix"]["s"])
                notes.append(
                    f"refine against elastix (mean displacement error, paired): ratio of means "
                    f"{ours.mean() / max(e.mean(), 1e-12):.2f}, per pair {per_pair}; refine lower in {pc.wins} of "
                    f"{pc.n} (Wilcoxon p = {pc.p_value:.2g}, smallest possible {pc.min_p:.2g}); time ratio refine / "
                    f"elastix (medians) {t_ratio:.2f}."
                )
            for name in ("gcom", "pa"):
                before = res.get(f"{name} (before)")
                if before is not None:
                    a, b = np.mean(res[name]["disp"]), np.mean(before["disp"])
                    ar, br = np.mean(res[name]["rot"]), np.mean(before["rot"])
                    notes.append(
                        f"{name}: bias cut {br / max(ar, 1e-12):.1f}× in rotation and {b / max(a, 1e-12):.1f}× in mean "
                        f"displacement against {BASE} (means over the replicates)."
                    )
            lines += [f"- {n}" for n in notes] + [""]
    return "\n".join(lines)
