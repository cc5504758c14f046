"""Peers measured side by side, in the same run on the same data: gcomreg vs PyTomography (OSEM
with attenuation and the same Gaussian collimator model) and vs elastix (rigid registration).

PyTomography runs in its own environment, ``.venv-peers`` (``make peers``: ``pip install
torch==2.13.0 pytomography``, the CPU build of torch), through ``benchmarks/peers/
pytomography_bench.py``; this module hands it the phantom, μ-map, geometry, collimator model and
gcomreg's noise-free projections in PyTomography's axes (object axes L, P, S, i.e. gcomreg's
x and y reversed; view angle the same; projection bins r = −u; see docs/formats.md) and reads back
its timings and its own noise-free projections. Where a peer is missing the section says so.

Measured: one OSEM iteration (60 views over 360°, 10 subsets, both reconstructing gcomreg's
noise-free projections from a uniform start) at 64³ and 128³; the relative L2 distance
``‖p_PyTomography − p_gcomreg‖ / ‖p_gcomreg‖`` between the two projectors' noise-free projections
of the same phantom; and, for elastix, ``gcomreg estimate`` vs ``elastix`` (rigid) on the
estimate benchmark's 128³ pair (the figures are in that section; this one records the version).
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_projector import geometry, phantom
from timing import md_table

from gcomreg._helpers import default_threads
from gcomreg.geometry import AcquisitionGeometry
from gcomreg.recon.osem import osem
from gcomreg.system.projector import SpectProjector

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
WORKER = HERE / "peers" / "pytomography_bench.py"
N_VIEWS, ARC_DEG, SUBSETS = 60, 360.0, 10
ITERATIONS = {64: 3, 128: 2}  # PyTomography needs minutes per iteration at 128³ on 2 cores
FWHM_TO_SIGMA = 1.0 / (2.0 * np.sqrt(2.0 * np.log(2.0)))


def peers_python() -> Path | None:
    """The peers environment's Python if PyTomography imports there (``PEERS_PYTHON`` overrides)."""
    cand = Path(os.environ.get("PEERS_PYTHON", REPO / ".venv-peers" / "bin" / "python"))
    if not cand.exists():
        return None
    ok = subprocess.run([str(cand), "-c", "import pytomography, torch"], capture_output=True)
    return cand if ok.returncode == 0 else None


def to_pytomography_object(x: np.ndarray) -> np.ndarray:
    """gcomreg image (x = R, y = A, z = S) → PyTomography object (L, P, S)."""
    return np.ascontiguousarray(x[::-1, ::-1, :], dtype=np.float32)


def to_pytomography_projections(p: np.ndarray) -> np.ndarray:
    """gcomreg (view, u, v) → PyTomography (view, r, z) with r = −u."""
    return np.ascontiguousarray(p[:, ::-1, :], dtype=np.float32)


def run_case(n: int, py: Path | None) -> dict[str, object]:
    g: AcquisitionGeometry = geometry(n, N_VIEWS, ARC_DEG)
    act, mu = phantom(g)
    proj = SpectProjector(g, mu_map_cm=mu)
    proj.precompute()
    y = proj.forward(act)
    t0 = time.perf_counter()
    proj.forward(act)
    t_fwd = time.perf_counter() - t0
    res = osem(y, proj, iterations=ITERATIONS[n], subsets=SUBSETS)
    ours = {"forward_s": t_fwd, "iter_s": res.seconds_per_iteration}
    out: dict[str, object] = {"n": n, "gcomreg": ours}
    if py is None:
        return out
    c = g.collimator
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        np.savez(
            d / "in.npz",
            activity=to_pytomography_object(act),
            mu_cm=to_pytomography_object(mu),
            angles_deg=np.asarray(g.angles_deg),
            radii_cm=np.asarray(g.radius_mm) / 10.0,
            dx_cm=g.bin_mm / 10.0,
            psf_a=c.fwhm_slope * FWHM_TO_SIGMA,
            psf_b=c.fwhm_at_face_mm / 10.0 * FWHM_TO_SIGMA,
            projections=to_pytomography_projections(y),
            n_subsets=SUBSETS,
            n_iters=ITERATIONS[n],
            threads=default_threads(),
        )
        t0 = time.perf_counter()
        code, stderr, maxrss_mb = run_measured([str(py), str(WORKER), str(d / "in.npz"), str(d / "out")], d)
        wall = time.perf_counter() - t0
        if code != 0:
            out["error"] = (stderr.strip().splitlines() or ["failed"])[-1]
            return out
        peer = json.loads((d / "out.json").read_text())
        theirs = np.load(d / "out_forward.npy")
    ref = to_pytomography_projections(y)
    peer["rel_l2"] = float(np.linalg.norm(theirs - ref) / np.linalg.norm(ref))
    peer["counts_ratio"] = float(theirs.sum() / ref.sum())
    peer["wall_s"] = wall
    peer["maxrss_mb"] = maxrss_mb
    out["pytomography"] = peer
    return out


