"""Reachability benchmark: wall time and tightness of the flowpipes.

Prints three tables (format kept stable):

1. The nominal rate loop, MC1 and MC4, both initial sets, with the
   boundedness monitor and with the target ``|p| <= 0.3`` after ``T = 1``:
   verdict, wall time, symbolic states, fixpoint index, p-extent of the
   flowpipe vs that of 1000 sampled nonlinear trajectories (ratio), the
   last period's p bound.
2. The interval variant (``B_i`` in ``[-1, 1]^3`` as inputs) over 5 s from the
   second initial set, by this engine and, when it imports, by Hylaa 2.0.2
   (``pip install hylaa==2.0.2 swiglpk==5.0.10``) on the same model with the
   same step, Hylaa asked for the p-range of every step as this engine gives
   it; the time ratio is printed.
3. Sampled PWA closed loops with 2, 4, 8 and 16 regions.
4. The Crazyflie firmware's rate PID at 500 Hz on the nominal CF2.1 rigid body
   (``reach.solve.verify_firmware``): verdict, CPU time, the flowpipe's p, q, r
   extents against those of simulated firmware trajectories (corners and
   random points, ``ident.vehicle.firmware_pid.simulate_firmware_loop``), and
   how many simulated trajectories hit the integral clamp, the int16 output
   saturation, the THRUST_MIN cut-off and the PWM cap.

Run: ``python -m benchmarks.reach [--no-hylaa] [--hylaa-step 0.01]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ident.vehicle.control import design_rate
from ident.pwa.model import PWAModel
from ident.pwa.examples import slab_rate_model
from reach.algorithms import TaylorZonotope
from reach.continuous import AffineInclusion, flowpipe
from reach.controller import pwa_loop, rate_loop
from reach.sets import Box
from reach.solve import simulate_pwa_loop, verify_nominal, verify_pwa

J = np.array([9.0360e-6, 9.1268e-6, 1.9368e-5])
GAINS = design_rate(J)
LOOP = rate_loop(J, GAINS)
SETS = {"set1": "p=-1:1,q=-1:1,r=-1:1", "set2": "p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9"}
SET2_BOX = Box([0.5, -0.8, 0.7, 0, 0, 0], [0.7, -0.6, 0.9, 0, 0, 0])


def sampled_p_extent(X0: Box, duration: float, n: int = 1000, dt: float = 1e-3, seed: int = 0) -> tuple[float, float]:
    """Min and max of p over ``n`` nonlinear trajectories (corners included) by RK4."""
    rng = np.random.default_rng(seed)
    X = X0.lo + rng.random((n, 6)) * (X0.hi - X0.lo)
    corners = np.array([[(b >> i) & 1 for i in range(3)] for b in range(8)], dtype=float)
    X[:8, :3] = X0.lo[:3] + corners * (X0.hi[:3] - X0.lo[:3])
    lo, hi = X[:, 0].min(), X[:, 0].max()
    for _ in range(int(round(duration / dt))):
        k1 = LOOP.rhs(X)
        k2 = LOOP.rhs(X + 0.5 * dt * k1)
        k3 = LOOP.rhs(X + 0.5 * dt * k2)
        k4 = LOOP.rhs(X + dt * k3)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        lo, hi = min(lo, X[:, 0].min()), max(hi, X[:, 0].max())
    return float(lo), float(hi)


def table_nominal() -> None:
    print("# 1. nominal rate loop, McCormick relaxation (step 2 ms)")
    print(f"{'relax':<6} {'set':<5} {'monitor':<18} {'verdict':<8} {'wall_s':>7} {'states':>6} {'fixpt':>5} "
          f"{'p_ext_fp':>9} {'p_ext_sim':>9} {'ratio':>6} {'p_last_hi':>10}")
    for relax in ("mc1", "mc4"):
        for set_name, x0 in SETS.items():
            for monitor in ("bounded", "target:p=-0.3:0.3"):
                t = time.perf_counter()
                v = verify_nominal(J, relax, x0, monitor, period=1.0)
                wall = time.perf_counter() - t
                fp_lo, fp_hi = v.bounds["p"]
                s_lo, s_hi = sampled_p_extent(v.initial, float(v.flowpipe.t_hi[-1]))
                ratio = (fp_hi - fp_lo) / (s_hi - s_lo)
                print(f"{relax:<6} {set_name:<5} {monitor:<18} {v.verdict:<8} {wall:7.3f} {v.symbolic_states:6d} "
                      f"{str(v.fixpoint_index):>5} {fp_hi - fp_lo:9.4f} {s_hi - s_lo:9.4f} {ratio:6.3f} "
                      f"{v.bounds_last_period['p'][1]:10.3g}")


def interval_variant(step: float, horizon: float = 5.0):
    """This engine on the interval variant: (wall time, p_lo, p_hi)."""
    system = AffineInclusion(LOOP.A, LOOP.E, np.zeros(6), LOOP.names, w_lo=-np.ones(3), w_hi=np.ones(3))
    t = time.perf_counter()
    seg, _ = flowpipe(system, SET2_BOX.to_zonotope(), 0.0, int(round(horizon / step)), TaylorZonotope(step=step))
    return time.perf_counter() - t, float(seg.lo[:, 0].min()), float(seg.hi[:, 0].max())


def hylaa_interval_variant(step: float, horizon: float = 5.0):
    """Hylaa 2.0.2 on the same model: (wall time, p_lo, p_hi) of its per-step sets, or None if not installed."""
    try:
        from hylaa import lputil
        from hylaa.core import Core
        from hylaa.hybrid_automaton import HybridAutomaton
        from hylaa.settings import HylaaSettings, PlotSettings
        from hylaa.stateset import StateSet
    except ImportError:
        return None
    ha = HybridAutomaton()
    mode = ha.new_mode("loop")
    mode.set_dynamics(np.array(LOOP.A))
    mode.set_inputs(np.array(LOOP.E), np.vstack([np.eye(3), -np.eye(3)]), np.ones(6))
    init = lputil.from_box(list(zip(SET2_BOX.lo, SET2_BOX.hi)), mode)
    settings = HylaaSettings(step, horizon)
    settings.stdout = HylaaSettings.STDOUT_NONE
    settings.plot.plot_mode = PlotSettings.PLOT_NONE
    settings.plot.store_plot_result = True  # so that Hylaa computes every step's set in (t, p)
    settings.plot.xdim_dir = None
    settings.plot.ydim_dir = 0
    settings.plot.num_angles = 4
    t = time.perf_counter()
    result = Core(ha, settings).run([StateSet(init, mode)])
    wall = time.perf_counter() - t
    ps = np.concatenate([np.asarray(obj[0], dtype=float)[:, 1] for obj in result.plot_data.mode_to_obj_list[0]["loop"]])
    return wall, float(ps.min()), float(ps.max())


def table_interval(hylaa: bool, hylaa_step: float) -> None:
    print("\n# 2. interval variant: B in [-1, 1]^3 as inputs, 5 s, initial set 2")
    print(f"{'tool':<8} {'step':>7} {'wall_s':>8} {'p_lo':>9} {'p_hi':>9} {'speedup':>8}")
    ours = {h: interval_variant(h) for h in sorted({hylaa_step, 2e-3, 1e-3})}
    for h, (wall, lo, hi) in ours.items():
        print(f"{'quadid':<8} {h:7.4f} {wall:8.3f} {lo:9.4f} {hi:9.4f} {'':>8}")
    res = hylaa_interval_variant(hylaa_step) if hylaa else None
    if res is None:
        print(f"{'hylaa':<8} {'(not run: not installed or --no-hylaa)':>44}")
        return
    wall, lo, hi = res
    print(f"{'hylaa':<8} {hylaa_step:7.4f} {wall:8.3f} {lo:9.4f} {hi:9.4f} {wall / ours[hylaa_step][0]:8.1f}")
    print(f"time ratio hylaa / quadid at step {hylaa_step:g} s: {wall / ours[hylaa_step][0]:.1f}x "
          f"(Hylaa's sets are at the step instants only; quadid's cover every time interval)")


def rate_pwa(n_regions: int = 2, dt: float = 0.01, residual: float = 1e-3) -> PWAModel:
    """The slab rate model of :func:`ident.pwa.examples.slab_rate_model` on the paper's J."""
    return slab_rate_model(n_regions, J, dt, residual)


