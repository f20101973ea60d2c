"""Validating ``type=`` functions for the parsers' options: numbers in range, counts, image paths.

Each factory returns a function ``str -> value`` for argparse's ``type=``; a
bad value raises :class:`argparse.ArgumentTypeError` with a one-line reason,
which the parser reports as ``quadid SUB: error: argument --opt: reason`` with
exit code 1. Pure Python: building the parser imports no numerical library.
Every number must be finite (``nan``, ``inf`` and ``1e999`` are refused) and
within the stated range.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

#: Image formats every matplotlib quadid supports writes (a test checks they are among
#: ``FigureCanvasBase.get_supported_filetypes()``).
IMAGE_SUFFIXES: tuple[str, ...] = ("eps", "jpeg", "jpg", "pdf", "pgf", "png", "ps", "raw", "rgba", "svg",
                                   "svgz", "tif", "tiff", "webp")
#: Seeds numpy's generators accept everywhere (``RandomState`` included).
SEED_MAX = 2**32 - 1


def _range_text(lo: float | None, hi: float | None, open_lo: bool, open_hi: bool, unit: str) -> str:
    unit = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"in {'(' if open_lo else '['}{lo:g}, {hi:g}{')' if open_hi else ']'}{unit}"
    if lo is not None:
        return f"{'>' if open_lo else '>='} {lo:g}{unit}"
    if hi is not None:
        return f"{'<' if open_hi else '<='} {hi:g}{unit}"
    return "finite"


def parse_real(text: str, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False,
               open_hi: bool = False, unit: str = "") -> float:
    """``text`` as a finite float within the range, else :class:`argparse.ArgumentTypeError`."""
    want = _range_text(lo, hi, open_lo, open_hi, unit)
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a number {want}, got {text!r}") from None
    ok = math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if open_lo else value >= lo
    if ok and hi is not None:
        ok = value < hi if open_hi else value <= hi
    if not ok:
        raise argparse.ArgumentTypeError(f"expected a finite number {want}, got {text!r}")
    return value


def real(lo: float | None = None, hi: float | None = None, *, open_lo: bool = False, open_hi: bool = False,
         unit: str = "") -> Callable[[str], float]:
    """A ``type=`` for a finite float in ``[lo, hi]`` (``open_lo``/``open_hi`` exclude an end)."""

    def parse(text: str) -> float:
        return parse_real(text, lo, hi, open_lo=open_lo, open_hi=open_hi, unit=unit)

    parse.__name__ = "number"
    return parse


def positive(hi: float, unit: str = "") -> Callable[[str], float]:
    """A ``type=`` for a finite float in ``(0, hi]``."""
    return real(0.0, hi, open_lo=True, unit=unit)


def integer(lo: int, hi: int) -> Callable[[str], int]:
    """A ``type=`` for an integer in ``[lo, hi]``."""

    def parse(text: str) -> int:
        try:
            value = int(text.strip())
        except (AttributeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


#: ``--seed``: what numpy's generators accept.
seed = integer(0, SEED_MAX)


def modes(hi: int) -> Callable[[str], str | int]:
    """A ``type=`` for ``auto`` or a number of modes in ``[1, hi]``."""
    count = integer(1, hi)

    def parse(text: str) -> str | int:
        if text.strip() == "auto":
            return "auto"
        try:
            return count(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected auto or an integer in [1, {hi}], got {text!r}") from None

    parse.__name__ = "modes"
    return parse


def real_list(n: int, lo: float, hi: float, unit: str = "") -> Callable[[str], tuple[float, ...]]:
    """A ``type=`` for ``n`` comma-separated finite floats, each in ``[lo, hi]``."""

    def parse(text: str) -> tuple[float, ...]:
        items = [t.strip() for t in text.split(",")]
        if len(items) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return tuple(parse_real(t, lo, hi, unit=unit) for t in items)

    parse.__name__ = "numbers"
    return parse


def image_path(text: str) -> str:
    """A ``type=`` for a picture to write: a file name (not a folder) ending in a format matplotlib writes."""
    path = Path(text)
    if not text or path.is_dir() or text.endswith(("/", "\\")):
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name such as {text.rstrip('/')}/plot.png")
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in IMAGE_SUFFIXES:
        raise argparse.ArgumentTypeError(
            f"{text!r}: not an image file name (it must end in .{', .'.join(IMAGE_SUFFIXES[:6])}, ...)")
    return text


def file_path(text: str) -> str:
    """A ``type=`` for a file to write: not empty and not an existing folder."""
    if not text or Path(text).is_dir() or text.endswith(("/", "\\")):
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name")
    return text
