"""Speed at the paper's sizes (issue 24): set-up, OSEM at 64³ and 128³, recon-mc, memory, start-up, estimate.

Each figure is measured in child processes (a fresh interpreter each, so that import and set-up
costs are those a command pays, and peak memory is the child's own), in this checkout and, when
``GCOMREG_BENCH_BASE`` names another checkout with its own ``.venv`` (the commit before issue 24,
say), in that one too, alternating the two checkouts round by round; the ratios are taken per
round (``head / base`` in the same round), which keeps them meaningful when the machine's speed
drifts. The peers are in the same run: elastix here (the estimate rows), PyTomography in the
"Peers side by side" section.

Rows:

* set-up of the system model (rotations, collimator kernels, attenuation factors of all views) at
  64³ and 128³ × 60 views: the first projector of a process (uncached), a second one of the same
  geometry and μ-map (cached), and one of the same geometry with another μ-map (a round of
  ``realign``: rotations and kernels cached, factors computed);
* one OSEM iteration (60 views over 180°, 10 subsets, attenuation and collimator response) at 64³
  and 128³, and its cost per voxel-view (s / (n³ · views)), 128³ against 64³;
* recon-mc with both states moved (3-D Gaussian interpolation, both states at every view with
  weight 0.5) against plain OSEM, per iteration, at 64³ and 128³;
* peak memory (the child's maximum resident set) of a 128³ reconstruction with attenuation
  (set-up and one iteration) and of a 128³ recon-mc with both states moved;
* start-up: ``gcomreg --help``, every ``gcomreg CMD --help`` and ``gcomreg --version``, against the
  interpreter's own start-up (``python -c pass``);
* ``gcomreg estimate`` (GCOM; GCOM with ``--refine``) at 128³, the whole command, against elastix's
  rigid registration of the same pair (the motion estimation section's pair and parameters).

Standalone: ``python benchmarks/bench_speed.py [--base CHECKOUT] [--rounds N]`` prints the section.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from timing import md_table

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

#: Goals of issue 24 (s; MB; ratios).
GOALS = {
    "setup_cached": 1.0,
    "setup_uncached": 3.0,
    "iter128": 1.3,
    "per_voxel_view": 1.2,
    "memory_mb": 1536.0,
    "mc_ratio": 2.0,
    "startup": 0.25,
    "gcom_cmd": 1.0,
    "refine_vs_elastix": 0.5,
}

_CHILD_SYSTEM = r"""
import json, resource, statistics, sys, time, warnings
tree, what = sys.argv[1], sys.argv[2]
sys.path.insert(0, tree + "/benchmarks")
warnings.simplefilter("ignore")
import numpy as np
import bench_projector as bp
from gcomreg.motion import RigidMotion
from gcomreg.system.projector import SpectProjector
from gcomreg.recon.osem import MotionModelledSystem, osem
from gcomreg.schedule import alternating

MOVED = (RigidMotion.from_euler((-2.0, 1.0, -4.0), translation_mm=(-6.0, 3.0, -2.0)),
         RigidMotion.from_euler((2.0, -3.0, 6.0), translation_mm=(8.0, -5.0, 4.0)))
out = {}


def projector(n, mu):
    g = bp.geometry(n, 60, 180.0)
    t0 = time.perf_counter()
    p = SpectProjector(g, mu_map_cm=mu)
    p.precompute()
    return p, time.perf_counter() - t0


if what == "setup":
    n = int(sys.argv[3])
    g = bp.geometry(n, 60, 180.0)
    act, mu = bp.phantom(g)
    _, out["uncached"] = projector(n, mu)
    _, out["cached"] = projector(n, mu.copy())
    _, out["new_mu"] = projector(n, (mu * np.float32(0.9)).astype(np.float32))
elif what == "osem":
    n, iters = int(sys.argv[3]), int(sys.argv[4])
    g = bp.geometry(n, 60, 180.0)
    act, mu = bp.phantom(g)
    p, _ = projector(n, mu)
    y = p.forward(act)
    res = osem(y, p, iterations=iters, subsets=10)
    out["iter"] = statistics.median(res.seconds_per_iteration)
    if len(sys.argv) > 5:  # recon-mc, both states moved, in the same process
        t0 = time.perf_counter()
        system = MotionModelledSystem(p, alternating(MOVED, n_views=60), interp="gaussian")
        out["mc_setup"] = time.perf_counter() - t0
        res = osem(y, system, iterations=iters, subsets=10)
        out["mc_iter"] = statistics.median(res.seconds_per_iteration)
elif what == "memory":
    n = int(sys.argv[3])
    g = bp.geometry(n, 60, 180.0)
    act, mu = bp.phantom(g)
    p, _ = projector(n, mu)
    y = p.forward(act)
    if sys.argv[4] == "mc":
        p = MotionModelledSystem(p, alternating(MOVED, n_views=60), interp="gaussian")
    osem(y, p, iterations=1, subsets=10)