def table_pwa() -> None:
    print("\n# 3. sampled PWA loop (dt = 10 ms, residual 1e-3, vbat in [3.5, 4.2]), initial set 2, T = 0.5 s")
    print(f"{'regions':>7} {'verdict':<8} {'wall_s':>7} {'states':>6} {'fixpt':>5} {'p_ext_fp':>9} "
          f"{'p_ext_sim':>9} {'ratio':>6}")
    for n in (2, 4, 8, 16):
        model = rate_pwa(n)
        t = time.perf_counter()
        v = verify_pwa(model, GAINS, SETS["set2"], "bounded", period=0.5)
        wall = time.perf_counter() - t
        loop = pwa_loop(model, GAINS)
        X0 = v.initial
        rng = np.random.default_rng(0)
        Z0 = X0.lo + rng.random((1000, X0.dim)) * (X0.hi - X0.lo)
        Z = simulate_pwa_loop(loop, Z0, int(round(v.flowpipe.t_hi[-1] / loop.dt)), rng, "extreme")
        s_ext = np.nanmax(Z[..., 0]) - np.nanmin(Z[..., 0])
        fp_ext = v.bounds["p"][1] - v.bounds["p"][0]
        print(f"{n:7d} {v.verdict:<8} {wall:7.3f} {v.symbolic_states:6d} {str(v.fixpoint_index):>5} "
              f"{fp_ext:9.4f} {s_ext:9.4f} {fp_ext / s_ext:6.3f}")


