"""Options that apply to one mode of a subcommand only: given with the other mode, they are an error.

Such options default to ``None`` in the parser (``False`` for flags), so that
:func:`apply_mode` can tell whether they were given, then fills in the
defaults of the mode that runs.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from ident.errors import OptionError

#: ``(dest, flag, default)`` of one option.
ModeOption = tuple[str, str, Any]


def apply_mode(args: argparse.Namespace, own: Sequence[ModeOption], other: Sequence[ModeOption], mode: str) -> None:
    """Refuse any option of ``other`` that was given; set the unset options of ``own`` to their defaults.

    Raises
    ------
    OptionError
        Naming the options that do not apply, and ``mode`` (e.g. ``"with --flight"``).
    """
    given = [flag for dest, flag, _ in other if getattr(args, dest) not in (None, False)]
    if given:
        raise OptionError(f"{', '.join(given)} do not apply {mode}")
    for dest, _, default in own:
        if getattr(args, dest) is None:
            setattr(args, dest, default)
