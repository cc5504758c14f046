"""``gcomreg simulate``: analytic phantoms and SPECT acquisitions, motion-free or motion-present.

Three commands, each load → pure core → save:

* ``simulate phantom NAME -o DIR`` — the phantom at one pose: activity, μ-map, labels, the
  heart's activity and the true motion (files in docs/formats.md, numbers in docs/phantoms.md).
* ``simulate project ACTIVITY --mu MU -o PROJ.nii.gz`` — projections of images (any source)
  for one motion state.
* ``simulate acquisition NAME -o PROJ.nii.gz`` — the phantom evaluated analytically at every
  motion state and acquired with a schedule (the paper's motion-present data), plus the
  schedule file that ``recon-mc`` reads and a tracker-like motion file.

The SPECT projector (``gcomreg.system.projector.SpectProjector``) is imported when a command
projects, so ``simulate phantom`` works without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gcomreg.cli import options
from gcomreg.cli.console import out_console, progress_bar
from gcomreg.cli.defaults import PHANTOM_NAMES
from gcomreg.errors import InputError
from gcomreg.io.atomic import check_writable, full_suffix, output_transaction

if TYPE_CHECKING:
    from gcomreg.simulate.acquisition import SimulatedAcquisition
    from gcomreg.simulate.phantoms import PhantomImages


#: ``-o/--output`` of the commands that write projections.
_projections_output = options.output_option(
    "Projections: .nii.gz (the .json sidecar is written beside it), .dcm (DICOM NM TOMO), "
    ".h00 (SIMIND-style Interfile, data in .a00) or .hs (STIR Interfile, data in .s).",
    kind=options.FILE,
)


def _check_projection_path(output: Path) -> None:
    from gcomreg.io.nifti import is_nifti_path

    if not (is_nifti_path(output) or output.suffix.lower() in (".dcm", ".h00", ".hs")):
        raise InputError(
            f"{output}: projections are written as .nii or .nii.gz (plus a .json sidecar), "
            "as DICOM NM TOMO (.dcm), or as Interfile (.h00: SIMIND-style, .hs: STIR)"
        )


def _beside(output: Path, suffix: str) -> Path:
    """``proj.nii.gz`` → ``proj<suffix>`` in the same folder."""
    return output.with_name(output.name[: len(output.name) - len(full_suffix(output))] + suffix)


# --------------------------------------------------------------------------- commands
@click.group(short_help="Simulate analytic phantoms and SPECT acquisitions.")
def simulate() -> None:
    """Analytic phantoms (mcat, anthropomorphic, gated) and SPECT projections.

    \b
    Examples:
      gcomreg simulate phantom mcat -o ph/
      gcomreg simulate phantom mcat --position 2 -o ph2/
      gcomreg simulate project ph/activity.nii.gz --mu ph/mu.nii.gz --heart ph/heart.nii.gz \\
          --counts-heart 1e6 --seed 1 -o config1.nii.gz
      gcomreg simulate acquisition mcat --counts-heart 1e6 --seed 1 -o mixed.nii.gz
    """


@simulate.command("phantom", short_help="Write a phantom's activity, μ-map, labels and true motion.")
@click.argument("name", type=click.Choice(PHANTOM_NAMES))
@options.output_option("Output folder (created if needed).", kind=options.FOLDER)
@options.phantom_grid_options
@options.pose_options
@options.format_option
@options.quiet_option
@options.overwrite_option
def phantom(
    name: str,
    output: Path,
    grid: options.PhantomGrid,
    pose: options.PoseOptions,
    image_format: str | None,
    quiet: bool,
    overwrite: bool,
) -> None:
    """Evaluate phantom NAME at one pose and write it to a folder.

    The motion (reference point x → moved point M·x, world mm RAS+) is applied to the
    analytic description, not by resampling. Writes activity.nii.gz, mu.nii.gz (cm⁻¹),
    labels.nii.gz + labels.json, heart.nii.gz (the heart's activity, for --counts-heart) and
    motion.json (the true motion, gcomreg-motion/1, method "truth").
    """
    from gcomreg.cli.records import truth_records
    from gcomreg.io.images import check_output, write_image
    from gcomreg.io.labels import LabelImage, write_labels
    from gcomreg.io.motionfile import MotionSet, write_motion_file
    from gcomreg.simulate.acquire import phantom_at_pose

    outdir = output
    grid.check(name)
    pose_name, motion = pose.resolve(name)
    ext = ".dcm" if image_format == "dicom" else ".nii.gz"
    files = [outdir / f"{stem}{ext}" for stem in ("activity", "mu", "heart")]
    check_writable(outdir, folder=True)
    for f in files:
        check_output(f, overwrite=overwrite)
    tx_files = [*files, outdir / "labels.nii.gz", outdir / "labels.json", outdir / "motion.json"]
    with output_transaction(tx_files):  # every file of the folder, or none
        with progress_bar(enabled=not quiet) as bar:
            at = phantom_at_pose(name, motion=motion, **grid.acquisition_kwargs(), progress=bar)
        ph = at.images
        labels = LabelImage(volume=ph.labels, table=tuple(ph.label_table()), metadata=at.describe(pose=pose_name))
        records = truth_records(
            [f"activity{ext}"], [motion], center_mm=at.reference_center_mm, extras=[{"pose": pose_name}]
        )
        truth = MotionSet(
            frames=records,
            reference=f"{name} phantom, reference pose",
            extra={"phantom": name, "cardiac_state": ph.cardiac_state},
        )
        dicom: dict[str, Any] = {"series_description": f"gcomreg {name} phantom", "overwrite": overwrite}
        for stem, image in (("activity", ph.activity), ("mu", ph.mu_map_cm), ("heart", at.heart)):
            write_image(outdir / f"{stem}{ext}", image, **(dicom if image_format == "dicom" else {}))
        write_labels(outdir / "labels.nii.gz", labels)
        write_motion_file(outdir / "motion.json", truth)
    if not quiet:
        _phantom_summary(name, ph, pose_name, outdir)


@simulate.command("project", short_help="Project activity images into SPECT projections.")
@click.argument("activity", type=options.FILE)
@options.mu_option(required=True, pose="the activity's grid")
@options.path_option(
    "--heart",
    "The heart's part of the activity (heart.nii.gz of 'simulate phantom'), for --counts-heart.",
    name="heart_path",
    kind=options.FILE,
)
@_projections_output
@options.acquisition_options("project", orbit_defaults=True)
def project(
    activity: Path,
    mu_path: Path,
    heart_path: Path | None,
    output: Path,
    acquire: options.AcquisitionOptions,
    quiet: bool,
    overwrite: bool,
) -> None:
    """Project ACTIVITY (one motion state) with attenuation from --mu.

    ACTIVITY must be on a SPECT image grid (n×n×m cubic voxels centred on the rotation axis,
    as 'gcomreg simulate phantom' writes): the detector has n×m bins of the voxel size.
    Counts: --counts-heart C (with --heart) or --counts-total C. --grid-oversample K > 1
    replicates ACTIVITY, --mu and --heart (voxel images, which cannot be evaluated again) onto a
    K-times finer grid (each voxel becomes K³ of its value), projects them with the ray-driven
    projector and bins them to the detector. For a phantom, 'simulate acquisition NAME
    --position P --grid-oversample K' evaluates it analytically on the finer grid instead.
    """
    from gcomreg.geometry import check_mu_map_units
    from gcomreg.io.images import check_output, read_volume, write_projection_file
    from gcomreg.simulate.acquire import acquire_images
    from gcomreg.volume import check_same_grid

    counts = acquire.counts
    if counts.counts_heart is None and counts.counts_total is None:
        raise click.UsageError("give the counts: --counts-heart C (with --heart) or --counts-total C")
    if counts.counts_heart is not None and heart_path is None:
        raise click.UsageError(
            "--counts-heart needs --heart HEART.nii.gz (the heart's activity, which "
            "'gcomreg simulate phantom' writes as heart.nii.gz)"
        )
    _check_projection_path(output)
    check_output(output, overwrite=overwrite)
    act, mu = read_volume(activity), read_volume(mu_path)
    check_same_grid(act, mu, what=f"activity {activity.name} and μ-map {mu_path.name}")
    heart = None
    if heart_path is not None:
        heart = read_volume(heart_path)
        check_same_grid(act, heart, what=f"activity {activity.name} and heart {heart_path.name}")
    check_mu_map_units(mu.data, what=str(mu_path))
    meta = {"activity": str(activity), "mu": str(mu_path), "heart": None if heart_path is None else str(heart_path)}
    with output_transaction([output, _beside(output, ".json")]):  # data and sidecar together
        with progress_bar(enabled=not quiet) as bar:
            sim = acquire_images(act, mu, heart=heart, **acquire.kwargs(), metadata=meta, progress=bar)
        write_projection_file(output, sim.projections, overwrite=overwrite)
    if not quiet:
        _summary(output, sim)


@simulate.command("acquisition", short_help="Simulate a (motion-present) acquisition of a phantom.")
@click.argument("name", type=click.Choice(PHANTOM_NAMES))
@_projections_output
@options.path_option(
    "--states",
    "Motion file whose frames are the motion states (reference → state) [default: the paper's states of the phantom].",
    name="states_path",
    kind=options.FILE,
)
@options.optional(
    "--position", click.IntRange(min=1), "Only the paper's K-th pose (a motion-free acquisition of that pose)."
)
@options.schedule_options
@options.phantom_grid_options
@options.path_option(
    "--schedule-out", "Schedule file (gcomreg-schedule/1) [default: OUTPUT stem + _schedule.json].", kind=options.FILE
)
@options.tracker_options
@options.acquisition_options("acquisition", orbit_defaults=False)
def acquisition(
    name: str,
    output: Path,
    states_path: Path | None,
    position: int | None,
    schedule: options.ScheduleOptions,
    grid: options.PhantomGrid,
    schedule_out: Path | None,
    tracker: options.TrackerOptions,
    acquire: options.AcquisitionOptions,
    quiet: bool,
    overwrite: bool,
) -> None:
    """Acquire phantom NAME while it moves between motion states.

    Each state is the phantom evaluated analytically at that pose (activity and μ-map move
    together); each view is Σ_s w_θs · projection of state s. Writes OUTPUT (+ .json), the
    schedule (for recon-mc) and a tracker-like motion file: frame k is state k relative to
    state 0 (the baseline), as a Polaris would report it. Counts default to 1e6 in the heart.

    Schedules (--schedule-kind): alternating, every state at every view (the paper's MCAT);
    periodic, state (step // P) mod n at time step step (anthropomorphic); step, state 0 until
    --step-at-views K1, state 1 until K2, ... (patient motion). --grid-oversample K > 1 evaluates
    the phantom analytically on a K-times finer grid (activity and μ-map, --voxel-subsamples
    sub-samples per fine voxel), projects it with the ray-driven projector and bins it to the
    detector: a forward model independent of the reconstruction's (docs/phantoms.md).

    \b
    Examples:
      gcomreg simulate acquisition mcat --seed 1 -o mcat_mixed.nii.gz
      gcomreg simulate acquisition mcat --position 2 --counts-heart 1e5 -o mcat_cfg2.nii.gz
      gcomreg simulate acquisition mcat --grid-oversample 2 --seed 1 -o mcat_mixed_k2.nii.gz
      gcomreg simulate acquisition anthropomorphic --scatter-model --tracker-jitter 0.1 0.1 \\
          -o anthro.nii.gz
      gcomreg simulate acquisition mcat --states moved.json --schedule-kind step --step-at-views 25 \\
          -o mcat_step.nii.gz
    """
    from gcomreg.cli.records import tracker_file
    from gcomreg.io.images import check_output, write_projection_file
    from gcomreg.io.motionfile import read_motion_file, write_motion_file
    from gcomreg.io.projections import write_schedule
    from gcomreg.simulate.acquire import acquire_phantom

    _check_projection_path(output)
    if states_path is not None and position is not None:
        raise click.UsageError("give --states or --position, not both")
    grid.check(name)
    states = None
    if states_path is not None:
        states = [(fr.moving or f"state{k}", fr.motion) for k, fr in enumerate(read_motion_file(states_path).frames)]
    elif position is not None:
        states = [options.paper_position(name, position)]
    schedule_args = schedule.kwargs(name)
    schedule_path = schedule_out or _beside(output, "_schedule.json")
    tracker_path = tracker.tracker_out or _beside(output, "_tracker.json")
    check_output(output, overwrite=overwrite)
    with output_transaction([output, _beside(output, ".json"), schedule_path, tracker_path]):  # all four, or none
        with progress_bar(enabled=not quiet) as bar:
            acq = acquire_phantom(
                name,
                states=states,
                **schedule_args,
                **grid.acquisition_kwargs(),
                **acquire.kwargs(),
                **tracker.kwargs(),
                progress=bar,
            )
        sim = acq.simulated
        sim.projections.metadata.update({"schedule_file": schedule_path.name, "tracker_file": tracker_path.name})
        write_projection_file(output, sim.projections, overwrite=overwrite)
        write_schedule(schedule_path, acq.schedule)
        write_motion_file(tracker_path, tracker_file(name, acq.tracker))
    if not quiet:
        _summary(output, sim)
        out_console().print(
            f"{len(acq.states)} state(s), {acq.schedule_kind} schedule: {schedule_path}; tracker: {tracker_path}",
            markup=False,
        )


def _phantom_summary(name: str, ph: PhantomImages, pose_name: str, outdir: Path) -> None:
    """What ``phantom`` wrote: the phantom, its pose, grid and activity unit, and the folder."""
    vox = float(ph.activity.spacing_mm[0])
    out_console().print(
        f"{name} phantom ({ph.cardiac_state or 'static'}, pose {pose_name}) on "
        f"{'×'.join(map(str, ph.activity.shape))} voxels of {vox:g} mm, activity in "
        f"{ph.activity_unit}: wrote activity, mu, heart, labels (+json), motion.json in {outdir}",
        markup=False,
    )


def _summary(output: Path, sim: SimulatedAcquisition) -> None:
    """What ``project``, ``acquisition`` and ``noise`` wrote: the detector, windows and counts."""
    g = sim.projections.geometry
    heart_txt = "" if sim.heart_counts is None else f", {sim.heart_counts:.4g} from the heart"
    seed_txt = "noise-free" if sim.seed is None else f"Poisson noise, seed {sim.seed}"
    out_console().print(
        f"Wrote {output} (+ sidecar): {g.n_views} views of {g.n_u}×{g.n_v} bins of {g.bin_mm:g} mm, "
        f"windows {', '.join(w.name for w in g.windows)}; expected photopeak counts {sim.total_counts:.4g}"
        f"{heart_txt}; {seed_txt}",
        markup=False,
    )


@simulate.command("noise", short_help="Poisson noise on noise-free simulated projections.")
@click.argument("projections", type=options.PATH)
@options.output_option("Noisy projections: .nii.gz (+ .json sidecar) or .dcm (DICOM NM TOMO).", kind=options.FILE)
@options.optional(
    "--counts-heart",
    options.Counts(),
    "Rescale to these expected primary counts from the heart first (1M, 0.5M, ...).",
)
@options.optional("--counts-total", options.Counts(), "Rescale to these expected photopeak counts first.")
@click.option("--seed", type=options.Seed(), required=True, help=options.SEED_HELP)
@options.quiet_option
def noise(
    projections: Path,
    output: Path,
    counts_heart: float | None,
    counts_total: float | None,
    seed: int,
    quiet: bool,
) -> None:
    """Draw Poisson noise on PROJECTIONS, the expectation 'simulate project|acquisition
    --noise-free' wrote, after rescaling every window to --counts-heart or --counts-total
    (default: the counts the file records).

    The same seed and counts give the same draw as simulating with noise directly (one draw per
    window, in window order), so one noise-free projection serves every noise replicate and
    count level of a study without projecting again.

    \b
    Example:
      gcomreg simulate project act.nii.gz --mu mu.nii.gz --heart heart.nii.gz \\
          --counts-heart 1M --noise-free -o nf.nii.gz
      gcomreg simulate noise nf.nii.gz --counts-heart 0.1M --seed 2006-r3 -o r3.nii.gz
    """
    from gcomreg.io.images import read_projection_file, write_projection_file
    from gcomreg.simulate.acquisition import add_poisson_noise

    options.check_counts(counts_heart, counts_total)
    _check_projection_path(output)
    data = read_projection_file(projections)
    sim = add_poisson_noise(data, counts_heart=counts_heart, counts_total=counts_total, seed=seed)
    sim.projections.metadata["noise_free_source"] = str(projections)
    write_projection_file(output, sim.projections)
    if not quiet:
        _summary(output, sim)


# the dynamic brain PET phantom (issue 23): its own module, heavy imports inside the command
from gcomreg.cli.simulate_pet import pet_brain  # noqa: E402

simulate.add_command(pet_brain)