def table_firmware(n_sim: int = 2000) -> None:
    from dataclasses import replace

    from ident.modelio import load_model
    from ident.vehicle.firmware_pid import FirmwareRateGains, MotorModel, simulate_firmware_loop
    from reach.solve import verify_firmware

    cf21 = load_model("models/crazyflie21-nominal.json")
    low = replace(MotorModel(), vbat_range=(3.0, 3.1))
    cases = [
        ("default set, bounded", None, None, None, MotorModel()),
        ("set2, bounded", SETS["set2"], None, None, MotorModel()),
        ("set2, target 0.3", SETS["set2"], "target:p=-0.3:0.3,q=-0.3:0.3,r=-0.3:0.3", None, MotorModel()),
        ("saturating, 1 s", "p=1.4:1.5,q=-1.5:-1.4,r=-0.05:0.05,I_roll=-33.3:-32.5,I_pitch=32.5:33.3,I_yaw=-5:5",
         None, 1.0, low),
    ]
    print("\n# 4. firmware rate PID (500 Hz, CF2 defaults) on crazyflie21-nominal, rotor lag 0.03 s")
    print(f"{'case':<22} {'verdict':<8} {'cpu_s':>6} {'p_fp/sim':>9} {'q_fp/sim':>9} {'r_fp/sim':>9} "
          f"{'clamp':>6} {'int16':>6} {'pwm0':>6} {'cap':>6}")
    for name, x0, monitor, horizon, motors in cases:
        box = {k: (-3.0, 3.0) for k in "pqr"} if horizon else None
        t = time.process_time()
        v = verify_firmware(cf21, x0=x0, monitor=monitor or "bounded", horizon=horizon, motors=motors, box=box)
        cpu = time.process_time() - t
        lo, hi = v.initial.lo[:6], v.initial.hi[:6]
        rng = np.random.default_rng(0)
        starts = lo + rng.random((n_sim, 6)) * (hi - lo)
        starts[:64] = lo + np.array([[(b >> i) & 1 for i in range(6)] for b in range(64)]) * (hi - lo)
        trace = simulate_firmware_loop(cf21, FirmwareRateGains(), motors, starts[:, :3], float(v.flowpipe.t_hi[-1]),
                                       integral0=starts[:, 3:], substeps=2,
                                       vbat=rng.uniform(*motors.vbat_range, (int(round(v.flowpipe.t_hi[-1] / 2e-3)),
                                                                             n_sim)))
        sim = trace.omega.max(axis=(0, 1)) - trace.omega.min(axis=(0, 1))
        ratios = [(v.bounds[a][1] - v.bounds[a][0]) / s for a, s in zip("pqr", sim)]
        hits = [int(h.sum()) for h in (trace.hit_integral_clamp, trace.hit_int16, trace.hit_pwm_low,
                                       trace.hit_pwm_cap)]
        print(f"{name:<22} {v.verdict:<8} {cpu:6.2f} " + " ".join(f"{r:9.3f}" for r in ratios) + " "
              + " ".join(f"{h:6d}" for h in hits))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-hylaa", action="store_true", help="skip the Hylaa run")
    parser.add_argument("--hylaa-step", type=float, default=0.01, help="step of the Hylaa comparison [s]")
    args = parser.parse_args()
    table_nominal()
    table_interval(not args.no_hylaa, args.hylaa_step)
    table_pwa()
    table_firmware()


if __name__ == "__main__":
    main()
