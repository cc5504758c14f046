"""``gcomreg realign``: one μ-map for every pose — reconstruct ⇄ estimate until the motion settles."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import click

from gcomreg.cli import options
from gcomreg.cli.console import err_console, out_console, progress_bar
from gcomreg.cli.defaults import DEFAULT_ROUNDS, DEFAULT_START, DEFAULT_TOL_DEG, DEFAULT_TOL_MM, STARTS
from gcomreg.errors import InputError
from gcomreg.io.atomic import full_suffix, output_transaction

if TYPE_CHECKING:
    from gcomreg.estimate import EstimationSettings
    from gcomreg.estimate.realign import RealignRound
    from gcomreg.recon.osem import OsemSettings


def recon_paths(recon_dir: Path, projections: list[Path]) -> list[Path]:
    """Where ``--recon-dir`` writes each acquisition's reconstruction: ``DIR/<stem>.nii.gz``
    (``DIR/<k>_<stem>.nii.gz`` when two inputs share a stem; ``k`` from 0, the reference first)."""
    stems = [p.name[: len(p.name) - len(full_suffix(p))] or p.name for p in projections]
    if len(set(stems)) != len(stems):
        stems = [f"{k}_{s}" for k, s in enumerate(stems)]
    return [recon_dir / f"{s}.nii.gz" for s in stems]


@contextlib.contextmanager
def _named_by_path(moving: tuple[Path, ...]) -> Iterator[None]:
    """An input error of the core names "moving acquisition k"; the command names its file."""
    try:
        yield
    except InputError as exc:
        msg = str(exc)
        for k, p in enumerate(moving, start=1):
            msg = msg.replace(f"moving acquisition {k}:", f"{p}:")
        raise InputError(msg) from exc


def _round_line(r: RealignRound, tol_deg: float, tol_mm: float) -> str:
    if r.round == 0:
        if not r.rmsd:
            return "start: identity (the μ-map as given for every acquisition)"
        return (
            f"start: estimate from images without attenuation correction, "
            f"{r.max_change_deg:.2f}° / {r.max_change_mm:.2f} mm from the identity; {r.seconds:.1f} s"
        )
    ok = r.max_change_deg < tol_deg and r.max_change_mm < tol_mm
    rmsd = ", ".join(f"{v:.4g}" for v in r.rmsd)
    return (
        f"round {r.round}: change {r.max_change_deg:.3f}° / {r.max_change_mm:.3f} mm"
        f"{' (settled)' if ok else ''}; RMSD {rmsd}; {r.seconds:.1f} s"
    )


@click.command(short_help="One μ-map for all poses: reconstruct and estimate until the motion settles.")
@click.argument("reference", type=options.PATH)
@click.argument("moving", nargs=-1, required=True, type=options.PATH)
@options.mu_option(required=True, pose="in the REFERENCE acquisition's pose, for every acquisition")
@options.output_option(
    "Motion file (JSON, gcomreg-motion/1; one frame per moving acquisition, plus the "
    "'realign' history); '-' writes it to stdout."
)
@options.estimation_options(refine_default=True)
@options.setting(
    "--start",
    click.Choice(STARTS),
    DEFAULT_START,
    "First motion: nac estimates it from images without attenuation correction; "
    "identity starts from the μ-map as given (see docs/reconstruction.md for why nac).",
)
@options.setting(
    "--rounds", click.IntRange(min=1), DEFAULT_ROUNDS, "At most this many rounds of reconstruct + estimate."
)
@options.setting(
    "--tol-deg",
    click.FloatRange(min=0),
    DEFAULT_TOL_DEG,
    "Stop when no motion's rotation changed by this many degrees in a round ...",
)
@options.setting(
    "--tol-mm",
    click.FloatRange(min=0),
    DEFAULT_TOL_MM,
    "... and no motion moved the μ-map's voxels by this many mm on average.",
)
@options.recon_options(ac=False)
@options.path_option(
    "--recon-dir",
    "Keep the last round's reconstructions here (DIR/<stem>.nii.gz per acquisition); the motion file then names them.",
    kind=options.FOLDER,
)
@options.threads_option
@options.quiet_option
def realign_cmd(
    reference: Path,
    moving: tuple[Path, ...],
    mu_path: Path,
    output: Path,
    estimation: EstimationSettings,
    start: str,
    rounds: int,
    tol_deg: float,
    tol_mm: float,
    osem: OsemSettings,
    recon_dir: Path | None,
    threads: int | None,
    quiet: bool,
) -> None:
    """Motion of each MOVING acquisition relative to REFERENCE, with one μ-map (one CT).

    The μ-map is in the REFERENCE pose. Every round reconstructs each moving acquisition with
    the μ-map moved into its pose by its current motion estimate (trilinear), estimates the
    motion of that image against the reference image, and stops when no motion changed by more
    than --tol-deg and --tol-mm, or after --rounds. Projections: any format 'reconstruct' reads.
    Motions map reference points to moving points (world mm, RAS+). Refinement is on by default
    here, unlike 'estimate': GCOM alone is unstable in the loop.

    \b
    Examples:
      gcomreg realign proj1.nii.gz proj2.nii.gz --mu mu1.nii.gz -o motion.json
      gcomreg realign proj1.nii.gz proj2.nii.gz --mu mu1.nii.gz -o motion.json --method pa --no-refine
      gcomreg realign ref.dcm mov.dcm --mu ct_mu.nii.gz -o motion.json --recon-dir recon/
      gcomreg recon-mc mixed.nii.gz --schedule schedule.json --states-from motion.json --mu mu1.nii.gz -o mc.nii.gz
    """
    from gcomreg.cli.estimate import _table
    from gcomreg.cli.records import estimate_record
    from gcomreg.estimate.realign import realign
    from gcomreg.io.images import read_mu_map, read_projection_file, write_image
    from gcomreg.io.motionfile import MotionSet, write_motion_file

    kept = recon_paths(recon_dir, [reference, *moving]) if recon_dir is not None else []
    # every output is checked now and renamed into place together at the end (all or nothing)
    with output_transaction([output, *kept], folders=[recon_dir]):
        ref_data = read_projection_file(reference)
        mov_data = [read_projection_file(p) for p in moving]
        mu = read_mu_map(mu_path, ref_data.geometry).data
        console = err_console()

        def on_round(r: RealignRound) -> None:
            if not quiet:
                console.print(_round_line(r, tol_deg, tol_mm), markup=False)

        with progress_bar(enabled=not quiet) as bar, _named_by_path(moving):
            res = realign(
                ref_data,
                mov_data,
                mu_map_cm=mu,
                start=start,
                rounds=rounds,
                tol_deg=tol_deg,
                tol_mm=tol_mm,
                osem=osem,
                estimation=estimation,
                threads=threads,
                progress=bar,
                on_round=on_round,
            )
        ref_label, mov_labels = str(reference), [str(p) for p in moving]
        if kept:
            for path, rec in zip(kept, (res.reference, *res.moving), strict=True):
                write_image(path, rec.volume)
            ref_label, mov_labels = str(kept[0]), [str(p) for p in kept[1:]]
        records = [
            estimate_record(e, index=k, moving=label, extra={"projections": str(proj), **e.details()})
            for k, (label, proj, e) in enumerate(zip(mov_labels, moving, res.estimates, strict=True))
        ]
        history = res.history_json()
        history["reference_projections"] = str(reference)
        history["mu"] = str(mu_path)
        write_motion_file(output, MotionSet(frames=records, reference=ref_label, extra={"realign": history}))
    if not quiet:
        out = err_console() if str(output) == "-" else out_console()
        status = (
            f"settled after {res.n_rounds} round(s)"
            if res.converged
            else f"not settled after {res.n_rounds} round(s) (--rounds {rounds}); the last estimate is written"
        )
        out.print(f"realign: {status}, {res.seconds:.1f} s", markup=False)
        out.print(_table(list(zip(mov_labels, res.estimates, strict=True))))
