"""``gcomreg simulate pet-brain``: the dynamic brain PET phantom with head motion (gcomreg.simulate.brain_phantom)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from gcomreg.cli import options
from gcomreg.cli.console import err_console

#: The BIDS-PET metadata of the phantom's series (REQUIRED keys filled with what the phantom is).
PHANTOM_METADATA: dict[str, Any] = {
    "Manufacturer": "gcomreg",
    "ManufacturersModelName": "brain phantom (image domain)",
    "Units": "Bq/mL",
    "TracerName": "FDG",
    "TracerRadionuclide": "F18",
    "InjectedRadioactivity": 185.0,
    "InjectedRadioactivityUnits": "MBq",
    "InjectedMass": "n/a",
    "InjectedMassUnits": "n/a",
    "SpecificRadioactivity": "n/a",
    "SpecificRadioactivityUnits": "n/a",
    "ModeOfAdministration": "bolus",
    "TimeZero": "10:00:00",
    "ScanStart": 0.0,
    "InjectionStart": 0.0,
    "AcquisitionMode": "list mode",
    "ImageDecayCorrected": True,
    "ImageDecayCorrectionTime": 0.0,
    "ReconMethodName": "none (image-domain simulation)",
    "ReconMethodParameterLabels": ["none"],
    "ReconMethodParameterUnits": ["none"],
    "ReconMethodParameterValues": [0],
    "ReconFilterType": "Gaussian",
    "ReconFilterSize": 4.5,
    "AttenuationCorrection": "none (image-domain simulation)",
}


@click.command("pet-brain", short_help="Write a dynamic brain PET series with head motion (image domain).")
@options.output_option("Output folder: pet.nii.gz + pet.json (BIDS-PET), motion.json (true poses), labels.nii.gz.")
@options.size_option
@options.renamed(
    "--total-counts",
    options.setting(
        "--counts-total",
        options.Counts(),
        3e8,
        "Expected counts of the whole scan on the grid, shared among the frames by their activity.",
        name="counts_total",
    ),
)
@options.renamed(
    "--fwhm",
    options.setting("--fwhm-mm", click.FloatRange(min=0), 4.5, "Resolution FWHM (mm).", name="fwhm"),
)
@click.option("--no-motion", is_flag=True, help="Every frame at the reference pose (the motion-free series).")
@click.option("--noise-free", is_flag=True, help="No Poisson noise (the expected images).")
@options.setting("--seed", options.Seed(), 0, options.SEED_HELP)
@options.optional(
    "--motion-seed", options.Seed(), "Seed of the head motion: an integer, or any text [default: --seed]."
)
@options.quiet_option
def pet_brain(
    output: Path,
    size: int,
    counts_total: float,
    fwhm: float,
    no_motion: bool,
    noise_free: bool,
    seed: int,
    motion_seed: int | None,
    quiet: bool,
) -> None:
    """Simulate a dynamic FDG-like brain PET series on an N³ grid spanning a 256 mm cube (no detector:
    the image domain): 30 frames of 10 s to 5 min over 75 min, the head
    moving (slow drift and sudden jumps), in the image domain (no sinograms; docs/studies.md,
    "Dynamic PET head motion").

    \b
    Examples:
      gcomreg simulate pet-brain -o sim/ --size 64 --seed 1
      gcomreg simulate pet-brain -o still/ --size 64 --seed 1 --no-motion
    """
    from gcomreg.cli.records import truth_records
    from gcomreg.io.atomic import check_writable, output_transaction
    from gcomreg.io.dynamic import DynamicSeries, write_dynamic
    from gcomreg.io.labels import LabelImage, write_labels
    from gcomreg.io.motionfile import MotionSet, write_motion_file
    from gcomreg.simulate.acquisition import seed_from_text
    from gcomreg.simulate.brain_phantom import BRAIN_REGIONS, simulate_brain_pet
    from gcomreg.volume import center_of_mass_mm

    out = Path(output)
    check_writable(out, folder=True)
    noise_seed = seed_from_text(seed)
    ms = noise_seed if motion_seed is None else seed_from_text(motion_seed)
    sim = simulate_brain_pet(
        size=size,
        motion=not no_motion,
        seed=None if noise_free else noise_seed,
        motion_seed=ms,
        total_counts=counts_total,
        fwhm_mm=fwhm,
    )
    meta = dict(PHANTOM_METADATA, ReconFilterSize=fwhm)
    meta["gcomreg_phantom"] = {"name": "brain", "size": size, "total_counts": counts_total, "motion": not no_motion}
    series = DynamicSeries(list(sim.frames), sim.times, meta)
    center = center_of_mass_mm(sim.frames[-1], what="phantom")
    records = truth_records(
        [f"pet.nii.gz#{k}" for k in range(len(sim.motions))],
        sim.motions,
        center_mm=(float(center[0]), float(center[1]), float(center[2])),
        extras=[{"counts": c} for c in sim.counts],
        times=sim.times,
    )
    truth = MotionSet(
        frames=records,
        reference="reference pose (the phantom unmoved)",
        extra={
            "phantom": {
                "name": "brain",
                "size": size,
                "fwhm_mm": fwhm,
                "total_counts": counts_total,
                "seed": None if noise_free else noise_seed,
                "motion_seed": None if no_motion else ms,
                "region_tacs_bq_ml": sim.region_tacs,
            }
        },
    )
    table: list[dict[str, Any]] = [{"value": v, "name": n} for v, n in sim.label_names.items()]
    for v, e in zip(sim.label_names, table, strict=True):
        if v > 0:
            e["tissue"] = BRAIN_REGIONS[v - 1].tissue
    with output_transaction():
        out.mkdir(parents=True, exist_ok=True)
        write_dynamic(out / "pet.nii.gz", series)
        write_motion_file(out / "motion.json", truth)
        write_labels(out / "labels.nii.gz", LabelImage(sim.labels, tuple(table), {"phantom": "brain"}))
    if not quiet:
        what = (
            "motion-free" if no_motion else f"head motion up to {max(m.rotation_angle_deg for m in sim.motions):.2g}°"
        )
        err_console().print(
            f"{out}: {len(sim.frames)} frames {size}³ ({sim.frames[0].spacing_mm[0]:g} mm), counts "
            f"{min(sim.counts):.3g}–{max(sim.counts):.3g} per frame, "
            f"{what}",
            markup=False,
        )
