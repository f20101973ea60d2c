"""Benchmarks of the PWARX identification (ident.pwa.fit), on fixed seeds.

Prints one table per example. Columns: one-step FIT % on the training data
(identified / true model), the same on a fresh validation set of the same size,
misclassification % on the validation set (identified region's affine map is
not the true one), parameter error max_i ||theta_i_hat - theta_i|| / ||theta_i||,
chosen (fixed or auto) vs true number of regions and of parameter sets, fit
time; then the FIT gaps (true model's FIT minus the model's, in points):
``trGap`` on the training data, ``vaGap`` on the validation data, and the
decomposition of the validation gap: ``gTR`` with the TRUE regions and the
estimated parameters, ``gER`` with the estimated regions and the TRUE
parameters, ``gOr`` with the true parameters and the regions that the same
region classifier (:func:`ident.pwa.regions.fit_scores` with the ramp loss)
learns from the TRUE labels of
the training samples (the best this classifier can do from these
samples; a validation sample between two modes' training samples, at a jump,
is misplaced by any classifier consistent with the training data often enough
to cost several points at N = 1,000). Summaries give the worst and median
gaps. Then the rate dynamics (``--rates-only`` for just these): the pipeline's rate model on
held-back flights next to the constant predictor, linear ARX and the physics model of the vehicle
identified on the training flights (open loop, and with the disturbance state) and, for the 500 Hz
logs, the constant predictor at the latest gyro sample, at 1, 10 and 50 steps (every window of the
held-back flights), on the simulated sample logs and (with ``../shared/data``) leave-one-out over the jana
flights with working rotor speeds, and on the three whose motor 1 rotor speed drops out (jana24, 27, 30):
with the torque path's torques (the three working rotor speeds, motor 1 from its PWM through the speed
model) and with every torque from the PWMs (as a log without rotor speeds has them); each of the three
also alone.
Run: ``python -m benchmarks.pwa [--quick] [--skip-auto] [--no-real] [--pick-place-only] [--rates-only]
[--thorough] [--torque-delay SECONDS]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ident.metrics import fit_percent
from ident.pwa.examples import Example, match_modes, parameter_error, shared_parameters, three_mode
from ident.pwa.fit import identify_pwa
from ident.pwa.regions import fit_scores

SHARED = Path(__file__).resolve().parent.parent.parent / "shared" / "data"
HEADER = (f"{'example':<14}{'N':>7}{'sigma':>6}{'seed':>5}{'modes':>6}{'K':>3}{'sets':>5}"
          f"{'trFIT':>7}{'trTrue':>7}{'vaFIT':>7}{'vaTrue':>7}{'mis%':>6}{'perr':>7}{'time_s':>8}"
          f"{'trGap':>7}{'vaGap':>7}{'gTR':>7}{'gER':>7}{'gOr':>7}")


def _row(name: str, ex: Example, val: Example, sigma: float, seed: int, modes, true_k: int, true_sets: int) -> dict:
    t0 = time.perf_counter()
    fit = identify_pwa(ex.X, ex.Y, n_modes=modes, X_val=val.X, Y_val=val.Y, random_state=seed)
    elapsed = time.perf_counter() - t0
    m = fit.model
    th_hat = np.stack([md.theta[:, 0] for md in m.modes])
    mapped = match_modes(th_hat, ex.theta)[m.mode_of(val.X, extrapolate=True)]
    wrong = np.any(ex.theta[mapped] != ex.theta[val.region], axis=1)
    out = dict(
        name=name, N=ex.X.shape[0], sigma=sigma, seed=seed, modes=str(modes), K=m.n_modes, sets=fit.n_parameter_sets,
        tr=fit.train_fit_pct[0], trt=fit_percent(ex.Y, ex.y_true)[0], va=fit.validation_fit_pct[0],
        vat=fit_percent(val.Y, val.y_true)[0], mis=100 * wrong.mean(), perr=parameter_error(th_hat, ex.theta),
        time=elapsed, true_k=true_k, true_sets=true_sets,
    )
    Xa = np.c_[val.X, np.ones(val.X.shape[0])]
    nearest = th_hat[np.argmin(np.linalg.norm(ex.theta[:, None] - th_hat[None], axis=2), axis=1)]
    out["gtr"] = out["vat"] - fit_percent(val.Y, np.sum(Xa * nearest[val.region], axis=1)[:, None])[0]
    out["ger"] = out["vat"] - fit_percent(val.Y, np.sum(Xa * ex.theta[mapped], axis=1)[:, None])[0]
    out["gor"] = out["vat"] - fit_percent(val.Y, np.sum(Xa * ex.theta[_oracle_regions(ex, val)], axis=1)[:, None])[0]
    print(f"{name:<14}{out['N']:>7}{sigma:>6.2f}{seed:>5}{out['modes']:>6}{out['K']:>3}{out['sets']:>5}"
          f"{out['tr']:>7.2f}{out['trt']:>7.2f}{out['va']:>7.2f}{out['vat']:>7.2f}{out['mis']:>6.2f}"
          f"{out['perr']:>7.3f}{elapsed:>8.2f}{out['trt'] - out['tr']:>7.2f}{out['vat'] - out['va']:>7.2f}"
          f"{out['gtr']:>7.2f}{out['ger']:>7.2f}{out['gor']:>7.2f}", flush=True)
    return out


def _oracle_regions(ex: Example, val: Example) -> np.ndarray:
    """True region of each validation sample as predicted by the region classifier
    trained on the TRUE labels of the training samples (scaled as in identify_pwa)."""
    mean, scale = ex.X.mean(axis=0), ex.X.std(axis=0)
    Xs, Vs = (ex.X - mean) / scale, (val.X - mean) / scale
    near = ex.region[np.asarray(cKDTree(Xs).query(Xs, k=min(8, Xs.shape[0]))[1])]
    boundary = np.any(near != near[:, :1], axis=1)
    K = int(ex.region.max()) + 1
    W, b = fit_scores(Xs, ex.region, K, boundary=boundary, ramp=2.0)
    return np.argmax(Vs @ W.T + b, axis=1)


def _side_probability(pos: np.ndarray, neg: np.ndarray, V: np.ndarray, n_angles: int = 3600) -> np.ndarray:
    """For 2-D points: the fraction of the lines separating ``pos`` from ``neg`` that put each row of ``V``
    on the side of ``pos``, under a uniform prior over the lines' angle and offset (the version space)."""
    ang = np.linspace(0.0, 2.0 * np.pi, n_angles, endpoint=False)
    D = np.c_[np.cos(ang), np.sin(ang)]
    lo, hi = (neg @ D.T).max(axis=0), (pos @ D.T).min(axis=0)  # separating offsets: lo < -b < hi
    ok = hi > lo
    D, lo, hi = D[ok], lo[ok], hi[ok]
    frac = np.clip((hi - np.maximum(lo, V @ D.T)) / (hi - lo), 0.0, 1.0)  # V on pos side iff V.d > -b
    return 1.0 - (frac * (hi - lo)).sum(axis=1) / (hi - lo).sum()


