"""The tuning study of issue 3, from the public API.

Paper preset, 3 m/s, scenarios = cases A, B, C × passengers_1 ∈ {0, 75, 150}; the law is
imposed on car 1 through the paper's planner; metrics over the whole 24 s run.

1. Per case: one law for each of A, B, C (robust over the three loads), minimising the
   worst peak car acceleration with both cars stopping within 18 m, both wire tensions
   ≥ 5 kN and a residual oscillation ≤ 5 mm.
2. One law for all nine scenarios, same problem.
3. The shortest comfortable stop: peak car acceleration ≤ 0.5 m/s² and peak jerk
   ≤ 1 m/s³ in all nine scenarios.

Method, for each problem: a forward-only search over a small family of designed
deceleration shapes (a fast start, optionally ZV-shaped at a wire-span frequency and
smoothed over ``eps`` seconds, a plateau, and a long smooth ramp-down of ``tau`` seconds,
which lets the friction release at the stop happen while the car still moves; see
``design_shape``), each fitted by a ``FreeFormStop`` of N coefficients
(``fit_free_form_stop``) that stops in exactly the given distance; then gradient
fine-tuning of all N coefficients and the distance with ``tune`` (Adam, cosine decay)
from the best feasible design. Every figure is measured by simulation at a 10 ms grid.

Usage: python experiments/tune_deceleration.py [--steps N] [--coefficients N] [--out DIR]
Writes DIR/study.json, the before/after figure for case A and convergence plots.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

import difffun as df
from difffun._io import write_json
from difffun._tune import (
    fit_free_form_stop,
    min_peak_acceleration_problem,
    run_batch,
    shortest_stop_problem,
    stack_scenarios,
    tune,
)
from difffun.plotting import plot_before_after, plot_convergence

LOADS = (0.0, 75.0, 150.0)
V0 = 3.0
# The design family searched before the gradient tuning: (shaper, ω_d rad/s), start
# smoothing eps (s), ramp-down tau (s). ω_d spans the wire-span frequencies of the
# cases (car 1 on 1283 m with 0-150 passengers ≈ 1.5-1.9, car 2 on 1283 m ≈ 1.9, the
# 661 m spans ≈ 2.2-2.9 rad/s).
SHAPERS = (("none", 0.0), ("ZV", 1.5), ("ZV", 1.9), ("ZV", 2.3), ("ZV", 2.9))
EPS = (0.3, 1.2, 2.0, 3.0)
TAU = (2.5, 4.0, 5.5)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x * x)


def design_shape(shaper, omega, eps, tau, distance, v0=V0, zeta=0.15, n=4001):
    """Samples (t, deceleration) of a designed stop of ``distance`` m from ``v0``.

    The start is a C2 smooth step over ``eps`` s, or two of them π/ω apart with the
    damped ZV amplitudes (1, K)/(1 + K), K = exp(−ζπ/√(1 − ζ²)); the end a C2 smooth
    ramp-down over ``tau`` s; the length is set by bisection so that ∫t·a dt =
    ``distance`` (the stop distance of a stop from v0 with ∫a dt = v0).
    """
    if shaper == "none":
        times, amps = np.array([0.0]), np.array([1.0])
    else:
        k = np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
        times, amps = np.array([0.0, np.pi / omega]), np.array([1.0, k]) / (1 + k)

    def profile(t_end, t):
        start = sum(a * _smoothstep((t - tk) / eps) for a, tk in zip(amps, times, strict=True))
        return start * (1 - _smoothstep((t - (t_end - tau)) / tau))

    def stop_distance(t_end):
        t = np.linspace(0.0, t_end, n)
        a = profile(t_end, t)
        a = a * v0 / np.trapezoid(a, t)
        return np.trapezoid(t * a, t)

    lo, hi = 1.0, 60.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stop_distance(mid) < distance else (lo, mid)
    t = np.linspace(0.0, lo, n)
    return t, profile(lo, t)


def batch_evaluator(scen):
    """A jitted law -> worst (peak car acc., stop distance, min tension, residual, peak
    jerk, all ok) over the scenarios, at a 10 ms grid."""
    params, v0 = stack_scenarios(scen)

    @eqx.filter_jit
    def evaluate(law):
        sols = run_batch(law, params, v0, dt_save=0.01)
        m, ok = df.metrics(sols), jnp.all(sols.ok)
        return jnp.stack([
            jnp.max(jnp.maximum(m["car1_peak_acceleration"], m["car2_peak_acceleration"])),
            jnp.max(jnp.maximum(m["car1_stop_distance"], m["car2_stop_distance"])),
            jnp.min(jnp.minimum(m["wire1_min_tension"], m["wire2_min_tension"])),
            jnp.max(jnp.maximum(m["car1_residual_amplitude"], m["car2_residual_amplitude"])),
            jnp.max(jnp.maximum(m["car1_peak_jerk"], m["car2_peak_jerk"])),
            ok.astype(float),
        ])

    return evaluate


def design_search(scen, n, distances, feasible, score, eps_set=EPS, tau_set=TAU,
                  violation=None):
    """The best design over the family and ``distances``: (law, metrics, table).

    The feasible design of the lowest ``score``; if none is feasible, the one of the
    lowest ``violation`` (default ``score``)."""
    violation = violation or score
    evaluate = batch_evaluator(scen)
    table, best = [], None
    for d, (shaper, omega), eps, tau in itertools.product(distances, SHAPERS, eps_set,
                                                          tau_set):
        t, y = design_shape(shaper, omega, eps, tau, d)
        law = fit_free_form_stop(t, y, n, d)
        m = [float(x) for x in evaluate(law)]
        ok = bool(m[5]) and feasible(m)
        table.append({"distance": d, "shaper": shaper, "omega": omega, "eps": eps,
                      "tau": tau, "metrics": m, "feasible": ok})
        key = (ok, -score(m) if ok else -violation(m))
        if best is None or key > best[0]:
            best = (key, law, m)
    return best[1], best[2], table


def per_case_feasible(m):
    return m[1] <= 18.0 and m[2] >= 5e3 and m[3] <= 5e-3


def comfort_feasible(m):
    return m[0] <= 0.5 and m[4] <= 1.0 and m[2] >= 5e3


def comfort_violation(m):
    return max(m[0] / 0.5, m[4] / 1.0, 5e3 / max(m[2], 1.0))


def scenarios(cases):
    return [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in cases for n in LOADS]


_run_batch = eqx.filter_jit(run_batch)


def worst_metrics(law, scen):
    params, v0 = stack_scenarios(scen)
    sols = _run_batch(law, params, v0, dt_save=0.01)
    per = [jax.tree_util.tree_map(lambda x, i=i: x[i], sols).metrics() for i in range(len(scen))]
    worst = {}
    for k in per[0]:
        vals = [m[k] for m in per]
        worst[k] = min(vals) if k.endswith("min_tension") else max(vals)
    worst["peak_car_acceleration"] = max(worst["car1_peak_acceleration"],
                                         worst["car2_peak_acceleration"])
    worst["stop_distance"] = max(worst["car1_stop_distance"], worst["car2_stop_distance"])
    worst["min_tension"] = min(worst["wire1_min_tension"], worst["wire2_min_tension"])
    worst["residual"] = max(worst["car1_residual_amplitude"],
                            worst["car2_residual_amplitude"])
    worst["peak_jerk"] = max(worst["car1_peak_jerk"], worst["car2_peak_jerk"])
    return worst, sols


def _short(w):
    return {k: w[k] for k in ("peak_car_acceleration", "stop_distance", "min_tension",
                              "residual", "peak_jerk")}


def _final(design_law, res, scen, feasible_w):
    """The tuned law if it is measured feasible and no worse than the design, else the
    design: (law, worst metrics, which)."""
    d_w, d_sols = worst_metrics(design_law, scen)
    t_w, t_sols = worst_metrics(res.law, scen)
    if feasible_w(t_w) and (not feasible_w(d_w) or t_w["_score"] <= d_w["_score"]):
        return res.law, t_w, t_sols, d_w, "tuned"
    return design_law, d_w, d_sols, d_w, "design"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60, help="gradient steps after the design")
    ap.add_argument("--coefficients", type=int, default=20)
    ap.add_argument("--learning-rate", type=float, default=0.01)
    ap.add_argument("--out", default=os.path.join("results", "tune_study"))
    ap.add_argument("--parts", default="1,2,3")
    args = ap.parse_args(argv)
    parts = {int(p) for p in args.parts.split(",")}
    n = args.coefficients
    baseline = df.ConstantDeceleration(0.25)
    study = {"steps": args.steps, "coefficients": n, "learning_rate": args.learning_rate,
             "law": "free_form_stop", "per_case": {}, "one_law": None, "shortest_stop": None}
    path = os.path.join(args.out, "study.json")
    if parts != {1, 2, 3} and os.path.exists(path):  # keep the parts not run now
        import json

        with open(path) as f:
            study = json.load(f)
    study.setdefault("runs", {})
    for p in parts:
        study["runs"][str(p)] = {"steps": args.steps, "coefficients": n,
                                 "learning_rate": args.learning_rate}
    problem = min_peak_acceleration_problem(18.0, 5e3, 5e-3)

    def adam():
        return optax.adam(optax.cosine_decay_schedule(args.learning_rate, args.steps, 0.1))

    def per_case_w(w):
        w["_score"] = w["peak_car_acceleration"]
        return (w["stop_distance"] <= 18.0 and w["min_tension"] >= 5e3
                and w["residual"] <= 5e-3)

    def comfort_w(w):
        w["_score"] = w["stop_distance"]
        return (w["peak_car_acceleration"] <= 0.5 and w["peak_jerk"] <= 1.0
                and w["min_tension"] >= 5e3)

    def min_peak(group, label):
        scen = scenarios(group)
        t0 = time.perf_counter()
        law_d, m_d, table = design_search(scen, n, (17.9,), per_case_feasible,
                                          lambda m: m[0])
        t_design = time.perf_counter() - t0
        res = tune(law_d, scen, problem, steps=args.steps, optimizer=adam(), dt_save=0.02)
        wall = time.perf_counter() - t0
        law, w, sols, d_w, which = _final(law_d, res, scen, per_case_w)
        base_w, base_sols = worst_metrics(baseline, scen)
        ok = per_case_w(w)
        out = {"wall_time_s": wall, "design_time_s": t_design, "feasible": ok,
               "chosen": which, "law": df.law_to_table(law, "car1"),
               "baseline_worst": base_w, "design_worst": d_w, "tuned_worst": w,
               "tune_feasible": res.feasible, "design_table": table}
        print(f"{label}: worst peak {base_w['peak_car_acceleration']:.3f} -> design "
              f"{d_w['peak_car_acceleration']:.4f} -> {which} {w['peak_car_acceleration']:.4f}"
              f" m/s^2, stop {w['stop_distance']:.3f} m, min T {w['min_tension']:.0f} N, "
              f"residual {1e3 * w['residual']:.2f} mm, feasible {ok}, {wall:.0f} s "
              f"(design {t_design:.0f} s)", flush=True)
        plot_convergence(res.history, os.path.join(args.out, f"convergence_{label}.png"),
                         title=label)
        return out, base_sols, sols

    if 1 in parts:
        for case in "ABC":
            out, base_sols, sols = min_peak(case, f"case {case}")
            study["per_case"][case] = out
            if case == "A":
                i = len(LOADS) - 1
                pick = lambda s, i=i: jax.tree_util.tree_map(lambda x: x[i], s)  # noqa: E731
                plot_before_after(pick(base_sols), pick(sols),
                                  os.path.join(args.out, "before_after_A.png"),
                                  title="case A, 150 passengers: paper's law vs tuned")
    if 2 in parts:
        study["one_law"], _, _ = min_peak("ABC", "one law")
    if 3 in parts:
        scen = scenarios("ABC")
        t0 = time.perf_counter()
        law_d, m_d, table = design_search(
            scen, n, (12.0, 14.0, 16.0, 18.0), comfort_feasible, lambda m: m[1],
            eps_set=(1.2, 2.0, 3.0), tau_set=(2.5, 4.0, 5.5), violation=comfort_violation)
        t_design = time.perf_counter() - t0
        res = tune(law_d, scen, shortest_stop_problem(0.5, 1.0, 5e3), steps=args.steps,
                   optimizer=adam(), dt_save=0.02)
        wall = time.perf_counter() - t0
        law, w, _, d_w, which = _final(law_d, res, scen, comfort_w)
        ok = comfort_w(w)
        study["shortest_stop"] = {"wall_time_s": wall, "design_time_s": t_design,
                                  "feasible": ok, "chosen": which,
                                  "law": df.law_to_table(law, "car1"),
                                  "design_worst": d_w, "tuned_worst": w,
                                  "tune_feasible": res.feasible, "design_table": table}
        print(f"shortest comfortable stop: design {d_w['stop_distance']:.3f} m -> {which} "
              f"{w['stop_distance']:.3f} m (floor 9 m), peak "
              f"{w['peak_car_acceleration']:.3f} m/s^2, jerk {w['peak_jerk']:.3f} m/s^3, "
              f"min T {w['min_tension']:.0f} N, feasible {ok}, {wall:.0f} s", flush=True)
        plot_convergence(res.history, os.path.join(args.out, "convergence_shortest.png"),
                         title="shortest comfortable stop")
    write_json(path, study)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
