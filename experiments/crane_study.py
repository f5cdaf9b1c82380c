"""The gantry-crane study: the slides' runs, gain tuning and the elastic-cable sweep.

Uses only the public API (``difffun.crane``), as a user would. Run::

    python experiments/crane_study.py [--out results/crane_study] [--quick]

It prints every figure it measures and writes ``study.json`` and PNG figures to the
output folder (each file atomically, after all computation). ``--quick`` uses fewer
tuning steps and a coarser sweep (for a smoke run).

Sections:

1. Linearisation about the target: the slowest-mode decay rate (spectral abscissa) of
   the closed loop for the default gains, and on a grid of the two cart-loop
   coefficients, which is how the defaults were chosen.
2. The slides' runs 1-3 with the default gains (crane.md's convergence criteria).
3. Tuning over payload masses 0.5, 1, 2 kg on the transport task, under |F_x| < 15 N
   and |τ| < 1.5 N m; and the same tuning on run 2's initial swing of 30°.
4. The rigid-cable gains on the elastic cable: E·A sweep and the stiffness below which
   the slides' criteria fail.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import difffun  # noqa: F401  (float64)
import difffun.crane as crane

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import write_artefact  # noqa: E402


def _write_json(path, data):
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2, default=lambda v: None)
        f.write("\n")
    os.replace(tmp, path)


def _clean(obj):
    """inf/NaN to None for JSON."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def closed_loop_decay_rate(params, gains, target):
    """−max Re λ of the closed loop's Jacobian at the target (1/s)."""
    q_star = crane.target_configuration(params, target)

    def field(y):
        q, p = y[:3], y[3:]
        u = crane.control(params, gains, target, q, p)
        qdot, pdot = crane.hamiltonian_dynamics(params, q, p, u)
        return jnp.concatenate([qdot, pdot])

    jac = jax.jacobian(field)(jnp.concatenate([q_star, jnp.zeros(3)]))
    return float(-np.max(np.linalg.eigvals(np.asarray(jac)).real))


def _scaled_gains(params, target, a, b):
    d = crane.default_gains(params, target)
    mass = params.cart_mass + params.payload_mass
    w2 = params.gravity / target[1]
    k_v = np.asarray(d.K_v).copy()
    k_v[0, 0] = b * float(mass * jnp.sqrt(w2))
    return crane.CraneGains(K_x=a * mass * w2, K_phi=d.K_phi, K_v=k_v)


def section_linear():
    print("\n== 1. linearisation about the target (slowest-mode decay rate, 1/s) ==")
    out = {}
    for n in (1, 2, 3):
        run = crane.slide_run(n)
        rate = closed_loop_decay_rate(
            run.params, crane.default_gains(run.params, run.target), run.target
        )
        out[f"run_{n}_default"] = rate
        print(f"run {n}: default gains decay rate {rate:.3f} 1/s")
    grid = {}
    a_values = (0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 1.0)
    b_values = (0.3, 0.45, 0.6, 0.65, 0.8)
    print("K_x = a (M+m) g/l*, K_v[0,0] = b (M+m) sqrt(g/l*); worst of runs 2 and 3:")
    print("   a \\ b " + " ".join(f"{b:6.2f}" for b in b_values))
    for a in a_values:
        row = []
        for b in b_values:
            rates = []
            for n in (2, 3):
                run = crane.slide_run(n)
                rates.append(
                    closed_loop_decay_rate(
                        run.params,
                        _scaled_gains(run.params, run.target, a, b),
                        run.target,
                    )
                )
            row.append(min(rates))
            grid[f"{a},{b}"] = min(rates)
        print(f"  {a:5.2f}   " + " ".join(f"{r:6.3f}" for r in row))
    out["grid_worst_of_runs_2_3"] = grid
    return out