def version_space(seeds) -> None:
    """The 3-mode example at N = 1,000, sigma = 0.1: how well ANY linear region boundary consistent with
    the TRUE training labels can do on validation data (true parameters, so only region placement counts).

    Each of the two true boundaries is a line in the (scaled) regressor plane; the lines that separate
    the training samples of the two regions form the version space. ``amb`` counts the validation
    samples on which these lines disagree (no method can place them from these samples); ``gAll`` is
    the validation FIT gap if all of them are misplaced, ``gGibbs`` the gap of the expected SSE of a
    line drawn at random from the version space, ``gCentre`` the gap of the majority vote (the
    Bayes-optimal placement under a uniform prior over the version space), ``gLP`` that of the
    max-margin LP alone and ``gOr`` that of the LP with the ramp loss (identify_pwa's region
    classifier), all from the true labels.
    """
    print("\nversion space of the region boundaries, 3-mode N=1000 sigma=0.1 (true labels, true parameters)")
    print(f"{'seed':>5}{'amb':>5}{'gAll':>7}{'gGibbs':>8}{'gCentre':>8}{'gLP':>7}{'gOr':>7}")
    rows = []
    for seed in seeds:
        ex, val = three_mode(1000, 0.1, seed), three_mode(1000, 0.1, seed + 100)
        mean, scale = ex.X.mean(axis=0), ex.X.std(axis=0)
        Xs, Vs = (ex.X - mean) / scale, (val.X - mean) / scale
        p0 = _side_probability(Xs[ex.region == 0], Xs[ex.region == 1], Vs)  # P(region 0 side of boundary 0|1)
        p2 = _side_probability(Xs[ex.region == 2], Xs[ex.region == 1], Vs)  # P(region 2 side of boundary 1|2)
        P = np.c_[p0, (1 - p0) * (1 - p2), (1 - p0) * p2]
        pred = np.c_[val.X, np.ones(val.X.shape[0])] @ ex.theta.T  # (M, 3) every true map
        vat = fit_percent(val.Y, val.y_true[:, None])[0]
        r2 = (val.Y - pred) ** 2
        sst = np.sum((val.Y - val.Y.mean()) ** 2)
        rows_ = np.arange(val.X.shape[0])
        amb = np.flatnonzero(P[rows_, val.region] < 1 - 1e-9)
        alt = np.argmax(np.where(np.eye(3, dtype=bool)[val.region], -1.0, P), axis=1)  # likeliest wrong region
        wrong = val.region.copy()
        wrong[amb] = alt[amb]
        g_all = vat - fit_percent(val.Y, pred[rows_, wrong][:, None])[0]
        g_gibbs = vat - 100 * (1 - np.sqrt(np.sum(P * r2) / sst))
        g_centre = vat - fit_percent(val.Y, pred[rows_, np.argmax(P, axis=1)][:, None])[0]
        W, b = fit_scores(Xs, ex.region, 3)
        g_lp = vat - fit_percent(val.Y, pred[rows_, np.argmax(Vs @ W.T + b, axis=1)][:, None])[0]
        g_or = vat - fit_percent(val.Y, pred[rows_, _oracle_regions(ex, val)][:, None])[0]
        rows.append((amb.size, g_all, g_gibbs, g_centre, g_lp, g_or))
        print(f"{seed:>5}{amb.size:>5}{g_all:>7.2f}{g_gibbs:>8.2f}{g_centre:>8.2f}{g_lp:>7.2f}{g_or:>7.2f}",
              flush=True)
    a = np.array(rows)

    def stats(col: int) -> str:
        return f"{a[:, col].mean():.2f}/{np.median(a[:, col]):.2f}/{a[:, col].max():.2f}"

    print(f"  summary version space: mean/median/worst gap: random consistent line {stats(2)}, centre "
          f"{stats(3)}, max-margin LP {stats(4)}, identify_pwa's classifier {stats(5)}; ambiguous "
          f"validation samples median {np.median(a[:, 0]):.0f} of 1000")


