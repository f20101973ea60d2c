"""Flowpipe pictures: p, q, r over time and the projection on (p, q) (da Cunha 2015, Figs. 12-13)."""

from __future__ import annotations

import numpy as np


def plot_flowpipe(flowpipe, path, title: str = "", variables=("p", "q", "r"), plane=("p", "q"),
                  trajectories: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Draw the interval hulls of ``variables`` over time and the ``plane`` projection into ``path``.

    Parameters
    ----------
    flowpipe
        A :class:`reach.solve.Flowpipe`.
    trajectories
        Optional ``(t, X)`` samples (``X`` of shape (K, N, n)) drawn on top.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    names = list(flowpipe.names)
    present = [v for v in variables if v in names]
    fig, axes = plt.subplots(1, len(present) + 1, figsize=(4.2 * (len(present) + 1), 3.6))
    for ax, v in zip(axes, present):
        i = names.index(v)
        t = np.column_stack([flowpipe.t_lo, flowpipe.t_hi]).ravel()
        lo = np.repeat(flowpipe.lo[:, i], 2)
        hi = np.repeat(flowpipe.hi[:, i], 2)
        ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.35, lw=0, label="reach set")
        if trajectories is not None:
            ax.plot(trajectories[0], trajectories[1][:, :, i], color="k", lw=0.4, alpha=0.5)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"{v} [rad/s]")
        ax.grid(alpha=0.3)
    ax = axes[-1]
    a, b = (names.index(plane[0]), names.index(plane[1])) if all(v in names for v in plane) else (0, 1)
    boxes = [Rectangle((lo[a], lo[b]), hi[a] - lo[a], hi[b] - lo[b])
             for lo, hi in zip(flowpipe.lo, flowpipe.hi)]
    ax.add_collection(PatchCollection(boxes, facecolor="tab:blue", edgecolor="none", alpha=0.15))
    for axis, setter in ((a, ax.set_xlim), (b, ax.set_ylim)):
        lo, hi = flowpipe.lo[:, axis].min(), flowpipe.hi[:, axis].max()
        pad = 0.05 * (hi - lo) + 1e-9
        setter(lo - pad, hi + pad)
    if trajectories is not None:
        ax.plot(trajectories[1][:, :, a], trajectories[1][:, :, b], color="k", lw=0.4, alpha=0.5)
    ax.set_xlabel(f"{names[a]} [rad/s]")
    ax.set_ylabel(f"{names[b]} [rad/s]")
    ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
