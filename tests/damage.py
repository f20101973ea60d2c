"""Random damage of log files for the readers' robustness tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ident import read_log
from ident.errors import LogFormatError


def read_damaged_copies(path: Path, tmp_path: Path, fmt: str, seed: int, trials: int = 20) -> None:
    """Read ``trials`` damaged copies of ``path`` (every third truncated, all with 1..11 flipped bytes).

    Reading may only succeed or raise :class:`LogFormatError`; anything else
    propagates and fails the calling test.
    """
    rng = np.random.default_rng(seed)
    data = path.read_bytes()
    damaged = tmp_path / f"damaged.{fmt}"
    for trial in range(trials):
        blob = bytearray(data[: int(rng.integers(1, len(data)))] if trial % 3 == 0 else data)
        for _ in range(int(rng.integers(1, 12))):
            i = int(rng.integers(0, len(blob)))
            blob[i] ^= int(rng.integers(1, 256))
        damaged.write_bytes(bytes(blob))
        try:
            read_log(damaged, format=fmt)
        except LogFormatError:
            pass
