"""Error types of the identification side of quadid.

Every error raised on purpose by ``ident`` derives from :class:`IdentError`, so a
caller (the command line above all) can catch one type and report a one-line
message instead of a traceback.
"""

from __future__ import annotations


class IdentError(Exception):
    """Root of all errors raised by :mod:`ident`."""


class LogFormatError(IdentError, ValueError):
    """A flight log cannot be read: wrong magic, truncated header, bad cell, ...

    Parameters
    ----------
    path
        The file being read.
    reason
        What was wrong, in a few words.
    offset
        Byte offset (binary formats) or row number (tables) where the problem
        was found, or ``None`` when it concerns the whole file.
    """

    def __init__(self, path: str, reason: str, offset: int | None = None) -> None:
        self.path = str(path)
        self.reason = reason
        self.offset = offset
        where = "" if offset is None else f" at offset {offset}"
        super().__init__(f"{self.path}{where}: {reason}")


class StrictModeError(IdentError):
    """A log was read with ``strict=True`` and its reader recorded issues."""


class FitError(IdentError, ValueError):
    """A model cannot be fitted from the data given (too few rows, bad options)."""


class ModelFileError(IdentError, ValueError):
    """A saved model file is missing fields, has an unknown type or version."""