def _summary(rows: list[dict], label: str) -> None:
    if not rows:
        return
    mis = np.array([r["mis"] for r in rows])
    dtr = np.array([r["trt"] - r["tr"] for r in rows])
    dva = np.array([r["vat"] - r["va"] for r in rows])
    right = sum(r["K"] == r["true_k"] for r in rows)
    dec = {key: np.array([r[key] for r in rows]) for key in ("gtr", "ger", "gor")}
    print(f"  summary {label}: max mis {mis.max():.2f} %, worst train FIT gap {dtr.max():.2f}, "
          f"worst validation FIT gap {dva.max():.2f}, median validation gap {np.median(dva):.2f}, "
          f"right K {right}/{len(rows)}, max time {max(r['time'] for r in rows):.2f} s, "
          f"median train FIT gap {np.median(dtr):.2f}; validation gap worst/median with true regions "
          f"{dec['gtr'].max():.2f}/{np.median(dec['gtr']):.2f}, with true parameters "
          f"{dec['ger'].max():.2f}/{np.median(dec['ger']):.2f}, true parameters and regions from true labels "
          f"{dec['gor'].max():.2f}/{np.median(dec['gor']):.2f}")


def pick_and_place(path: Path, auto: bool = True) -> None:
    """Juloski et al.'s pick-and-place machine: decimate 10, na = nb = 2, 4800 train / 1200 validation.

    ``cpu_s`` is the CPU time of the whole identification (``time.process_time``);
    ``sim_va`` the FIT of the free-run simulation over the validation data.
    """
    import scipy.io

    d = scipy.io.loadmat(path)
    u = np.asarray(d["u"], dtype=float).ravel()[::10]
    y = np.asarray(d["y"], dtype=float).ravel()[::10]
    X = np.c_[y[1:-1], y[:-2], u[1:-1], u[:-2]]
    Y = y[2:, None]
    Xt, Yt, Xv, Yv = X[:4800], Y[:4800], X[4800:6000], Y[4800:6000]
    names = ("y", "y[-1]", "u", "u[-1]")
    print(f"\npick-and-place ({path.name}): decimated by 10, PWARX na = nb = 2, train 4800, validate 1200")
    print(f"{'modes':>6}{'K':>3}{'1step_tr':>10}{'1step_va':>10}{'sim_va':>8}{'cpu_s':>8}")
    for modes in (1, 2, 3, "auto") if auto else (1, 2, 3):
        t0 = time.process_time()
        fit = identify_pwa(Xt, Yt, n_modes=modes, regressors=names, outputs=("y",), X_val=Xv, Y_val=Yv)
        elapsed = time.process_time() - t0
        sim = fit.model.simulate(Xv[0], Xv[1:])
        print(f"{modes!s:>6}{fit.n_modes:>3}{fit.train_fit_pct[0]:>10.2f}{fit.validation_fit_pct[0]:>10.2f}"
              f"{fit_percent(Yv, sim)[0]:>8.2f}{elapsed:>8.2f}", flush=True)