def section_slides(out_dir):
    print("\n== 2. the slides' runs with the default gains ==")
    results, figures = {}, []
    for n in (1, 2, 3):
        run = crane.slide_run(n)
        gains = crane.default_gains(run.params, run.target)
        t0 = time.perf_counter()
        sol = crane.simulate(run, gains, t1=25.0, n_samples=2501)
        wall = time.perf_counter() - t0
        m = crane.metrics(sol).to_dict()
        late = np.asarray(sol.t) >= 20.0
        after20 = {
            "x_error_m": float(np.max(np.abs(np.asarray(sol.x)[late] - run.target[0]))),
            "l_error_m": float(np.max(np.abs(np.asarray(sol.l)[late] - run.target[1]))),
            "theta_deg": float(np.degrees(np.max(np.abs(np.asarray(sol.theta)[late])))),
        }
        ok = (
            after20["x_error_m"] < 1e-3
            and after20["l_error_m"] < 1e-3
            and after20["theta_deg"] < 0.1
        )
        results[str(n)] = {
            "metrics": m,
            "max_error_after_20s": after20,
            "converged": ok,
            "gains": gains.to_dict(),
            "wall_s": wall,
        }
        a = after20
        print(
            f"run {n}: settling {m['settling_time']:.2f} s, max swing "
            f"{math.degrees(m['max_swing']):.1f} deg, after 20 s max |x-x*| "
            f"{a['x_error_m']:.2e} m, |l-l*| {a['l_error_m']:.2e} m, |theta| "
            f"{a['theta_deg']:.2e} deg -> {'OK' if ok else 'FAIL'}; peak |F_x| "
            f"{m['peak_force']:.1f} N, |tau| {m['peak_torque']:.2f} N m, min tension "
            f"{m['min_tension']:.2f} N, H_d max increase {m['hd_max_increase']:.1e} J"
        )
        figures.append(
            (sol, os.path.join(out_dir, f"slide_run_{n}.png"), f"slide run {n}")
        )
    return results, figures


def _tuning_case(name, task, steps, out_dir):
    limits = crane.TRANSPORT_LIMITS
    nominal = jax.tree_util.tree_map(lambda a: a[1], task)
    start = crane.default_gains(nominal.params, nominal.target)
    t0 = time.perf_counter()
    result = crane.tune(start, task, limits, steps=steps)
    wall = time.perf_counter() - t0
    defaults = jax.vmap(lambda s: crane.default_gains(s.params, s.target))(task)
    before = crane.evaluate_gains(defaults, task, limits).raise_if_failed()
    after = crane.evaluate_gains(result.gains, task, limits).raise_if_failed()
    mb, ma = crane.metrics(before).to_dict(), crane.metrics(after).to_dict()
    worst_b, worst_a = max(mb["settling_time"]), max(ma["settling_time"])
    first, best = float(result.losses[0]), float(jnp.min(result.losses))
    print(f"{name}: {steps} Adam steps in {wall:.0f} s; loss {first:.3f} -> {best:.3f}")
    for i, mass in enumerate(crane.TUNING_MASSES):
        b = {k: v[i] for k, v in mb.items()}
        a = {k: v[i] for k, v in ma.items()}
        print(
            f"  m = {mass} kg: settling {b['settling_time']:.2f} s -> "
            f"{a['settling_time']:.2f} s; max swing "
            f"{math.degrees(b['max_swing']):.1f} -> {math.degrees(a['max_swing']):.1f}"
            f" deg; peak |F_x| {b['peak_force']:.2f} / {a['peak_force']:.2f} N; "
            f"|tau| {b['peak_torque']:.3f} / {a['peak_torque']:.3f} N m; "
            f"min tension {b['min_tension']:.2f} / {a['min_tension']:.2f} N"
        )
    cut = 1 - worst_a / worst_b
    print(
        f"  worst settling time {worst_b:.2f} s -> {worst_a:.2f} s "
        f"({100 * cut:.1f} % cut)"
    )
    print(f"  tuned gains: {result.gains.to_dict()}")
    figures = []
    for i, mass in enumerate(crane.TUNING_MASSES):
        pick = lambda s, i=i: jax.tree_util.tree_map(lambda a: a[i], s)  # noqa: E731
        figures.append(
            (
                {"default gains": pick(before), "tuned gains": pick(after)},
                os.path.join(out_dir, f"{name}_m{mass:g}kg.png"),
                f"{name}, m = {mass} kg",
            )
        )
    return {
        "steps": steps,
        "wall_s": wall,
        "start_gains": start.to_dict(),
        "tuned_gains": result.gains.to_dict(),
        "losses": np.asarray(result.losses).tolist(),
        "default": mb,
        "tuned": ma,
        "worst_settling_default": worst_b,
        "worst_settling_tuned": worst_a,
        "cut": cut,
    }, figures


