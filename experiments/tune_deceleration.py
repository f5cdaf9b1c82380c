"""The tuning study of issue 3, from the public API.

Paper preset, 3 m/s, scenarios = cases A, B, C × passengers_1 ∈ {0, 75, 150}; the law is
imposed on car 1 through the paper's planner; metrics over the whole 24 s run.

1. Per case: one law for each of A, B, C (robust over the three loads), minimising the
   worst peak car acceleration with both cars stopping within 18 m, both wire tensions
   ≥ 5 kN and a residual oscillation ≤ 5 mm.
2. One law for all nine scenarios, same problem.
3. The shortest comfortable stop: peak car acceleration ≤ 0.5 m/s², peak jerk
   ≤ 1 m/s³, tensions ≥ 5 kN and residual oscillation ≤ 5 mm in all nine scenarios
   (the residual limit since 2026-12-17).
4. The same with the law imposed on the capstan instead of car 1.
5. Problem 2 (one law for all nine) with the law imposed on the capstan.

Parts 3, 4 and 5 are library calls with their defaults, the runs of the CLI:
``df.shortest_stop(on="car1")`` (``difffun tune --problem shortest-stop --on car1
--one-law``), ``df.shortest_stop(on="capstan")`` (``difffun tune --problem
shortest-stop --one-law``) and ``df.lowest_peak()`` (``difffun tune --one-law``).
Parts 1 and 2 are ``df.tune_stop`` (``difffun tune --on car1``).

Method, parts 1 and 2: a forward-only search over a small family of designed
deceleration shapes (a fast start, optionally ZV-shaped at a wire-span frequency and
smoothed over ``eps`` seconds, a plateau, and a long smooth ramp-down of ``tau`` seconds,
which lets the friction release at the stop happen while the car still moves; see
``difffun.designed_stop_shape``), each fitted by a ``FreeFormStop`` of N coefficients
(``fit_free_form_stop``; the search is ``design_free_form_stop``) that stops in
exactly the given distance; then gradient
fine-tuning of all N coefficients and the distance with ``tune`` (Adam, cosine decay)
from the best feasible design; then a minimax polish by sequential linear programming
at the tuned duration (``df.polish_min_peak``: every 10 ms acceleration sample, both
tensions, both stop distances and residual amplitudes of every scenario linearised
through the solve in forward mode, the LP solved by SciPy's HiGHS, each step kept only
if measured feasible and lower). The Adam tuning flattens the peaks of the smooth
maximum; the LP works on the true maximum over the samples, so it lowers the few
samples that set it. ``--slp-polish 0`` leaves it out.

Method, part 3 (``df.shortest_stop``): a start shape with a slow C2 ramp-in (2.5 s, so
the capstan's jerk a1' + (m1/k1)·a1''' stays small in case A, where m1/k1 ≈ 0.44 s²) and a
long (1 − x)^k(1 + kx) ramp-down (8 s, k = 3, so the deceleration at the stop is tiny
and car 1 creeps slowly through the friction band |v| ≲ 3 v_ε), stretched to a fixed
duration T, then sequential linear programming on the N B-spline weights: every 10 ms
sample of both cars' acceleration and jerk and of both tensions in all nine scenarios
is linearised through the solve (forward mode), and both cars' residual amplitudes once
the comfort limits hold, and the LP shortens the stop within a trust region; each
step is re-simulated and kept only if measured better. Run at
T = 12 and 13 s; the shortest feasible result is kept. The LP minimises the worst
stop of both cars in all nine scenarios (linearised), and a point that meets the true
limits but not the LP's margins is asked only to get no worse there.

Method, part 4: the same SLP with the law on the capstan's rim (``on="capstan"``),
``shortest_stop``'s defaults there: a 3.5 s ramp-in and 8.5 s ramp-down start, 150
weights, T = 12 s and then 11, 10 and 9.5 s, each warm-started from the law of the
one before (cut to its duration and refitted), 30 SLP iterations at each, the
acceleration, jerk and residual limits tightened by 0.3%. Until 2026-12-24 this part
ran one fixed T = 9.5 s from the start shape, 130 iterations on 5 ms samples: 12.956 m
on 2026-12-17 (at 369222f, ``tune_deceleration_before_lp_retry.json``) and 13.014 m on
2026-12-24 (at c1d8a4e, ``tune_deceleration_fixed_T.json``); trials at 10.5 and 10 s
are in ``tune_deceleration_trials.json``. Imposing the law on car 1 fixes car 1's
jerk but hands car 2 the capstan's jerk; on the capstan both cars are shaped through
their wires, and the fine weights let the law cancel the ring of the start.

Method, part 5 (``df.lowest_peak``): the start shape ``tail_shape(3, 5, 6, 2)`` at
14 s (a 19.0 m stop, beyond the limit), then the minimax SLP in two stages, 30
iterations on 150 weights and 15 on the result refitted by 300, the residual limit
tightened by 1%. Until 2026-12-24 the study ran these two stages by hand from part
4's law stretched to 14 s (its parts 5 and 6; the runs are kept in the artefacts
named above).

Every figure is measured by simulation at a 10 ms grid (and checked at 1 ms).

Parts 1-2 use 30 coefficients (``--coefficients``), part 3 uses 20
(``--comfort-coefficients``); the LPs use SciPy's HiGHS (SciPy comes with jax).

Usage: python experiments/tune_deceleration.py [--parts 1,2,3,4,5] [--cases ABC]
       [--steps N] [--coefficients N] [--slp-polish N] [--out DIR]
Writes DIR/study.json, the before/after figure for case A and convergence plots.
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import time

import equinox as eqx
import jax
import numpy as np

import difffun as df
from difffun import run_batch, stack_scenarios, write_json
from difffun.plotting import plot_before_after, plot_convergence

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import provenance, write_artefact  # noqa: E402

LOADS = (0.0, 75.0, 150.0)
#: The library's own defaults the study's parts 4 and 5 run (and record).
_SHORTEST_STOP = inspect.signature(df.shortest_stop).parameters
_LOWEST_PEAK = inspect.signature(df.lowest_peak).parameters


def _part_run(here, settings):
    """A part's record in the artefact's ``runs``: its commit, date and settings (the
    JSON writes tuples as lists)."""
    return {"commit": here["commit"], "date": here["date"], **settings}


def scenarios(cases):
    return [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in cases for n in LOADS]


_run_batch = eqx.filter_jit(run_batch)


def worst_metrics(law, scen, dt=0.01, tol=1e-7, on="car1"):
    params, v0 = stack_scenarios(scen)
    sols = _run_batch(law, params, v0, on=on, dt_save=dt,
                      options=df.SolverOptions(rtol=tol, atol=tol))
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
    ap.add_argument("--steps", type=int, default=60, help="gradient steps after the design")
    ap.add_argument("--coefficients", type=int, default=30,
                    help="B-spline coefficients of the laws of parts 1-2")
    ap.add_argument("--comfort-coefficients", type=int, default=None,
                    help="part 3: B-spline weights of the car-1 law (default: "
                         "shortest_stop's on car 1, 20)")
    ap.add_argument("--learning-rate", type=float, default=0.01)
    ap.add_argument("--out", default=os.path.join("results", "tune_study"),
                    help="folder of the figures and the full study.json")
    ap.add_argument("--artefact", default=os.path.join("experiments", "results",
                                                       "tune_deceleration.json"),
                    help="the committed result JSON (with provenance) the README quotes")
    ap.add_argument("--parts", default="1,2,3,4,5")
    ap.add_argument("--stop-durations", type=float, nargs="+", default=None,
                    help="part 3: the law durations T (s) the SLP is run at, each from "
                         "the start shape (default: shortest_stop's on car 1, 12 13)")
    ap.add_argument("--slp-iterations", type=int, default=None,
                    help="part 3: SLP iterations at each duration (default: "
                         "shortest_stop's on car 1, 40)")
    ap.add_argument("--capstan-coefficients", type=int, default=None,
                    help="part 4: B-spline weights of the capstan law (default: "
                         "shortest_stop's on the capstan, 150)")
    ap.add_argument("--capstan-stop-durations", type=float, nargs="+", default=None,
                    help="part 4: the law durations T (s), each warm-started from the "
                         "one before (default: shortest_stop's, 12 11 10 9.5)")
    ap.add_argument("--capstan-iterations", type=int, default=None,
                    help="part 4: SLP iterations at each duration (default: "
                         "shortest_stop's on the capstan, 30)")
    ap.add_argument("--cases", default="ABC", help="part 1: the cases, e.g. C or ABC")
    ap.add_argument("--slp-polish", type=int, default=15,
                    help="minimax SLP iterations after the gradient tuning (parts 1-2)")
    args = ap.parse_args(argv)
    parts = {int(p) for p in args.parts.split(",")}
    n = args.coefficients
    baseline = df.ConstantDeceleration(0.25)
    study = {"steps": args.steps, "coefficients": n, "learning_rate": args.learning_rate,
             "law": "free_form_stop", "per_case": {}, "one_law": None, "shortest_stop": None}
    path = os.path.join(args.out, "study.json")
    if parts != {1, 2, 3, 4, 5} and os.path.exists(args.artefact):  # keep the others
        import json

        with open(args.artefact) as f:
            study = json.load(f)
        study.pop("provenance", None)
    study.setdefault("runs", {})
    # Each part's own provenance: a partial run keeps the other parts' results, which
    # were computed at other commits (the top-level provenance is this run's).
    here = provenance()
    for p in parts:
        study["runs"][str(p)] = {"steps": args.steps, "learning_rate": args.learning_rate,
                                 "coefficients": n,
                                 "slp_polish": args.slp_polish,
                                 "commit": here["commit"], "date": here["date"]}
    def per_case_w(w):
        w["_score"] = w["peak_car_acceleration"]
        return (w["stop_distance"] <= 18.0 and w["min_tension"] >= 5e3
                and w["residual"] <= 5e-3)

    def comfort_w(w):
        w["_score"] = w["stop_distance"]
        return (w["peak_car_acceleration"] <= 0.5 and w["peak_jerk"] <= 1.0
                and w["min_tension"] >= 5e3 and w["residual"] <= 5e-3)

    def min_peak(group, label):
        # The pipeline of `difffun tune` (df.tune_stop): design search, Adam, keep
        # the better, SLP polish; the study adds the baseline and the 1 ms check.
        scen = scenarios(group)
        run = df.tune_stop(scen, coefficients=n, steps=args.steps,
                           learning_rate=args.learning_rate, polish=args.slp_polish)
        law, which = run.law, run.chosen
        w, sols = worst_metrics(law, scen)
        d_w, _ = worst_metrics(run.start, scen)
        tuned_w, _ = worst_metrics(run.before_polish, scen)
        wall, t_design, t_tuned = (run.times[k] for k in ("total", "design", "tuned"))
        base_w, base_sols = worst_metrics(baseline, scen)
        ok = per_case_w(w)
        fine_w, _ = worst_metrics(law, scen, dt=0.001, tol=1e-9)  # grid/tolerance check
        out = {"wall_time_s": wall, "design_time_s": t_design, "feasible": ok,
               "chosen": which, "law": df.law_to_table(law, "car1"),
               "baseline_worst": base_w, "design_worst": d_w, "tuned_worst": w,
               "tune_feasible": run.result.feasible, "design_table": run.design_table,
               "tuned_worst_1ms_rtol1e-9": fine_w,
               "before_polish_worst": tuned_w, "before_polish_time_s": t_tuned,
               "polish_history": None if run.polish is None else run.polish.history}
        print(f"{label}: worst peak {base_w['peak_car_acceleration']:.3f} -> design "
              f"{d_w['peak_car_acceleration']:.4f} -> tuned "
              f"{tuned_w['peak_car_acceleration']:.4f} ({t_tuned:.0f} s) -> {which} "
              f"{w['peak_car_acceleration']:.4f}"
              f" m/s^2, stop {w['stop_distance']:.3f} m, min T {w['min_tension']:.0f} N, "
              f"residual {1e3 * w['residual']:.2f} mm, feasible {ok}, {wall:.0f} s "
              f"(design {t_design:.0f} s); at 1 ms, rtol 1e-9: peak "
              f"{fine_w['peak_car_acceleration']:.4f} m/s^2, stop "
              f"{fine_w['stop_distance']:.3f} m, residual {1e3 * fine_w['residual']:.2f} mm",
              flush=True)
        plot_convergence(run.result.history,
                         os.path.join(args.out, f"convergence_{label}.png"), title=label)
        return out, base_sols, sols

    if 1 in parts:
        for case in args.cases:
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
    def shortest(on, **slp):
        """Parts 3 (law on car 1) and 4 (on the capstan): ``df.shortest_stop`` with
        the library's defaults for the place (``difffun tune --problem shortest-stop``
        runs the same), unless the study's options set them. Without warm starts each
        duration is its own run, called one at a time to keep each one's result;
        with them (the capstan's default) one call runs them all in turn."""
        scen = scenarios("ABC")
        settings = df.stop_settings(on, **slp)  # what shortest_stop runs
        T_all, warm = settings.pop("durations"), settings["warm_start"]
        t0 = time.perf_counter()
        runs = []
        for Ts in ([tuple(T_all)] if warm else [(T,) for T in T_all]):
            res3 = df.shortest_stop(scen, on=on, durations=Ts, **settings)
            last = [h for h in res3.history if h["accepted"]][-1]
            runs.append({"law": res3.law, "start_law": res3.start, "T": res3.duration,
                         "durations": list(Ts), "distance": res3.value,
                         "start_distance": float(res3.start.distance),
                         "feasible": res3.feasible, "violation": last["violation"],
                         "history": res3.history})
            print(f"  SLP on {on}, T = {', '.join(f'{T:g}' for T in Ts)} s"
                  f"{' (warm starts)' if warm else ''}: kept T = {res3.duration:g} "
                  f"s, its start {runs[-1]['start_distance']:.3f} m -> "
                  f"{'feasible' if res3.feasible else 'NOT feasible'} "
                  f"{res3.value:.3f} m", flush=True)
        wall = time.perf_counter() - t0
        feas = [r for r in runs if r["feasible"]]
        pick = min(feas, key=lambda r: r["distance"]) if feas else min(
            runs, key=lambda r: r["violation"])
        law = pick["law"]
        w, _ = worst_metrics(law, scen, on=on)
        d_w, _ = worst_metrics(pick["start_law"], scen, on=on)
        fine, _ = worst_metrics(law, scen, on=on, dt=0.001, tol=1e-9)
        ok = comfort_w(w)
        print(f"shortest comfortable stop, law on {on}: start {d_w['stop_distance']:.3f} "
              f"m -> SLP {w['stop_distance']:.3f} m (floor 9 m), peak "
              f"{w['peak_car_acceleration']:.4f} m/s^2, jerk {w['peak_jerk']:.4f} m/s^3, "
              f"min T {w['min_tension']:.0f} N, residual {1e3 * w['residual']:.2f} mm, "
              f"feasible {ok}, {wall:.0f} s; at 1 ms / "
              f"1e-9: {fine['stop_distance']:.3f} m, {fine['peak_car_acceleration']:.4f} "
              f"m/s^2, {fine['peak_jerk']:.4f} m/s^3, residual "
              f"{1e3 * fine['residual']:.2f} mm, feasible {comfort_w(fine)}",
              flush=True)
        return {
            "wall_time_s": wall, "feasible": ok,
            "method": "tail-shape start + SLP" + (", warm starts" if warm else ""),
            "on": on, "coefficients": int(law.coefficients.shape[0]),
            "law": df.law_to_table(law, on), "stop_duration_s": pick["T"],
            "design_worst": d_w, "tuned_worst": w, "fine_check": fine,
            "fine_check_feasible": comfort_w(fine),
            "settings": {**settings, "durations": T_all,
                         "dt_save": _SHORTEST_STOP["dt_save"].default},
            "slp_runs": [{k: v for k, v in r.items() if k not in ("law", "start_law")}
                         for r in runs]}

    def one_law_capstan():
        """Part 5: one law for all nine on the capstan, ``df.lowest_peak`` with its
        defaults (``difffun tune --one-law`` runs the same): each stage's best, the
        kept law's 10 ms and 1 ms / rtol 1e-9 checks."""
        scen = scenarios("ABC")
        t0 = time.perf_counter()
        res = df.lowest_peak(scen)
        wall = time.perf_counter() - t0
        s_w, _ = worst_metrics(res.start, scen, on="capstan")
        w, _ = worst_metrics(res.law, scen, on="capstan")
        fine, _ = worst_metrics(res.law, scen, on="capstan", dt=0.001, tol=1e-9)
        ok, ok_fine = per_case_w(w), per_case_w(fine)
        stages = []
        for k in sorted({h["stage"] for h in res.history}):
            hs = [h for h in res.history if h["stage"] == k]  # the start, then steps
            kept = [h for h in hs if h["accepted"] and h["feasible"]]
            stages.append({"coefficients": hs[0]["coefficients"],
                           "steps": hs[-1]["iteration"],
                           "accepted_steps": sum(h["accepted"] for h in hs[1:]),
                           "best_feasible_peak": min(
                               (h["peak_acceleration"] for h in kept), default=None)})
        print(f"one law on the capstan (lowest_peak): start "
              f"{s_w['peak_car_acceleration']:.4f} m/s^2 / "
              f"{s_w['stop_distance']:.3f} m "
              f"-> stages {[st['best_feasible_peak'] for st in stages]} -> "
              f"{w['peak_car_acceleration']:.4f} m/s^2, stop "
              f"{w['stop_distance']:.3f} m, min T {w['min_tension']:.0f} N, residual "
              f"{1e3 * w['residual']:.2f} mm, "
              f"feasible {ok}, {wall:.0f} s; at 1 ms / 1e-9: "
              f"{fine['peak_car_acceleration']:.4f} m/s^2, residual "
              f"{1e3 * fine['residual']:.2f} mm, feasible {ok_fine}", flush=True)
        return {"wall_time_s": wall, "feasible": ok, "on": "capstan",
                "stop_duration_s": res.duration,
                "coefficients": int(res.law.coefficients.shape[0]),
                "method": "tail-shape start + minimax SLP stages (df.lowest_peak)",
                "law": df.law_to_table(res.law, "capstan"), "stages": stages,
                "settings": {k: _LOWEST_PEAK[k].default for k in (  # the ones it ran
                    "coefficients", "iterations", "start", "max_distance",
                    "residual_guard", "radius", "dt_save")},
                "start_worst": s_w, "tuned_worst": w, "fine_check": fine,
                "fine_check_feasible": ok_fine, "polish_history": res.history}

    if 3 in parts:
        study["shortest_stop"] = shortest(
            "car1", coefficients=args.comfort_coefficients,
            durations=args.stop_durations, iterations=args.slp_iterations)
        study["runs"]["3"] = _part_run(here, study["shortest_stop"]["settings"])
    if 4 in parts:
        study["shortest_stop_capstan"] = shortest(
            "capstan", coefficients=args.capstan_coefficients,
            durations=args.capstan_stop_durations, iterations=args.capstan_iterations)
        study["runs"]["4"] = _part_run(here, study["shortest_stop_capstan"]["settings"])
    if 5 in parts:
        study["one_law_capstan"] = one_law_capstan()
        study["runs"]["5"] = _part_run(here, study["one_law_capstan"]["settings"])
    study.pop("one_law_capstan_refit", None)  # part 6 until 2026-12-25 (now part 5)
    study["runs"].pop("6", None)
    write_json(path, study)
    write_artefact(args.artefact, study)
    print(f"wrote {args.out} and {args.artefact}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
