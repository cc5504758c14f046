"""Shared click options for commands that write images: ``--format`` and ``--like``.

A command that writes images decorates itself with :func:`image_output_options` and passes
``**image_write_options(image_format, like)`` to :func:`gcomreg.io.images.write_image`::

    @click.command()
    @click.option("-o", "--output", required=True, type=click.Path(path_type=Path))
    @image_output_options
    def recon(output, image_format, like, overwrite):
        ...
        write_image(output, volume, **image_write_options(image_format, like, overwrite=overwrite))
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from gcomreg.io.atomic import output_transaction
from gcomreg.io.dicom import read_dicom_header

__all__ = ["all_or_nothing", "image_output_options", "image_write_options", "overwrite_option"]

F = TypeVar("F", bound=Callable[..., Any])


#: ``--overwrite``: the one option that lets an output replace data gcomreg did not write.
overwrite_option = click.option(
    "--overwrite",
    is_flag=True,
    help="Let DICOM output replace an existing file or folder of DICOM files that gcomreg did "
    "not write (without it such outputs are refused; gcomreg's own earlier output is replaced).",
)


def image_output_options(f: F) -> F:
    """Add ``--format [nifti|dicom]`` (parameter ``image_format``), ``--like DICOM`` and
    ``--overwrite``."""
    f = overwrite_option(f)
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


def image_write_options(
    image_format: str | None, like: Path | None, *, overwrite: bool = False
) -> dict[str, Any]:
    """Keyword arguments for :func:`gcomreg.io.images.write_image` from the options."""
    options: dict[str, Any] = {"image_format": image_format}
    if like is not None:
        options["like"] = read_dicom_header(like)
    if overwrite:
        options["overwrite"] = True
    return options


def all_or_nothing(*keys: str) -> Any:
    """Run the command inside one output transaction: the files named by the parameters
    ``keys`` are checked before the work and written all together, or none of them."""

    def deco(f: Any) -> Any:
        @functools.wraps(f)
        def wrapper(**kwargs: Any) -> Any:
            with output_transaction([kwargs.get(k) for k in keys]):
                return f(**kwargs)

        return wrapper

    return deco
