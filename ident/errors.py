"""Error types of the identification side of quadid.

Every error raised on purpose by ``ident`` derives from :class:`IdentError`, so a
caller (the command line above all) can catch one type and report a one-line
message instead of a traceback. Messages often quote what a file holds (names,
cells, decoder complaints); :func:`one_line` escapes newlines, control
characters and undecodable bytes once, when the message is formatted, so no
message ever spans two lines or writes raw bytes to a terminal.
"""

from __future__ import annotations

#: Longest message kept in full; longer ones are cut in the middle.
MAX_MESSAGE_CHARS = 2000


def one_line(text: object) -> str:
    """``text`` as one printable line: newlines, tabs, control and undecodable characters escaped.

    ``"a\\nb"`` becomes ``a\\nb`` (a backslash and an ``n``), a stray byte
    decoded as a surrogate becomes ``\\udc8f``; printable text, non-ASCII
    letters included, is kept. Messages longer than :data:`MAX_MESSAGE_CHARS`
    keep their beginning and end.
    """
    s = str(text)
    if not s.isprintable():
        s = "".join(c if c.isprintable() else c.encode("unicode_escape", "backslashreplace").decode("ascii")
                    for c in s)
    if len(s) > MAX_MESSAGE_CHARS:
        half = MAX_MESSAGE_CHARS // 2
        s = f"{s[:half]} ... ({len(s) - 2 * half} characters left out) ... {s[-half:]}"
    return s


class IdentError(Exception):
    """Root of all errors raised by :mod:`ident`; its message is always one line (:func:`one_line`)."""

    def __str__(self) -> str:
        return one_line(super().__str__())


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
    """A saved model file is missing fields, has an unknown type or version, or fails its checks."""


class OptionError(IdentError, ValueError):
    """A command-line option is malformed, out of range, or does not apply to what it was given with."""
