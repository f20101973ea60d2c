"""The vehicle sections of the run report: identified vehicle, per-log identification, data quality."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _ratio(entry: dict[str, Any] | None, nominal: float) -> str:
    """``J / nominal [lo, hi]`` of one axis entry of a log, or why not identified."""
    if entry is None:
        return "-"
    if entry["J"] is None:
        return f"not identified: {entry['reason']}"
    lo, hi = entry["J"]["ci95"]
    band = entry["band"]
    return (f"{entry['J']['value'] / nominal:.2f} [{lo / nominal:.2f}, {hi / nominal:.2f}] "
            f"({band['band_hz'][0]:.1f}-{band['band_hz'][1]:.1f} Hz, coh {band['coherence']:.2f}, "
            f"R2 {band['r2']:.2f})")


def _spans(spans: list[list[float]], limit: int = 3) -> str:
    text = ", ".join(f"{a:.2f}-{b:.2f}" for a, b in spans[:limit])
    return text + (f" (+{len(spans) - limit})" if len(spans) > limit else "")


def _identified_on(v: dict[str, Any], axis: int) -> str:
    """``yes, on k of n logs`` or ``no (... used)`` for the pooled table."""
    by_axis = v.get("inertia_by_axis")
    if not v.get("J_identified", [True] * 3)[axis]:
        return "no (the value used: see above)"
    if not by_axis:
        return "yes"
    entry = by_axis[axis]
    found = len(entry["identified_on"])
    return f"yes, on {found} of {found + len(entry['not_identified_on'])} log(s)"


def vehicle_sections(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """Report sections (``{"title", "text", "tables", "images"}``) of the vehicle step and the logs' quality."""
    v = doc["vehicle"]
    J0 = v["J_nominal"]
    kf = v.get("thrust_coefficient")
    stand = doc["rotor"].get("stand_thrust_coefficient")
    kf_text = "no log has usable rotor speeds, so no thrust coefficient" if kf is None else (
        f"thrust coefficient k_f = {kf['value']:.4g} N/(rad/s)^2 [{kf['ci95'][0]:.4g}, {kf['ci95'][1]:.4g}]"
        + ("" if stand is None else f", {kf['value'] / stand['value']:.3f} x the thrust stand's {stand['value']:.4g}"))
    lags = ", ".join(f"M{m['motor']} {m['time_constant_s']['value'] * 1e3:.0f} ms + {m['dead_time_s'] * 1e3:.0f} ms"
                     for m in v.get("motor_lags", []))
    pooled = {
        "title": "Identified vehicle",
        "text": f"Mass {v['mass_kg'] * 1e3:.1f} g ({v.get('mass_source', 'nominal')}). Pooled from "
                f"{v['logs_pooled']} log(s); {kf_text}; motor lags {lags or '-'}; actuator time constant "
                f"{v['actuator_time_constant_s'] * 1e3:.1f} ms. Inertias from a band-limited fit of angular "
                "acceleration on torque (band chosen by coherence; intervals include the band's effect). "
                f"Not identified: {'; '.join(v['not_identified'])}."
                + "".join(f" WARNING: {w}." for w in v["warnings"]),
        "tables": [{"header": ["axis", "J [kg m^2]", "95 % interval", "J nominal", "ratio", "ratio interval",
                               "identified"],
                    "rows": [[ax, v["J"][i], f"[{v['J_ci95'][i][0]:.4g}, {v['J_ci95'][i][1]:.4g}]", J0[i],
                              v["J_ratio_to_nominal"][i],
                              "[{:.2f}, {:.2f}]".format(*v.get("J_ci95_ratio_to_nominal", [[0, 0]] * 3)[i]),
                              _identified_on(v, i)] for i, ax in enumerate("xyz")]}],
        "images": ([{"src": f"vehicle/{v['bands_plot']}", "alt": "inertia by band and coherence, per log"}]
                   if v.get("bands_plot") else []),
    }
    rows, findings = [], []
    for entry in doc["logs"]:
        ident = entry.get("vehicle")
        name = Path(entry["path"]).name
        if ident is None:
            rows.append([name, "-", "-", "-", "-", "-", "-", entry.get("flight_fit_error") or "-"])
            continue
        axes = (ident["inertia"] or {}).get("axes", [None, None, None])
        kf_log = ident["thrust_coefficient"]
        rows.append([
            name, ident["path"],
            *(_ratio(a, J0[k]) for k, a in enumerate(axes)),
            "-" if kf_log is None else f"{kf_log['value']:.4g}",
            ", ".join(f"{lag['time_constant_s']['value'] * 1e3:.0f}" for lag in ident["motor_lags"]) or "-",
            ", ".join("-" if g is None else f"{g['value']:.3f}" for g in ident["thrust_gains"]),
        ])
        q = ident["quality"]
        for f in q["findings"]:
            findings.append([name, f["kind"], f["channel"] or "-", _spans(f["spans_s"]), f"{f['fraction']:.1%}",
                             f["message"], f["action"]])
        if not q["findings"]:
            findings.append([name, "none", "-", "-", "-", "no fault found", "-"])
    per_log = {
        "title": "Vehicle identification per log",
        "text": "J over the nominal with 95 % intervals, the band, its coherence and R^2; the thrust "
                "coefficient [N/(rad/s)^2], motor lags [ms] and thrust gains over the base map "
                "(from rotor speeds where the log has them, else from the accelerometer).",
        "tables": [{"header": ["log", "path", "Jx / nominal", "Jy / nominal", "Jz / nominal", "k_f",
                               "motor lags [ms]", "thrust gains"], "rows": rows}],
        "images": [],
    }
    quality = {
        "title": "Data quality",
        "text": "Found before any fit; the rows or channels concerned are left out of the fits they would spoil.",
        "tables": [{"header": ["log", "finding", "channel", "time ranges [s]", "fraction", "what", "action"],
                    "rows": findings}],
        "images": [],
    }
    return [pooled, per_log, quality]
