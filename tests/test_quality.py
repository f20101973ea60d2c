"""The data-quality step finds what would spoil a fit, on a constructed frame and on the real flights."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ident.logs.quality import check_quality
from ident.logs.readers import read_log
from ident.vehicle.description import CF2_ROTOR_DIAMETER
from ident.vehicle.torque import flight_frame

RATE = 500.0


def _frame() -> tuple[pd.DataFrame, np.ndarray]:
    """10 s at 500 Hz: 1 s on the ground, then flight with every fault at a known time; and its time stamps."""
    n = int(10 * RATE)
    t = np.arange(n) / RATE
    rng = np.random.default_rng(0)
    pwm = 40000 + 2000 * rng.standard_normal((n, 4))
    pwm[t < 1.0] = 0.0
    pwm[(t >= 6.0) & (t < 7.0), 3] = 65535           # motor 4 saturated
    height = np.where(t < 1.0, 0.03, 0.6)
    height[(t >= 4.0) & (t < 5.0)] = 0.09             # 6 cm above the ground: ground effect
    omega = 2000 + 20 * rng.standard_normal((n, 4))
    omega[t < 1.0] = 0.0
    drop = (t > 2.0) & (np.sin(2 * np.pi * 3 * t) > 0.5)  # motor 1's speed reads zero a third of the flight
    omega[drop, 0] = 0.0
    frame = pd.DataFrame({
        **{f"pwm_{i + 1}": pwm[:, i] for i in range(4)},
        **{f"omega_{i + 1}": omega[:, i] for i in range(4)},
        "vbat": np.full(n, 3.7),                        # stuck
        "pos_d": -height,
        "gyro_x": 0.01 * rng.standard_normal(n), "acc_z": -9.8 + 0.1 * rng.standard_normal(n),
    }, index=pd.Index(np.round(t * 1e9).astype(np.int64), name="t_ns"))
    stamps = frame.index.to_numpy()
    stamps = stamps[(t < 8.0) | (t >= 8.03)]           # 30 ms of records missing
    return frame, stamps


def test_every_fault_is_found_with_its_time_range_and_left_out():
    frame, stamps = _frame()
    q = check_quality(frame, rate_hz=RATE, times_ns=[stamps], rotor_diameter=CF2_ROTOR_DIAMETER)
    by_kind = {f.kind: f for f in q.findings}
    assert set(by_kind) == {"not_airborne", "stuck_channel", "dropout", "saturated", "ground_effect", "time_gap"}
    assert q.bad_channels == {"vbat", "omega_1"}
    assert by_kind["stuck_channel"].channel == "vbat" and "3.7" in by_kind["stuck_channel"].message
    assert by_kind["dropout"].fraction == pytest.approx(8 / 9 / 3, abs=0.02)
    assert by_kind["saturated"].channel == "pwm_4"
    assert by_kind["saturated"].spans[0] == pytest.approx((6.0, 7.0), abs=0.01)
    assert by_kind["ground_effect"].spans[0] == pytest.approx((4.0, 5.0), abs=0.01)
    assert by_kind["time_gap"].spans[0] == pytest.approx((8.0, 8.03), abs=0.005)
    assert q.ground_height == pytest.approx(0.03)
    t = np.arange(len(frame)) / RATE
    # left out: the ground, the ground effect, the gap; the saturated motor's speed is measured: kept
    for lo, hi in ((0.0, 1.0), (4.0, 5.0), (8.0, 8.03)):
        assert not q.usable[(t > lo + 0.005) & (t < hi - 0.005)].any(), (lo, hi)
    assert q.usable[(t > 5.03) & (t < 7.9)].all() and by_kind["saturated"].action.startswith("rows kept")
    # ... but not for fits of the commands (a saturated command is not what the motor's speed follows)
    assert not q.command_usable[(t > 6.005) & (t < 7.19)].any() and q.command_usable[(t > 5.03) & (t < 5.79)].all()
    # the broken rotor-speed channel is not used at all, so its dropouts do not cost rows
    assert q.usable[(t > 2.0) & (t < 3.9)].all()
    assert q.to_dict()["bad_channels"] == ["omega_1", "vbat"]


def _clean_frame() -> pd.DataFrame:
    """The flight of :func:`_frame` without its faults."""
    frame, _ = _frame()
    clean = frame[frame.index >= 1e9].copy()
    clean["vbat"] = np.linspace(3.9, 3.6, len(clean))
    clean["omega_1"] = clean["omega_2"]
    clean["pwm_4"] = clean["pwm_3"]
    clean["pos_d"] = -0.6
    return clean


def test_a_clean_frame_has_no_findings():
    clean = _clean_frame()
    q = check_quality(clean, rate_hz=RATE, times_ns=[clean.index.to_numpy()], rotor_diameter=CF2_ROTOR_DIAMETER)
    assert q.findings == () and q.usable.all() and not q.bad_channels


@pytest.mark.parametrize("name, low, high", [("jana24", 0.70, 0.80), ("jana27", 0.18, 0.25), ("jana30", 0.35, 0.45)])
def test_the_broken_channels_of_the_later_jana_flights_are_found(shared_data, name, low, high):
    _, _, q = flight_frame(read_log(shared_data / "flights" / "usd" / name), CF2_ROTOR_DIAMETER)
    dropout = next(f for f in q.findings if f.kind == "dropout")
    stuck = next(f for f in q.findings if f.kind == "stuck_channel")
    assert dropout.channel == "omega_1" and low < dropout.fraction < high
    assert stuck.channel == "vbat" and "3.7" in stuck.message and stuck.fraction > 0.99
    assert q.bad_channels == {"omega_1", "vbat"}
    # motor 3 is pinned at the firmware's cap, every motor's highest command on these flights
    capped = next(f for f in q.findings if f.kind == "saturated")
    assert capped.channel == "pwm_3" and "53737" in capped.message and 0.02 < capped.fraction < 0.11
    assert capped.action.startswith("rows kept")                  # motor 3's rotor speed is measured


def test_the_earlier_jana_flight_and_nanobench_b6(shared_data):
    _, _, q = flight_frame(read_log(shared_data / "flights" / "usd" / "jana02"), CF2_ROTOR_DIAMETER)
    assert not q.bad_channels and {f.kind for f in q.findings} == {"time_gap"}
    _, _, q = flight_frame(read_log(shared_data / "flights" / "nanobench" / "B6_linear_ramp_rep1.csv"),
                           CF2_ROTOR_DIAMETER)
    kinds = {(f.kind, f.channel): f for f in q.findings}
    assert kinds[("saturated", "pwm_4")].fraction > 0.9
    assert ("ground_effect", "pos_d") in kinds and ("low_battery", "vbat") in kinds
    assert q.usable.mean() < 0.01


def test_a_command_pinned_below_full_scale_is_a_saturation_and_a_free_peak_is_not():
    clean = _clean_frame()
    t = np.arange(len(clean)) / RATE
    pwm_2 = clean["pwm_2"].to_numpy().copy()
    peak = float(clean[[f"pwm_{i}" for i in range(1, 5)]].to_numpy().max())
    assert np.mean(pwm_2 == peak) < 0.01
    q = check_quality(clean, rate_hz=RATE, rotor_diameter=CF2_ROTOR_DIAMETER)
    assert q.findings == ()
    pinned = (t >= 3.0) & (t < 3.2)                      # 2.2 % of the airborne rows at a cap of 50000 counts
    pwm_2[pinned] = 50000.0
    clean["pwm_2"] = np.minimum(pwm_2, 50000.0)
    for i in (1, 3, 4):
        clean[f"pwm_{i}"] = np.minimum(clean[f"pwm_{i}"], 50000.0)
    q = check_quality(clean, rate_hz=RATE, rotor_diameter=CF2_ROTOR_DIAMETER)
    sat = {f.channel: f for f in q.findings if f.kind == "saturated"}
    assert "pwm_2" in sat and "cap of 50000" in sat["pwm_2"].message
    assert sat["pwm_2"].spans[0] == pytest.approx((3.0, 3.2), abs=0.01)
    assert q.usable.all()                                          # its rotor speed is measured
    assert not q.command_usable[(t > 3.005) & (t < 3.39)].any() and q.command_usable[t < 2.75].all()
    # without rotor speeds the thrust comes from the command: the capped rows (and 0.2 s around) are left out
    q = check_quality(clean.drop(columns=[f"omega_{i}" for i in range(1, 5)]), rate_hz=RATE,
                      rotor_diameter=CF2_ROTOR_DIAMETER)
    assert [f.channel for f in q.findings if f.kind == "saturated"] == ["pwm_2"]
    assert not q.usable[(t > 3.005) & (t < 3.39)].any() and q.usable[t < 2.75].all() and q.usable[t > 3.45].all()


def test_a_rotor_speed_spike_costs_its_rows_and_many_spikes_the_channel():
    clean = _clean_frame()
    clean.iloc[2000, clean.columns.get_loc("omega_4")] = 6e6   # one eRPM reading of a nano-drone flight
    q = check_quality(clean, rate_hz=RATE, rotor_diameter=CF2_ROTOR_DIAMETER)
    spike = next(f for f in q.findings if f.kind == "spike")
    assert spike.channel == "omega_4" and spike.spans[0][0] == pytest.approx(4.0, abs=0.003)
    assert not q.usable[1995:2006].any() and q.usable[:1980].all() and not q.bad_channels
    clean.iloc[::50, clean.columns.get_loc("omega_4")] = 1e5     # 2 % of the rows: a broken channel
    q = check_quality(clean, rate_hz=RATE, rotor_diameter=CF2_ROTOR_DIAMETER)
    assert q.bad_channels == {"omega_4"} and q.usable.all()
