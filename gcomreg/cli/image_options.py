"""Shared click options for commands that write images: ``--format`` and ``--like``.

A command that writes images decorates itself with :func:`image_output_options` and passes
``**image_write_options(image_format, like)`` to :func:`gcomreg.io.images.write_image`::

    @click.command()
    @click.option("-o", "--output", required=True, type=click.Path(path_type=Path))
    @image_output_options
    def recon(output, image_format, like):
        ...
        write_image(output, volume, **image_write_options(image_format, like))
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from gcomreg.io.dicom import read_dicom_header

__all__ = ["image_output_options", "image_write_options"]

F = TypeVar("F", bound=Callable[..., Any])


def image_output_options(f: F) -> F:
    """Add ``--format [nifti|dicom]`` (parameter ``image_format``) and ``--like DICOM``."""
    f = click.option(
        "--like",
        type=click.Path(exists=True, path_type=Path),
        default=None,
        help="DICOM file or folder whose patient, study and frame of reference DICOM output "
        "carries (default: new identifiers).",
    )(f)
    f = click.option(
        "--format",
        "image_format",
        type=click.Choice(["nifti", "dicom"]),
        default=None,
        help="Image output format (default: from the path: .nii/.nii.gz NIfTI; .dcm or a "
        "folder DICOM NM).",
    )(f)
    return f


def image_write_options(image_format: str | None, like: Path | None) -> dict[str, Any]:
    """Keyword arguments for :func:`gcomreg.io.images.write_image` from the two options."""
    options: dict[str, Any] = {"image_format": image_format}
    if like is not None:
        options["like"] = read_dicom_header(like)
    return options