def section_tuning(steps, out_dir):
    print(
        "\n== 3. tuning over payload masses 0.5, 1, 2 kg "
        "(|F_x| < 15 N, |tau| < 1.5 N m) =="
    )
    transport, f1 = _tuning_case("transport", crane.transport_task(), steps, out_dir)
    swing, f2 = _tuning_case(
        "swing30",
        crane.transport_task(initial=(math.radians(30.0), 1.5, 0.9)),
        steps,
        out_dir,
    )
    return {"transport": transport, "initial_swing_30deg": swing}, f1 + f2


def _criteria(sol, target):
    late = np.asarray(sol.t) >= 20.0
    return (
        float(np.max(np.abs(np.asarray(sol.x)[late] - target[0]))),
        float(np.max(np.abs(np.asarray(sol.l)[late] - target[1]))),
        float(np.degrees(np.max(np.abs(np.asarray(sol.theta)[late])))),
    )


def section_elastic(n_grid):
    print("\n== 4. the rigid-cable gains on an elastic cable (sigma = 20 N s/m) ==")
    out = {}
    for n in (1, 2, 3):
        run = crane.slide_run(n)
        gains = crane.default_gains(run.params, run.target)
        weight = float(run.params.payload_mass * run.params.gravity)

        def evaluate(ea, run=run, gains=gains):
            sol = crane.simulate(
                run,
                gains,
                t1=25.0,
                n_samples=2501,
                throw=False,
                cable=crane.ElasticCable(axial_stiffness=ea, damping=20.0),
            )
            x_err, l_err, th = _criteria(sol, np.asarray(run.target))
            m = crane.metrics(sol)
            return dict(
                ok_solver=bool(sol.ok),
                x_err=x_err,
                l_err=l_err,
                theta_deg=th,
                min_tension=float(m.min_tension),
                passes=bool(sol.ok) and x_err < 1e-3 and l_err < 1e-3 and th < 0.1,
                swing_and_cart_converge=bool(sol.ok) and x_err < 1e-3 and th < 0.1,
            )

        sweep = {}
        for ea in np.geomspace(10.0, 1e6, n_grid):
            sweep[float(ea)] = evaluate(float(ea))
        # bisection on log EA for the crane.md criteria
        lo, hi = 10.0, 1e6
        for _ in range(20):
            mid = math.sqrt(lo * hi)
            if evaluate(mid)["passes"]:
                hi = mid
            else:
                lo = mid
        static = weight * (run.target[1] + 1e-3) / 1e-3
        # where swing and cart stop converging (ignoring the length offset)
        lo2, hi2 = 1.0, 1e6
        for _ in range(20):
            mid = math.sqrt(lo2 * hi2)
            if evaluate(mid)["swing_and_cart_converge"]:
                hi2 = mid
            else:
                lo2 = mid
        out[str(n)] = {
            "sweep": sweep,
            "threshold_EA_N": hi,
            "static_stretch_prediction_EA_N": float(static),
            "swing_and_cart_threshold_EA_N": hi2,
        }
        print(
            f"run {n}: criteria (|x-x*|, |l-l*| < 1 mm, |theta| < 0.1 deg after 20 s) "
            f"fail below EA = {hi:.4g} N; the static stretch l* m g/(EA - m g) "
            f"reaches 1 mm at {float(static):.4g} N; swing and cart alone stop "
            "converging below "
            f"EA = {hi2:.3g} N"
        )
        for ea, r in sweep.items():
            print(
                f"    EA {ea:9.3g} N: |l-l*| {r['l_err']:.2e} m, "
                f"|x-x*| {r['x_err']:.2e} m, |theta| {r['theta_deg']:.2e} deg, "
                f"min tension {r['min_tension']:.2f} N"
                f" -> {'OK' if r['passes'] else 'fail'}"
            )
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join("results", "crane_study"))
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--artefact", default=os.path.join("experiments", "results",
                                                           "crane_study.json"),
                        help="the committed result JSON (with provenance)")
    args = parser.parse_args(argv)
    steps = 5 if args.quick else 150
    n_grid = 5 if args.quick else 11
    study = {"linear": section_linear()}
    study["slides"], fig_runs = section_slides(args.out)
    study["tuning"], fig_tune = section_tuning(steps, args.out)
    study["elastic"] = section_elastic(n_grid)
    for sol, path, title in fig_runs:
        crane.plot_run(sol, path, title=title)
    for named, path, title in fig_tune:
        crane.plot_comparison(named, path, title=title)
    _write_json(os.path.join(args.out, "study.json"), _clean(study))
    if not args.quick:
        write_artefact(args.artefact, _clean(study))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