def run_measured(cmd: list[str], workdir: Path) -> tuple[int, str, float]:
    """Run ``cmd``; its exit status, its stderr and its peak resident memory (MB, the kernel's
    accounting of the finished child, from ``wait4``)."""
    err_path = workdir / "stderr.txt"
    with open(workdir / "stdout.txt", "wb") as out, open(err_path, "wb") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, err_path.read_text(errors="replace"), usage.ru_maxrss / 1024.0


def _iter(ts: list[float]) -> str:
    """Median of iterations 2.. (the first includes each library's set-up), and the first."""
    later = ts[1:] or ts
    return f"{statistics.median(later):.2f} (first {ts[0]:.2f})"


def elastix_version() -> str:
    exe = shutil.which("elastix")
    if exe is None:
        return "elastix not installed (scripts/install-system-tools.sh installs Debian's elastix)"
    run = subprocess.run([exe, "--version"], capture_output=True, text=True)
    return (run.stdout.strip() or run.stderr.strip() or "elastix (version unknown)").splitlines()[0]


def run() -> str:
    py = peers_python()
    load = os.getloadavg()
    cases = [run_case(n, py) for n in (64, 128)]
    rows = []
    versions = "PyTomography: not available (build `.venv-peers` with `make peers`; skipped)"
    for case in cases:
        n = case["n"]
        ours = case["gcomreg"]
        assert isinstance(ours, dict)
        peer = case.get("pytomography")
        if isinstance(peer, dict):
            versions = (
                f"PyTomography {peer['pytomography']}, torch {peer['torch']} ({peer['threads']} threads); "
                f"gcomreg threads {default_threads()}"
            )
            rows.append(
                [
                    f"{n}³ × {N_VIEWS} views",
                    _iter(ours["iter_s"]),
                    _iter(peer["osem_iteration_s"]),
                    f"{statistics.median(peer['osem_iteration_s'][1:] or peer['osem_iteration_s']) / statistics.median(ours['iter_s'][1:] or ours['iter_s']):.1f}x",  # noqa: E501
                    f"{ours['forward_s']:.2f} / {peer['forward_s']:.2f}",
                    f"{100 * peer['rel_l2']:.2f} %",
                    f"{peer['counts_ratio']:.4f}",
                    f"{peer['maxrss_mb']:.0f}",
                ]
            )
        else:
            why = case.get("error", "not available")
            rows.append(
                [
                    f"{n}³ × {N_VIEWS} views",
                    _iter(ours["iter_s"]),
                    f"- ({why})",
                    "-",
                    f"{ours['forward_s']:.2f} / -",
                    "-",
                    "-",
                    "-",
                ]
            )
    text = [
        "## Peers side by side (issue 15)",
        "",
        f"Same run, same data: the projector benchmark's phantom (water ellipsoid, μ = 0.15 cm⁻¹, with a hot "
        f"ellipsoid), {N_VIEWS} views over {ARC_DEG:g}°, radius 250 mm, 409.6 mm field of view, attenuation and "
        f"the Gaussian collimator response FWHM(d) = 4.0 mm + 0.035·d given to both (PyTomography: "
        f"σ(d) = a·d + b). OSEM: {SUBSETS} subsets, {ITERATIONS[64]} iterations at 64³ and {ITERATIONS[128]} at "
        "128³, from a uniform image on gcomreg's noise-free projections; seconds per iteration: median of the "
        "iterations after the first, the first in brackets (it includes set-up). Rel. L2: the two projectors' "
        "noise-free projections of the same phantom, "
        "‖p_PyTomography − p_gcomreg‖ / ‖p_gcomreg‖, after mapping the axes and angles (docs/formats.md).",
        "",
        md_table(
            [
                "size",
                "gcomreg OSEM iter. (s)",
                "PyTomography OSEM iter. (s)",
                "ratio",
                "forward gcomreg / PyTomography (s)",
                "rel. L2 of projections",
                "counts ratio",
                "PyTomography peak RSS (MB)",
            ],
            rows,
        ),
        "",
        f"Versions: {versions}; {elastix_version()} (its rigid registration against `gcomreg estimate` is timed "
        "in the motion estimation section of the same run). Load average at the start of this section "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min): timings on a loaded machine are inflated.",
        "",
        "PyTomography runs through `benchmarks/peers/pytomography_bench.py` in `.venv-peers` "
        "(`PEERS_PYTHON=...` points elsewhere); its peak resident memory is the worker process's own "
        "(gcomreg's is in the \"Speed at the paper's sizes\" section).",
    ]
    return "\n".join(text)
