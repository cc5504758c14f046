"""``gcomreg estimate-projections``: step motion inside one acquisition, from its projections.

Load → :func:`gcomreg.estimate.projections.estimate_projection_motion` → save (the motion file, one
frame per state with frame 0 the identity, as the tracker file of ``simulate acquisition`` is
laid out; optionally the schedule with the estimated states).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gcomreg.cli import options
from gcomreg.cli.console import out_console, progress_bar
from gcomreg.errors import InputError

if TYPE_CHECKING:
    from gcomreg.io.motionfile import MotionSet
    from gcomreg.recon.osem import OsemSettings


def motion_set(result: object, *, source: str) -> MotionSet:
    """The motion file of a :class:`~gcomreg.estimate.projections.ProjectionMotionResult`."""
    import numpy as np

    from gcomreg.cli.records import state_records
    from gcomreg.estimate.projections import ProjectionMotionResult
    from gcomreg.io.motionfile import MotionSet

    assert isinstance(result, ProjectionMotionResult)
    sched = result.schedule
    labels = np.argmax(sched.weights, axis=1)
    fits = {s + 1: f for s, f in enumerate(result.fits)} if len(result.fits) == sched.n_states - 1 else {}
    extras: list[dict[str, Any]] = []
    for k in range(sched.n_states):
        extra: dict[str, Any] = {"views": int(np.sum(labels == k))}
        if k in fits:
            # Cramér–Rao lower bounds of the segment's fit with the reference image held fixed, not the
            # error's SD: the errors measured are 10–25x larger (docs/methods.md); named for what they are.
            extra["cramer_rao_sd_rotation_deg"] = list(fits[k].sd_rotation_deg)
            extra["cramer_rao_sd_translation_mm"] = list(fits[k].sd_translation_mm)
            extra["deviance_per_view"] = fits[k].deviance_per_view
        extras.append(extra)
    frames = state_records(sched.names, result.motions, method="projections", center_mm=result.center_mm, extras=extras)
    det = result.detection
    info: dict[str, object] = {
        "segments": "detected" if det is not None else "given",
        "step_at_views": [int(v) for v in np.flatnonzero(labels[1:] != labels[:-1]) + 1],
        "rounds": [
            {
                "round": r.round,
                "seconds_reference": r.seconds_reference,
                "seconds_fit": r.seconds_fit,
                "residual_mm": None if r.residual_mm != r.residual_mm else r.residual_mm,
                "detector_binning": r.binning,
                "merged_segments": list(r.merged),
                "matrices": [m.matrix.tolist() for m in r.motions],
            }
            for r in result.rounds
        ],
        "converged": result.converged,
        "seconds": result.seconds,
    }
    if det is not None:
        info["detection"] = {
            "step_at_time_steps": list(det.step_at),
            "ranges_95": [list(r) for r in det.ranges],
            "delta_chi2": list(det.chi2),
            "threshold_chi2": det.threshold,
            "shift_mm": list(det.shift_mm),
            "noise_inflation": det.noise_inflation,
        }
    return MotionSet(frames=frames, reference=sched.names[0], extra={"source": source, "estimate_projections": info})


@click.command(
    "estimate-projections",
    short_help="Motion inside one acquisition: find the steps, fit each segment's pose.",
)
@click.argument("projections", type=options.PATH)
@options.mu_option(required=False, pose="in the pose of the first segment [default: no attenuation]")
@options.output_option("Motion file (gcomreg-motion/1): one frame per state, frame 0 the identity.", kind=options.FILE)
@options.path_option(
    "--schedule",
    "Schedule (gcomreg-schedule/1) whose timing gives the segments (0/1 weights; its "
    "states are ignored) [default: detect the steps].",
    name="schedule_path",
    kind=options.FILE,
)
@options.path_option(
    "--schedule-out",
    "Write the schedule (segments and estimated states), ready for recon-mc --schedule.",
    kind=options.FILE,
)
@options.path_option(
    "--reference-image",
    "Starting reference image (first segment's pose) [default: the uncorrected OSEM].",
    kind=options.FILE,
)
@options.setting("--rounds", click.IntRange(min=1), 6, "Rounds of fit ⇄ motion-modelled OSEM.")
@options.setting(
    "--min-step-mm", click.FloatRange(min=0), 1.0, "Detection: smallest translation change reported as a step (mm)."
)
@options.renamed(
    "--min-segment",
    options.setting(
        "--min-segment-steps",
        click.IntRange(min=1),
        3,
        "Detection: shortest segment (time steps).",
        name="min_segment",
    ),
)
@options.recon_options(ac=False, scatter=False)
@options.threads_option
@options.quiet_option
@options.all_or_nothing("output", "schedule_out")  # both checked before the search, written together
def estimate_projections(
    projections: Path,
    mu_path: Path | None,
    output: Path,
    schedule_path: Path | None,
    schedule_out: Path | None,
    reference_image: Path | None,
    rounds: int,
    min_step_mm: float,
    min_segment: int,
    osem: OsemSettings,
    threads: int | None,
    quiet: bool,
) -> None:
    """Estimate the rigid motion of a patient who moved during the acquisition PROJECTIONS.

    The views split into segments (from --schedule, or detected from the projections' centres
    of mass); each segment's 6-parameter motion (relative to the first segment) is the one whose
    forward projection of the reference image, μ-map moved along, best explains the segment's
    counts (Poisson likelihood); the reference image is then reconstructed again modelling the
    motions (recon-mc), for --rounds rounds. The motion file has one frame per state (frame 0
    the identity), for 'recon-mc --schedule SCHEDULE --states-from MOTION.json'.

    \b
    Examples:
      gcomreg estimate-projections step.nii.gz --mu mu.nii.gz --schedule-out seg.json -o motion.json
      gcomreg estimate-projections step.nii.gz --mu mu.nii.gz --schedule step_schedule.json -o m.json
      gcomreg recon-mc step.nii.gz --schedule seg.json --states-from motion.json --mu mu.nii.gz -o mc.nii.gz
    """
    import numpy as np

    from gcomreg.estimate.projections import estimate_projection_motion, segments_from_schedule
    from gcomreg.io.images import read_mu_map, read_projection_file, read_volume
    from gcomreg.io.motionfile import write_motion_file
    from gcomreg.io.projections import read_schedule, write_schedule
    from gcomreg.volume import Volume, check_same_grid

    data = read_projection_file(projections)
    g = data.geometry
    mu = read_mu_map(mu_path, g).data if mu_path is not None else None
    labels = None
    names: tuple[str, ...] = ()
    if schedule_path is not None:
        sched = read_schedule(schedule_path)
        try:
            labels = segments_from_schedule(sched, g)
        except InputError as exc:
            raise InputError(f"{schedule_path}: {exc}") from exc
        names = sched.names
    ref = None
    if reference_image is not None:
        vol = read_volume(reference_image)
        check_same_grid(
            vol,
            Volume(np.zeros(g.image_shape, np.float32), g.image_affine()),
            what=f"reference image {reference_image.name} and the projections' image grid",
        )
        ref = vol.data
    console = out_console()

    def log(line: str) -> None:
        if not quiet:
            console.print(line, markup=False)

    with progress_bar(enabled=not quiet) as bar:
        result = estimate_projection_motion(
            data,
            mu_map_cm=mu,
            labels=labels,
            reference_image=ref,
            rounds=rounds,
            osem=osem,
            min_step_mm=min_step_mm,
            min_segment_steps=min_segment,
            names=names,
            progress=bar,
            log=log,
            threads=threads,
        )
    write_motion_file(output, motion_set(result, source=str(projections)))
    if schedule_out is not None:
        write_schedule(schedule_out, result.schedule)
    if not quiet:
        c = result.center_mm
        for k, m in enumerate(result.motions[1:], start=1):
            d = m.describe(c)
            console.print(
                f"state {k}: rotation {m.rotation_angle_deg:.2f}° (Euler "
                f"{', '.join(f'{v:+.2f}' for v in d['rotation_deg'])}), translation "  # type: ignore[union-attr]
                f"{', '.join(f'{v:+.2f}' for v in d['translation_mm'])} mm about the centre of mass",  # type: ignore[union-attr]
                markup=False,
            )
        console.print(f"{output}: {len(result.motions)} state(s); {result.seconds:.1f} s", markup=False)
