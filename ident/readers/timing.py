"""Clock checks shared by the readers."""

from __future__ import annotations

import numpy as np


def monotonic_mask(ticks: np.ndarray) -> np.ndarray:
    """Mask of the records to keep so that the clock never goes back.

    First, records whose time differs from the median of itself and its two
    neighbours are dropped (a single corrupted timestamp, too early or too
    late); then any record earlier than one already kept is dropped.

    Parameters
    ----------
    ticks
        Timestamps in file order.

    Returns
    -------
    numpy.ndarray
        Boolean mask, True for records to keep; all True for a clean clock.
    """
    t = np.asarray(ticks, dtype=np.float64)
    keep = np.ones(t.shape, dtype=bool)
    if t.shape[0] >= 3 and np.any(np.diff(t) < 0):
        padded = np.concatenate([t[:1], t, t[-1:]])
        med = np.median(np.stack([padded[:-2], padded[1:-1], padded[2:]]), axis=0)
        keep = t == med
    kept = t[keep]
    keep[np.flatnonzero(keep)] = kept >= np.maximum.accumulate(kept)
    return keep