def _rate_rows(label: str, train_logs: list[Path], held_logs: list[Path], *, thorough: bool,
               torques: str = "auto", description: str | None = None, torque_delay: float | None = None) -> dict:
    """Open-loop rate errors on held-back flights at 1, 10, 50 steps: constant, ARX, physics (open loop and with the
    disturbance state), quadid.

    quadid is the pipeline's model (:func:`quadid.pipeline.rates.fit_rates`): clustering, physical
    constraints, 50-step refinement, disturbance state and number of modes chosen on the *training*
    flights' multi-step score (the held-back flights are used for nothing but this table). The vehicle
    (rotor map, thrust coefficient, motor lags, inertias, the gyro's delay behind the torques) is identified
    on the training flights alone (:func:`quadid.pipeline.rates.rate_vehicle`, from ``description``: a
    vehicle description file, else the nominal CF2.1's frame); torques through its torque path
    (``torques="auto"``: rotor speeds where good, else PWM); the physics model is that vehicle's.
    """
    from ident.logs.readers import read_log
    from ident.vehicle.description import VehicleDescription, load_vehicle
    from ident.vehicle.sim import CF21_NOMINAL
    from quadid.pipeline import rates

    logs = [read_log(p) for p in train_logs + held_logs]
    given = load_vehicle(description) if description else VehicleDescription.from_nominal(CF21_NOMINAL)
    vehicle = rates.rate_vehicle(logs[: len(train_logs)], given, CF21_NOMINAL, torque_delay_s=torque_delay,
                                 torque_source=torques)
    regressors = rates.regressors_for(logs)
    designs = [rates.design([g], vehicle.description, 100 * i, regressors, torques, vehicle.torque_delay)
               for i, g in enumerate(logs)]
    train = rates.RateDesign.stack(designs[: len(train_logs)])
    held = rates.RateDesign.stack(designs[len(train_logs):])
    options = rates.THOROUGH if thorough else rates.RateOptions()
    t0 = time.process_time()
    fit = rates.fit_rates(train, None, vehicle.J, options=options, mass=vehicle.params.m)
    fit_s = time.process_time() - t0
    X_held = rates.model_regressors(fit.model, held, fit.selection["observer_window"])
    errors = rates.prediction_errors(fit, train, held, X_held, vehicle.params)
    print(f"\nrate dynamics, {label}: train {', '.join(p.name for p in train_logs)} ({len(train.X)} rows), "
          f"held back {', '.join(p.name for p in held_logs)} ({len(held.X)} rows); torques "
          + ", ".join(f"{Path(s).name} {t}" for s, t in zip(train.sources + held.sources,
                                                            train.torque_sources + held.torque_sources)))
    print(f"  vehicle identified on the training flights: J / nominal "
          f"{', '.join(f'{j:.2f}' for j in vehicle.params.J / CF21_NOMINAL.J)} (bounds on the {vehicle.J_from}), "
          f"k_f {vehicle.description.thrust_coefficient or float('nan'):.3g}, torque delay "
          f"{1e3 * vehicle.torque_delay:.1f} ms ({vehicle.torque_delay_from})")
    print(f"  quadid: {fit.model.n_modes} mode(s), observer {fit.selection['observer_window']}, fit {fit_s:.1f} s CPU; "
          + "; ".join(f"mode {i}: radius {m['spectral_radius']:.3f}, J/J_reference "
                      f"{', '.join(f'{x:.2f}' for x in m['J_ratio'])}" for i, m in enumerate(rates.physics_summary(fit))))
    print(f"  {'model':<20}{'err 1':>8}{'err 10':>8}{'err 50':>8}{'/c 1':>7}{'/c 10':>7}{'/c 50':>7}"
          f"   RMS p, q, r / constant at 1 | 10 | 50 steps")
    for name, e in errors["models"].items():
        rms = " | ".join(", ".join(f"{x:.2f}" for x in row) for row in e["rms_ratio_to_constant"])
        print(f"  {name:<20}" + "".join(f"{x:>8.4f}" for x in e["omega_error"])
              + "".join(f"{x:>7.3f}" for x in e["ratio_to_constant"]) + f"   {rms}", flush=True)
    if len(errors["per_flight"]) > 1:
        print("  quadid / constant at 1, 10, 50 steps per held-back flight: " + "; ".join(
            f"{Path(n).name} {', '.join(f'{x:.3f}' for x in e['ratio_to_constant'])}"
            for n, e in errors["per_flight"].items()))
    return errors


