"""Figures of the run report that no library module draws: thrust fit, inertia bands, prediction errors."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ident.logs.flightlog import FlightLog
from ident.rotor.map import RotorMap
from ident.logs.quality import airborne_rows


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_flight_thrust(logs: Sequence[FlightLog], rotor: RotorMap, mass: float, path: Path,
                       rate_hz: float = 100.0) -> None:
    """Measured total thrust (``-acc_z m``) against the rotor map, and the residuals against PWM and vbat."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    for log in logs:
        cols = ["acc_z", "pwm_1", "pwm_2", "pwm_3", "pwm_4", "vbat"]
        if not all(log.has(c) for c in cols):
            continue
        frame = log.to_frame(rate_hz, columns=cols)
        use = airborne_rows(frame)[0]
        pwm = frame[cols[1:5]].to_numpy()
        vbat = frame["vbat"].to_numpy()
        model = rotor.thrust(pwm, np.repeat(vbat[:, None], 4, axis=1)).sum(axis=1)
        measured = -frame["acc_z"].to_numpy() * mass
        t = (frame.index.to_numpy() - frame.index[0]) * 1e-9
        name = Path(log.meta.source).name
        axes[0].plot(t, measured * 1e3, lw=0.5, label=f"{name} measured")
        axes[0].plot(t, model * 1e3, lw=0.8, label=f"{name} rotor map")
        res = (measured - model)[use] / 9.80665 * 1e3
        axes[1].scatter(pwm.mean(axis=1)[use], res, s=2)
        axes[2].scatter(vbat[use], res, s=2)
    axes[0].set(xlabel="t [s]", ylabel="total thrust [mN]", title="thrust: -acc_z m vs rotor map (unlagged)")
    axes[0].legend(fontsize=6)
    axes[1].set(xlabel="mean PWM [count]", ylabel="residual [g]", title="residual vs PWM (airborne)")
    axes[2].set(xlabel="vbat [V]", ylabel="residual [g]", title="residual vs battery voltage")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_prediction_errors(errors: Mapping[str, Any], path: Path) -> None:
    """Error of every model as a ratio to the constant predictor at each horizon (log scale), 1 marked."""
    plt = _pyplot()
    horizons = errors["horizons"]
    models = errors["models"]
    fig, ax = plt.subplots(figsize=(7.5, 3.6), constrained_layout=True)
    width = 0.8 / len(models)
    for i, (name, e) in enumerate(models.items()):
        x = np.arange(len(horizons)) + (i - (len(models) - 1) / 2) * width
        ax.bar(x, e["ratio_to_constant"], width, label=name)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(horizons)), [f"{h} step{'s' if h > 1 else ''}" for h in horizons])
    ax.set(ylabel="error / constant predictor's", title="held-back open-loop rate prediction (mean error norm)")
    ax.grid(alpha=0.3, which="both", axis="y")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_vehicle(per_log: Sequence[Mapping[str, Any]], nominal_J: Sequence[float], path: Path) -> None:
    """Per log and axis: ``J`` of every candidate band over the nominal, and the band's coherence.

    The chosen band is marked (filled when the axis is identified, hollow when not).
    """
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(13, 6), sharex=True, constrained_layout=True)
    named = False
    for entry in per_log:
        inertia = entry.get("inertia")
        if not inertia:
            continue
        named = True
        name = Path(entry["source"]).name
        for k, axis in enumerate(inertia["axes"]):
            bands = axis["bands"]
            lows = [b["band_hz"][0] for b in bands]
            line, = axes[0, k].plot(lows, [b["J"] / nominal_J[k] for b in bands], lw=0.8, label=name)
            axes[1, k].plot(lows, [b["coherence"] for b in bands], lw=0.8, color=line.get_color())
            chosen = axis["band"]
            if chosen:
                face = line.get_color() if axis["identified"] else "none"
                axes[0, k].plot(chosen["band_hz"][0], chosen["J"] / nominal_J[k], "o", mfc=face,
                                color=line.get_color())
    for k, name in enumerate("xyz"):
        axes[0, k].set(ylabel=f"J{name} / nominal", title=f"J{name} by band (one octave from f)", ylim=(0, 3))
        axes[0, k].axhline(1.0, color="k", lw=0.5)
        axes[1, k].set(xlabel="lower band edge f [Hz]", ylabel="coherence", ylim=(0, 1.02))
        for ax in axes[:, k]:
            ax.grid(alpha=0.3)
            ax.set_xscale("log")
            ax.set_xticks([1, 1.5, 2, 3, 4, 6], ["1", "1.5", "2", "3", "4", "6"])
            ax.minorticks_off()
    if named:  # a figure of no log's bands has no legend to show
        axes[0, 0].legend(fontsize=6)
    fig.savefig(path, dpi=110)
    plt.close(fig)
