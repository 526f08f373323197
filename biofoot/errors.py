"""The exception hierarchy of biofoot.

Every error biofoot raises on purpose derives from :class:`BiofootError`, so the CLI can turn
it into a one-line message. Input problems are also ``ValueError`` so ordinary Python code that
catches ``ValueError`` keeps working.
"""

from __future__ import annotations


class BiofootError(Exception):
    """Base class of every error raised on purpose by biofoot."""


class InputError(BiofootError, ValueError):
    """Bad input: a file, field or value is not what was expected (the message names it)."""


class DicomError(InputError):
    """A DICOM file or series cannot be read as a CT volume (the message names the file)."""


class SeriesChoiceError(DicomError):
    """A folder holds several DICOM series and none was chosen (the message lists them)."""


class ConfigError(InputError):
    """A case, material or manifest file has a missing, unknown or out-of-range key."""


class StageError(BiofootError):
    """A pipeline stage failed; earlier stage outputs are left intact."""
