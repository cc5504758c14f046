"""``gcomreg convert``: images, projections and motions between NIfTI/JSON, DICOM and Interfile."""

from __future__ import annotations

from pathlib import Path

import click

from gcomreg.cli import options
from gcomreg.cli.console import err_console
from gcomreg.errors import InputError
from gcomreg.io.atomic import output_transaction


@click.command(short_help="Convert images, projections and motions between NIfTI/JSON, DICOM and Interfile.")
@click.argument("input_path", metavar="INPUT", type=options.PATH)
@click.argument("output", type=options.PATH)
@options.image_output_options
@options.setting(
    "--modality",
    click.Choice(["NM", "PT"]),
    "NM",
    "DICOM image output: NM (NM Image Storage, one multi-frame file per volume) "
    "or PT (PET Image Storage, one file per slice, into a folder).",
)
@click.option("--series-description", default=None, help="Series Description of DICOM output.")
@click.option(
    "--radius-mm",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Radius of rotation (mm) for NM TOMO input that lacks Radial Position.",
)
@options.path_option(
    "--reference", "Motion → registration: the reference DICOM series (default: the motion file's 'reference')."
)
@options.path_option(
    "--moving",
    "Motion → registration: the moving DICOM series, one per motion frame "
    "(default: the motion file's 'moving'; PATH#K selects volume K).",
    multiple=True,
)
@options.quiet_option
def convert(
    input_path: Path,
    output: Path,
    image_out: options.ImageOutput,
    modality: str,
    series_description: str | None,
    radius_mm: float | None,
    reference: Path | None,
    moving: tuple[Path, ...],
    quiet: bool,
) -> None:
    """Convert INPUT to OUTPUT; the formats follow from the paths.

    \b
    Images:       .nii/.nii.gz  <->  .dcm file or folder (NM RECON TOMO; --modality PT: PET)
                  <->  .hv + .v (STIR Interfile); .hct (SIMIND density map) in
    Projections:  .nii.gz + .json sidecar  <->  .dcm (NM TOMO)
                  <->  .h00 + .a00 (SIMIND-style Interfile)  <->  .hs + .s (STIR)
    Motions:      motion .json (gcomreg-motion/1)  <->  .dcm (Spatial Registration)

    DICOM input is a file or a folder holding one series (CT, MR, NM, PT slices; NM
    multi-frame; enhanced multi-frame; RT Dose). A folder OUTPUT (a path without suffix)
    receives one file per volume. Counts are stored as 16-bit integers with one Rescale
    Slope per file (error at most slope/2).

    \b
    Examples:
      gcomreg convert recon.nii.gz recon.dcm --like ct_series/
      gcomreg convert ct_series/ ct.nii.gz
      gcomreg convert pet.nii.gz pet_dicom/ --modality PT
      gcomreg convert proj.nii.gz proj.dcm && gcomreg convert proj.dcm proj2.nii.gz
      gcomreg convert motion.json registration.dcm
    """
    from gcomreg.io.dicom import (
        motions_from_registration,
        read_dicom_registration,
        registration_from_motions,
        write_dicom_registration,
    )
    from gcomreg.io.images import (
        check_output,
        data_kind,
        read_projection_file,
        read_series,
        write_image,
        write_projection_file,
    )
    from gcomreg.io.motionfile import read_motion_file, write_motion_file

    kind = data_kind(input_path)
    check_output(output, image_format=image_out.image_format, overwrite=image_out.overwrite)
    with output_transaction():  # projections: the data file and its sidecar, both or neither
        write_opts = image_out.write_options()
        image_format = write_opts.pop("image_format")
        if series_description is not None:
            write_opts["series_description"] = series_description
        if modality != "NM":
            write_opts["modality"] = modality
        if kind == "image":
            volumes = read_series(input_path)
            write_image(output, volumes, image_format=image_format, **write_opts)
            what = f"{len(volumes)} volume(s)"
        elif kind == "projections":
            data = read_projection_file(input_path, radius_mm=radius_mm)
            write_projection_file(output, data, **write_opts)
            g = data.geometry
            what = f"{g.n_views} views x {len(g.windows)} window(s)"
        elif kind == "motion":
            if not str(output).lower().endswith(".dcm"):
                raise InputError(f"{output}: a motion file converts to a DICOM Spatial Registration (.dcm)")
            ms = read_motion_file(input_path)
            plan = registration_from_motions(
                ms, base_dir=input_path.parent, reference=reference, moving=list(moving) or None
            )
            write_dicom_registration(
                output,
                plan.reference,
                plan.moving,
                reference_volume=plan.reference_volume,
                description=series_description or "gcomreg motion",
                overwrite=image_out.overwrite,
            )
            what = f"{len(plan.moving)} registration(s)"
        else:
            if not (str(output).lower().endswith(".json") or str(output) == "-"):
                raise InputError(f"{output}: a Spatial Registration converts to a motion file (.json)")
            items = read_dicom_registration(input_path)
            write_motion_file(output, motions_from_registration(items, source=str(input_path)))
            what = f"{max(len(items) - 1, 1)} motion(s)"
    if not quiet and str(output) != "-":
        err_console().print(f"{input_path} -> {output}: {kind}, {what}", markup=False, highlight=False)
