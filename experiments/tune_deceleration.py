"""The tuning study of issue 3, from the public API.

Paper preset, 3 m/s, scenarios = cases A, B, C × passengers_1 ∈ {0, 75, 150}; the law is
imposed on car 1 through the paper's planner; metrics over the whole 24 s run.

1. Per case: one law for each of A, B, C (robust over the three loads), minimising the
   worst peak car acceleration with both cars stopping within 18 m, both wire tensions
   ≥ 5 kN and a residual oscillation ≤ 5 mm.
2. One law for all nine scenarios, same problem.
3. The shortest comfortable stop: peak car acceleration ≤ 0.5 m/s² and peak jerk
   ≤ 1 m/s³ in all nine scenarios.

Usage: python experiments/tune_deceleration.py [--steps N] [--out DIR]
Writes DIR/study.json, the before/after figure for case A and convergence plots.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import optax

import difffun as df
from difffun._io import write_json
from difffun._tune import (
    min_peak_acceleration_problem,
    run_batch,
    shortest_stop_problem,
    stack_scenarios,
    tune,
)
from difffun.plotting import plot_before_after, plot_convergence

LOADS = (0.0, 75.0, 150.0)


def scenarios(cases):
    return [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in cases for n in LOADS]


def worst_metrics(law, scen):
    params, v0 = stack_scenarios(scen)
    sols = run_batch(law, params, v0, dt_save=0.01)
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--coefficients", type=int, default=8)
    ap.add_argument("--out", default=os.path.join("results", "tune_study"))
    ap.add_argument("--parts", default="1,2,3")
    args = ap.parse_args(argv)
    parts = {int(p) for p in args.parts.split(",")}
    baseline = df.ConstantDeceleration(0.25)
    start = df.FreeFormStop(jnp.zeros(args.coefficients), 17.9)
    study = {"steps": args.steps, "law": "free_form_stop", "per_case": {}, "one_law": None,
             "shortest_stop": None}
    problem = min_peak_acceleration_problem(18.0, 5e3, 5e-3)

    if 1 in parts:
        for case in "ABC":
            scen = scenarios(case)
            t0 = time.perf_counter()
            res = tune(start, scen, problem, steps=args.steps, optimizer=optax.adam(0.03))
            wall = time.perf_counter() - t0
            base_w, base_sols = worst_metrics(baseline, scen)
            tuned_w, tuned_sols = worst_metrics(res.law, scen)
            study["per_case"][case] = {
                "wall_time_s": wall, "feasible": res.feasible,
                "law": df.law_to_table(res.law, "car1"),
                "baseline_worst": base_w, "tuned_worst": tuned_w,
            }
            print(f"case {case}: worst peak {base_w['peak_car_acceleration']:.3f} -> "
                  f"{tuned_w['peak_car_acceleration']:.3f} m/s^2, stop "
                  f"{tuned_w['stop_distance']:.3f} m, min T {tuned_w['min_tension']:.0f} N, "
                  f"residual {1e3 * tuned_w['residual']:.2f} mm, {wall:.0f} s")
            plot_convergence(res.history, os.path.join(args.out, f"convergence_{case}.png"),
                             title=f"case {case}")
            if case == "A":
                i = len(LOADS) - 1
                pick = lambda s, i=i: jax.tree_util.tree_map(lambda x: x[i], s)  # noqa: E731
                plot_before_after(pick(base_sols), pick(tuned_sols),
                                  os.path.join(args.out, "before_after_A.png"),
                                  title="case A, 150 passengers: paper's law vs tuned")
    if 2 in parts:
        scen = scenarios("ABC")
        t0 = time.perf_counter()
        res = tune(start, scen, problem, steps=args.steps, optimizer=optax.adam(0.03))
        wall = time.perf_counter() - t0
        base_w, _ = worst_metrics(baseline, scen)
        tuned_w, _ = worst_metrics(res.law, scen)
        study["one_law"] = {"wall_time_s": wall, "feasible": res.feasible,
                            "law": df.law_to_table(res.law, "car1"),
                            "baseline_worst": base_w, "tuned_worst": tuned_w}
        print(f"one law: worst peak {base_w['peak_car_acceleration']:.3f} -> "
              f"{tuned_w['peak_car_acceleration']:.3f} m/s^2, stop {tuned_w['stop_distance']:.3f} m,"
              f" {wall:.0f} s")
        plot_convergence(res.history, os.path.join(args.out, "convergence_one_law.png"),
                         title="one law, nine scenarios")
    if 3 in parts:
        scen = scenarios("ABC")
        short = df.FreeFormStop(jnp.zeros(args.coefficients), 14.0)
        t0 = time.perf_counter()
        res = tune(short, scen, shortest_stop_problem(0.5, 1.0, 5e3), steps=args.steps,
                   optimizer=optax.adam(0.03))
        wall = time.perf_counter() - t0
        tuned_w, _ = worst_metrics(res.law, scen)
        study["shortest_stop"] = {"wall_time_s": wall, "feasible": res.feasible,
                                  "law": df.law_to_table(res.law, "car1"),
                                  "tuned_worst": tuned_w}
        print(f"shortest comfortable stop: {tuned_w['stop_distance']:.2f} m (floor 9 m), "
              f"peak {tuned_w['peak_car_acceleration']:.3f} m/s^2, jerk "
              f"{tuned_w['peak_jerk']:.3f} m/s^3, feasible {res.feasible}, {wall:.0f} s")
    write_json(os.path.join(args.out, "study.json"), study)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