def _rates(args: argparse.Namespace) -> None:
    root = Path(__file__).resolve().parent.parent
    logs = root / "logs"
    if (logs / "cf21-chirp.usd").exists():
        _rate_rows("simulated CF2.1 (logs/)", [logs / "cf21-chirp.usd"], [logs / "cf21-multisine.usd"],
                   thorough=args.thorough)
    usd = SHARED / "flights" / "usd"
    if args.no_real or not usd.is_dir():
        return
    jana = str(root / "models" / "vehicle-cf21-jana.json")
    good = [usd / n for n in ("jana00", "jana02", "jana05", "jana11")]
    summary = []
    for held in good:
        errors = _rate_rows("real jana CF2.1 (leave one out)", [p for p in good if p != held], [held],
                            thorough=args.thorough, description=jana, torque_delay=args.torque_delay)
        summary.append((held.name, {k: v["ratio_to_constant"] for k, v in errors["models"].items()}))
    # on the later flights motor 1's rotor speed drops out: the torque path takes its PWM through the speed model
    # there; then every log's torques from the PWMs, as a log without rotor speeds has them
    later = [usd / n for n in ("jana24", "jana27", "jana30")]
    for label, torques, name in (("rotor speeds, motor 1 from its PWM", "auto", "jana24+27+30"),
                                 ("torques from the PWMs", "pwm", "jana24+27+30 (PWM)")):
        errors = _rate_rows(f"real jana CF2.1, {label}", good, later, thorough=args.thorough, torques=torques,
                            description=jana, torque_delay=args.torque_delay)
        summary.append((name, {k: v["ratio_to_constant"] for k, v in errors["models"].items()}))
        summary.extend((f"  {Path(n).name}", {"quadid": e["ratio_to_constant"]}) for n, e in errors["per_flight"].items())
    print("\n  summary, held-back jana flight: error / constant at 1, 10, 50 steps")
    for name, table in summary:
        print(f"  {name}: " + "; ".join(f"{m} {', '.join(f'{x:.3f}' for x in r)}" for m, r in table.items()
                                       if m != "constant"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer seeds and sizes")
    ap.add_argument("--skip-auto", action="store_true", help="skip the --modes auto runs")
    ap.add_argument("--no-real", action="store_true", help="skip the real data (pick-and-place, flights)")
    ap.add_argument("--rates-only", action="store_true", help="only the rate-dynamics comparison")
    ap.add_argument("--thorough", action="store_true", help="rates: the pipeline's heavier refinement settings")
    ap.add_argument("--torque-delay", type=float, default=None, metavar="SECONDS",
                    help="rates: the gyro's delay behind the torques [identified on the training flights]")
    ap.add_argument("--pick-place-only", action="store_true", help="only the real pick-and-place data")
    ap.add_argument("--version-space", type=int, metavar="SEEDS", default=0,
                    help="only the version-space analysis of the 3-mode example's boundaries, on SEEDS seeds")
    args = ap.parse_args()
    seeds = range(3) if args.quick else range(10)
    mat = SHARED / "pwa" / "pick_place_headdata_1v6.mat"
    if args.rates_only:
        _rates(args)
        return
    if args.pick_place_only:
        pick_and_place(mat, auto=not args.skip_auto)
        return
    if args.version_space:
        version_space(range(args.version_space))
        return

    print("3-mode PWARX example (Ferrari-Trecate et al. 2003), fixed K = 3")
    print(HEADER)
    for sigma in (0.05, 0.1, 0.3):
        rows = [_row("3-mode", three_mode(1000, sigma, s), three_mode(1000, sigma, s + 100), sigma, s, 3, 3, 3)
                for s in seeds]
        _summary(rows, f"N=1000 sigma={sigma}")
    for n in ((200, 100_000) if args.quick else (200, 10_000, 100_000)):
        rows = [_row("3-mode", three_mode(n, 0.1, s), three_mode(n, 0.1, s + 100), 0.1, s, 3, 3, 3)
                for s in (seeds if n <= 10_000 else range(2))]
        _summary(rows, f"N={n} sigma=0.1")

    print("\nshared-parameter 1-D example (two modes, three regions), fixed K = 3")
    print(HEADER)
    for n in (70, 300):
        rows = [_row("shared", shared_parameters(n, s), shared_parameters(n, s + 100), 0.1, s, 3, 3, 2) for s in seeds]
        _summary(rows, f"N={n}")

    if not args.skip_auto:
        print("\n--modes auto (BIC, K = 1..5)")
        print(HEADER)
        rows = [_row("3-mode", three_mode(1000, 0.1, s), three_mode(1000, 0.1, s + 100), 0.1, s, "auto", 3, 3)
                for s in seeds]
        _summary(rows, "3-mode N=1000 sigma=0.1 auto")
        for n in (70, 300):
            rows = [_row("shared", shared_parameters(n, s), shared_parameters(n, s + 100), 0.1, s, "auto", 3, 2)
                    for s in seeds]
            _summary(rows, f"shared N={n} auto")

    if not args.no_real and mat.exists():
        pick_and_place(mat, auto=not args.skip_auto)
    _rates(args)


if __name__ == "__main__":
    main()
