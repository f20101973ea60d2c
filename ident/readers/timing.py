"""Clock checks shared by the readers."""

from __future__ import annotations

import numpy as np


def monotonic_mask(ticks: np.ndarray) -> np.ndarray:
    """Mask of the records to keep so that the clock never goes back.

    First, single records out of order with both neighbours while the
    neighbours are in order among themselves are dropped (one corrupted
    timestamp, too early or too late); then any record earlier than one
    already kept is dropped.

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
    if t.shape[0] >= 3:
        prev, mid, nxt = t[:-2], t[1:-1], t[2:]
        spike = (prev <= nxt) & (((mid > nxt) & (mid > prev)) | ((mid < prev) & (mid < nxt)))
        keep[1:-1] = ~spike
    kept = t[keep]
    keep[np.flatnonzero(keep)] = kept >= np.maximum.accumulate(kept)
    return keep
