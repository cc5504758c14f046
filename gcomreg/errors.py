"""Exceptions and warnings shared by the cores, the I/O layer and the CLI.

The cores raise :class:`InputError` for inputs that break a method (the CLI
turns it into a one-line ``Error: ...`` and a non-zero exit) and warn with
:class:`MethodWarning` when an input weakens an assumption but the method can
still run.
"""

from __future__ import annotations


class GcomregError(Exception):
    """Base class for errors a user can act on (bad input, bad options)."""


class InputError(GcomregError, ValueError):
    """An input that a method cannot use; the message says why and what to do."""


class GeometryError(InputError):
    """An acquisition geometry that a method cannot use (the CLI names the file it came from)."""


class FileFormatError(GcomregError):
    """A file that cannot be read as the format it claims, or holds unusable content."""


class MethodWarning(UserWarning):
    """An input that weakens a method's assumptions (the message says which, and why)."""
