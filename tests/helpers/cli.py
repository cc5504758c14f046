"""Simulated acquisitions made with the CLI, shared by tests and benchmarks (which put tests/ on
``sys.path``): ``gcomreg simulate project`` of a phantom folder and the MCAT pair of
workflows/mcat_noise.yaml."""

from __future__ import annotations

from pathlib import Path

from gcomreg.cli.main import main

#: The orbit of workflows/mcat_noise.yaml: one head, 60 views over 180° from 225°.
MCAT_NOISE_ORBIT = ("--views", "60", "--arc-deg", "180", "--start-deg", "225")


def cli_ok(*args: object) -> None:
    """Run ``gcomreg ARGS`` in this process and require exit code 0."""
    assert main([str(a) for a in args]) == 0


def simulate_project(phantom_dir: Path, out: Path, *extra: object) -> Path:
    """``gcomreg simulate project`` of a ``simulate phantom`` folder (activity, μ-map and heart
    mask) to ``out``, quietly, with the ``extra`` options; returns ``out``."""
    ph = Path(phantom_dir)
    inputs = [ph / "activity.nii.gz", "--mu", ph / "mu.nii.gz", "--heart", ph / "heart.nii.gz"]
    cli_ok("simulate", "project", *inputs, *extra, "-o", out, "-q")
    return out


def mcat_pair(d: Path, *, size: int, seed: str, out: str = "p{c}.nii.gz", counts: str = "1M") -> None:
    """The MCAT pair of workflows/mcat_noise.yaml in ``d``: phantom configurations 1 and 2 in
    ``d/config{c}`` (made once) and their noisy projections ``d/out`` (1M counts in the heart by
    default); ``{c}`` in ``seed`` and ``out`` is the configuration."""
    for c in (1, 2):
        ph = d / f"config{c}"
        if not (ph / "mu.nii.gz").exists():
            cli_ok("simulate", "phantom", "mcat", "--size", size, "--position", c, "-o", ph, "-q")
        simulate_project(
            ph, d / out.format(c=c), *MCAT_NOISE_ORBIT, "--counts-heart", counts, "--seed", seed.format(c=c)
        )
