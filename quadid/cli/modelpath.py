"""Where the command line finds the nominal model files of ``models/``."""

from __future__ import annotations

from pathlib import Path

from ident.errors import ModelFileError

#: The repository's top folder when the package is used from a checkout (editable install).
_CHECKOUT = Path(__file__).resolve().parents[2]


def resolve_model(path: str | None, default: str) -> Path:
    """The model file to load: ``path`` as given, else ``default`` found relative to the
    current directory, then relative to the checkout this package runs from.

    Raises
    ------
    ModelFileError
        If no such file exists.
    """
    if path is not None:
        return Path(path)
    for base in (Path.cwd(), _CHECKOUT):
        candidate = base / default
        if candidate.is_file():
            return candidate
    raise ModelFileError(
        f"default model {default} not found in {Path.cwd()} or {_CHECKOUT}; "
        "run from the quadid repository root or pass --model FILE"
    )