out["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps(out))
"""


def tree_python(tree: Path) -> Path:
    return tree / ".venv" / "bin" / "python"


def child(tree: Path, *args: str) -> dict[str, float]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run(
        [str(tree_python(tree)), "-c", _CHILD_SYSTEM, str(tree), *args],
        capture_output=True,
        text=True,
        cwd=tree,
        env=env,
    )
    if run.returncode:
        raise RuntimeError(f"{tree}: {' '.join(args)} failed: {run.stderr.strip()[-800:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def timed(cmd: list[str], *, cwd: Path | None = None) -> float:
    t0 = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    dt = time.perf_counter() - t0
    if run.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed: {run.stderr.strip()[-800:]}")
    return dt


def command_names(tree: Path) -> list[str]:
    code = "from gcomreg.cli.main import COMMANDS; print(' '.join(sorted(COMMANDS)))"
    run = subprocess.run([str(tree_python(tree)), "-c", code], capture_output=True, text=True, check=True)
    return run.stdout.split()


# ---------------------------------------------------------------------- measurements
def measure_system(trees: dict[str, Path], rounds: int) -> dict[str, dict[str, list[float]]]:
    """Per tree, per key: one value per round."""
    res: dict[str, dict[str, list[float]]] = {k: {} for k in trees}
    jobs: list[tuple[str, tuple[str, ...]]] = [
        ("setup64", ("setup", "64")),
        ("setup128", ("setup", "128")),
        ("osem64", ("osem", "64", "3", "mc")),
        ("osem128", ("osem", "128", "2", "mc")),
        ("mem128", ("memory", "128", "plain")),
        ("mem128mc", ("memory", "128", "mc")),
    ]
    for r in range(rounds):
        order = list(trees) if r % 2 == 0 else list(trees)[::-1]
        for key, args in jobs:
            for name in order:
                got = child(trees[name], *args)
                print(f"[speed] round {r + 1} {name} {key}: {got}", file=sys.stderr, flush=True)
                for k, v in got.items():
                    res[name].setdefault(f"{key}.{k}", []).append(v)
                res[name].setdefault(f"{key}.load", []).append(os.getloadavg()[0])
    return res


def measure_startup(trees: dict[str, Path], repeat: int) -> dict[str, dict[str, list[float]]]:
    names = command_names(next(iter(trees.values())))
    lines = [["--help"], ["--version"], *[[n, "--help"] for n in names]]
    res: dict[str, dict[str, list[float]]] = {k: {} for k in trees}
    res["python"] = {}
    for r in range(repeat):
        order = list(trees) if r % 2 == 0 else list(trees)[::-1]
        for name in order:
            exe = trees[name] / ".venv" / "bin" / "gcomreg"
            for line in lines:
                res[name].setdefault(" ".join(line), []).append(timed([str(exe), *line]))
        res["python"].setdefault("python -c pass", []).append(timed([sys.executable, "-c", "pass"]))
    return res


def measure_estimate(trees: dict[str, Path], repeat: int) -> tuple[dict[str, dict[str, list[float]]], dict[str, Any]]:
    """Whole ``gcomreg estimate`` commands and elastix on bench_estimate's 128³ pair."""
    import bench_estimate as be

    from gcomreg.io.motionfile import read_motion_file
    from gcomreg.io.nifti import write_nifti
    from gcomreg.metrics import motion_error

    ref, mov, obj = be.make_pair()
    res: dict[str, dict[str, list[float]]] = {k: {} for k in trees}
    res["elastix"] = {}
    errors: dict[str, Any] = {}

    def err(m: Any) -> tuple[float, float]:
        e = motion_error(m, be.TRUTH, points_mm=obj, center_mm=obj.mean(axis=0))
        return e.rotation_error_deg, e.mean_displacement_error_mm

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_nifti(d / "ref.nii.gz", ref)
        write_nifti(d / "mov.nii.gz", mov)
        (d / "p.txt").write_text(be.ELASTIX_PARAMS)
        (d / "ex").mkdir()
        elastix = shutil.which("elastix")
        for r in range(repeat):
            order = list(trees) if r % 2 == 0 else list(trees)[::-1]
            for name in order:
                exe = trees[name] / ".venv" / "bin" / "gcomreg"
                for key, flag in (("gcom", "--no-refine"), ("refine", "--refine")):
                    out = d / f"{name}_{key}.json"
                    cmd = [str(exe), "estimate", str(d / "ref.nii.gz"), str(d / "mov.nii.gz"), "-o", str(out)]
                    res[name].setdefault(key, []).append(timed([*cmd, "--method", "gcom", flag, "--quiet"]))
                    errors[f"{name}.{key}"] = err(read_motion_file(out).frames[0].motion)
            if elastix:
                ecmd = [elastix, "-f", str(d / "ref.nii.gz"), "-m", str(d / "mov.nii.gz"), "-p", str(d / "p.txt")]
                res["elastix"].setdefault("rigid", []).append(timed([*ecmd, "-out", str(d / "ex"), "-threads", "2"]))
                errors["elastix"] = err(be.elastix_motion(d / "ex"))
    return res, errors


# ---------------------------------------------------------------------- report
def _med(xs: list[float]) -> float:
    return statistics.median(xs)


def _rng(xs: list[float], fmt: str = ".3g") -> str:
    return f"{_med(xs):{fmt}} ({min(xs):{fmt}}–{max(xs):{fmt}})"


def _ratio(head: list[float], base: list[float]) -> str:
    q = [h / b for h, b in zip(head, base, strict=False)]
    faster = sum(x < 1 for x in q)
    return f"{_med(q):.2f} ({min(q):.2f}–{max(q):.2f}); head faster in {faster} of {len(q)}"


def report(
    sysres: dict[str, dict[str, list[float]]],
    startup: dict[str, dict[str, list[float]]],
    est: dict[str, dict[str, list[float]]],
    errors: dict[str, Any],
    *,
    rounds: int,
    base: Path | None,
) -> str:
    has_base = base is not None
    head = sysres["head"]
    cols = ["what", "head (s): median (range)"] + (["base (s)", "head/base per round"] if has_base else []) + ["goal"]

    def row(label: str, key: str, goal: str, src: dict[str, dict[str, list[float]]] = sysres) -> list[Any]:
        h = src["head"][key]
        r: list[Any] = [label, _rng(h)]
        if has_base:
            b = src["base"][key]
            r += [_rng(b), _ratio(h, b)]
        return [*r, goal]

    setup_rows = [
        row("set-up 64³ × 60 views, uncached (first projector of the process)", "setup64.uncached", ""),
        row("set-up 64³ × 60 views, cached (same geometry and μ-map)", "setup64.cached", ""),
        row("set-up 128³ × 60 views, uncached", "setup128.uncached", f"≤ {GOALS['setup_uncached']:g} s"),
        row("set-up 128³ × 60 views, cached", "setup128.cached", f"≤ {GOALS['setup_cached']:g} s"),
        row("set-up 128³ × 60 views, cached geometry, new μ-map (a realign round)", "setup128.new_mu", ""),
    ]
    osem_rows = [
        row("OSEM iteration 64³ × 60 views, 10 subsets", "osem64.iter", ""),
        row("OSEM iteration 128³ × 60 views, 10 subsets", "osem128.iter", f"≤ {GOALS['iter128']:g} s"),
    ]

    def per_vv(tree: str) -> list[float]:
        s = sysres[tree]
        return [(a / 128**3) / (b / 64**3) for a, b in zip(s["osem128.iter"], s["osem64.iter"], strict=True)]

    vv = f"{_rng(per_vv('head'), '.2f')}" + (f"; base {_rng(per_vv('base'), '.2f')}" if has_base else "")

    def mc_ratio(tree: str, n: int) -> list[float]:
        s = sysres[tree]
        return [m / p for m, p in zip(s[f"osem{n}.mc_iter"], s[f"osem{n}.iter"], strict=True)]

    mc_rows = []
    for n in (64, 128):
        r = [
            f"{n}³ × 60 views, 10 subsets",
            _rng(head[f"osem{n}.iter"]),
            _rng(head[f"osem{n}.mc_iter"]),
            _rng(mc_ratio("head", n), ".2f"),
            _rng(head[f"osem{n}.mc_setup"]),
        ]
        if has_base:
            r += [_rng(mc_ratio("base", n), ".2f"), _rng(sysres["base"][f"osem{n}.mc_setup"])]
        mc_rows.append([*r, f"≤ {GOALS['mc_ratio']:g}x"])
    mc_cols = ["grid", "plain (s/iter)", "recon-mc both moved (s/iter)", "ratio", "recon-mc set-up (s)"]
    mc_cols += (["base ratio", "base set-up (s)"] if has_base else []) + ["goal"]

    mem_rows = []
    for label, key in (
        ("reconstruct 128³ (set-up + 1 iteration)", "mem128"),
        ("recon-mc 128³, both moved", "mem128mc"),
    ):
        r = [label, _rng(sysres["head"][f"{key}.maxrss_mb"], ".0f")]
        if has_base:
            r.append(_rng(sysres["base"][f"{key}.maxrss_mb"], ".0f"))
        mem_rows.append([*r, f"≤ {GOALS['memory_mb']:.0f} MB" if key == "mem128" else ""])
    mem_cols = ["process", "head peak RSS (MB)"] + (["base peak RSS (MB)"] if has_base else []) + ["goal"]

    st_rows = [
        row(f"`gcomreg {k}`", k, f"≤ {GOALS['startup']:g} s" if "help" in k else "", startup) for k in startup["head"]
    ]
    st_floor = _rng(startup["python"]["python -c pass"])

    est_rows = []
    for key, label, goal in (
        ("gcom", "`gcomreg estimate --method gcom` (whole command)", f"≤ {GOALS['gcom_cmd']:g} s"),
        ("refine", "`gcomreg estimate --method gcom --refine` (whole command)", ""),
    ):
        r = row(label, key, goal, est)
        e = errors.get(f"head.{key}")
        est_rows.append([*r[:-1], f"{e[0]:.3f} / {e[1]:.3f}" if e else "-", r[-1]])
    if est.get("elastix", {}).get("rigid"):
        el = est["elastix"]["rigid"]
        e = errors["elastix"]
        q = [h / x for h, x in zip(est["head"]["refine"], el, strict=False)]
        est_rows.append(
            ["elastix rigid (the motion estimation section's parameters)", _rng(el)]
            + (["", ""] if has_base else [])
            + [f"{e[0]:.3f} / {e[1]:.3f}", ""]
        )
        refine_vs = f"{_med(q):.2f} ({min(q):.2f}–{max(q):.2f})"
    else:
        refine_vs = "- (elastix not installed: scripts/install-system-tools.sh --bench)"
    est_cols = [*cols[:-1], "rot. err. (deg) / mean displ. err. (mm)", "goal"]

    loads = [x for t in sysres.values() for k, v in t.items() if k.endswith(".load") for x in v]
    base_txt = (
        f"Base: `{base}` (its own `.venv`), alternated with this checkout round by round; "
        "head/base: median (range) of the per-round ratios."
        if has_base
        else "No base checkout given (`GCOMREG_BENCH_BASE=/path/to/checkout` adds one, measured alternately)."
    )
    return "\n".join(
        [
            "## Speed at the paper's sizes (issue 24)",
            "",
            "Geometry and phantom of the projector section (radius 250 mm, 409.6 mm field of view, 60 views over "
            "180°, attenuation and collimator response), every figure from child processes "
            f"(a fresh interpreter each), {rounds} round(s). {base_txt}",
            "",
            "### Set-up of the system model",
            "",
            md_table(cols, setup_rows),
            "",
            "### OSEM",
            "",
            md_table(cols, osem_rows),
            "",
            f"Cost per voxel-view, 128³ against 64³ (per round): {vv}; goal ≤ {GOALS['per_voxel_view']:g}. "
            'Against PyTomography: the "Peers side by side" section of this run.',
            "",
            "### recon-mc, both states moved, against plain OSEM (same process)",
            "",
            md_table(mc_cols, mc_rows),
            "",
            "### Peak memory",
            "",
            md_table(mem_cols, mem_rows),
            "",
            "### Start-up of the command line",
            "",
            md_table(cols, st_rows),
            "",
            f"The interpreter alone (`python -c pass`): {st_floor} s.",
            "",
            "### Motion estimation commands at 128³ against elastix",
            "",
            md_table(est_cols, est_rows),
            "",
            f"`--refine` against elastix, per round: {refine_vs} (goal ≤ {GOALS['refine_vs_elastix']:g} at no more "
            "than elastix's error).",
            "",
            f"1-minute load average during the rounds: {min(loads):.1f}–{max(loads):.1f} (2 cores: a quiet machine is "
            "below 1; timings on a loaded machine are inflated).",
        ]
    )


def run(base: Path | None = None, rounds: int | None = None) -> str:
    env_base = os.environ.get("GCOMREG_BENCH_BASE")
    base = base if base is not None else (Path(env_base).resolve() if env_base else None)
    rounds = rounds if rounds is not None else int(os.environ.get("GCOMREG_BENCH_ROUNDS", "2"))
    trees = {"head": REPO}
    if base is not None:
        if not tree_python(base).exists():
            raise SystemExit(f"GCOMREG_BENCH_BASE: {base} has no .venv (make -C {base} .venv/.installed-base)")
        trees["base"] = base
    sysres = measure_system(trees, rounds)
    startup = measure_startup(trees, max(3, 2 * rounds + 1))
    est, errors = measure_estimate(trees, max(2, rounds))
    return report(sysres, startup, est, errors, rounds=rounds, base=base)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", type=Path, help="a checkout with its own .venv to compare against")
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()
    print(run(a.base.resolve() if a.base else None, a.rounds))
