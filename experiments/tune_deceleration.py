"""The tuning study of issue 3, from the public API.

Paper preset, 3 m/s, scenarios = cases A, B, C × passengers_1 ∈ {0, 75, 150}; the law is
imposed on car 1 through the paper's planner; metrics over the whole 24 s run.

1. Per case: one law for each of A, B, C (robust over the three loads), minimising the
   worst peak car acceleration with both cars stopping within 18 m, both wire tensions
   ≥ 5 kN and a residual oscillation ≤ 5 mm.
2. One law for all nine scenarios, same problem.
3. The shortest comfortable stop: peak car acceleration ≤ 0.5 m/s² and peak jerk
   ≤ 1 m/s³ in all nine scenarios.

Method, parts 1 and 2: a forward-only search over a small family of designed
deceleration shapes (a fast start, optionally ZV-shaped at a wire-span frequency and
smoothed over ``eps`` seconds, a plateau, and a long smooth ramp-down of ``tau`` seconds,
which lets the friction release at the stop happen while the car still moves; see
``difffun.designed_stop_shape``), each fitted by a ``FreeFormStop`` of N coefficients
(``fit_free_form_stop``; the search is ``design_free_form_stop``) that stops in
exactly the given distance; then gradient
fine-tuning of all N coefficients and the distance with ``tune`` (Adam, cosine decay)
from the best feasible design; then a minimax polish by sequential linear programming
at the tuned duration (``min_peak_slp``: every 10 ms acceleration sample, both
tensions, both stop distances and residual amplitudes of every scenario linearised
through the solve in forward mode, the LP solved by SciPy's HiGHS, each step kept only
if measured feasible and lower). The Adam tuning flattens the peaks of the smooth
maximum; the LP works on the true maximum over the samples, so it lowers the few
samples that set it. ``--slp-polish 0`` leaves it out.

Method, part 3 (``shortest_stop_slp``): a start shape with a slow C2 ramp-in (2.5 s, so
the capstan's jerk a1' + (m1/k1)·a1''' stays small in case A, where m1/k1 ≈ 0.44 s²) and a
long (1 − x)^k(1 + kx) ramp-down (8 s, k = 3, so the deceleration at the stop is tiny
and car 1 creeps slowly through the friction band |v| ≲ 3 v_ε), stretched to a fixed
duration T, then sequential linear programming on the N B-spline weights: every 10 ms
sample of both cars' acceleration and jerk and of both tensions in all nine scenarios
is linearised through the solve (forward mode) and the LP shortens the stop within a
trust region; each step is re-simulated and kept only if measured better. Run at
T = 12 and 13 s; the shortest feasible result is kept.

Every figure is measured by simulation at a 10 ms grid.

Parts 1-2 use 30 coefficients (``--coefficients``), part 3 uses 20
(``--comfort-coefficients``). Parts 1-3 need SciPy (the ``bench`` extra) for the LPs.

Usage: python experiments/tune_deceleration.py [--parts 1,2,3] [--cases ABC]
       [--steps N] [--coefficients N] [--slp-polish N] [--out DIR]
Writes DIR/study.json, the before/after figure for case A and convergence plots.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

import difffun as df
from difffun import write_json
from difffun import (
    design_free_form_stop,
    fit_free_form_stop,
    min_peak_acceleration_problem,
    run_batch,
    stack_scenarios,
    tune,
)
from difffun._tune.tune import _smoothstep  # the C2 smooth step of the designed shapes
from difffun.plotting import plot_before_after, plot_convergence
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import write_artefact  # noqa: E402

LOADS = (0.0, 75.0, 150.0)
V0 = 3.0
def tail_shape(eps, plateau, tau, k, v0=V0, n=6001):
    """Samples (t, deceleration) and the stop distance of a start shape for part 3.

    A C2 smooth step over ``eps`` s, a plateau of ``plateau`` s and a ramp-down over
    ``tau`` s as (1 − x)^k (1 + k x), x ∈ [0, 1] (C1 at its start, ∝ (T − t)^k at the
    end): the deceleration tapers to nearly zero while the car still creeps, so the
    friction release at the stop is slow (see the README). Normalised to ∫a dt = v0.
    """
    t_end = eps + plateau + tau
    t = np.linspace(0.0, t_end, n)
    x = np.clip((t - eps - plateau) / tau, 0.0, 1.0)
    a = _smoothstep(t / eps) * (1 - x) ** k * (1 + k * x)
    a = a * v0 / np.trapezoid(a, t)
    return t, a, float(np.trapezoid(t * a, t))


def shortest_stop_slp(scen, n, duration, *, iterations=40, margin_acc=0.49,
                      margin_jerk=0.97, margin_tension=5.5e3, radius=0.1, dt=0.01,
                      start=(2.5, 0.5, 8.0, 3)):
    """Part 3 by sequential linear programming through the simulation.

    The law is a ``FreeFormDeceleration`` of fixed ``duration`` T whose N B-spline
    weights w = softplus(c) are the variables, with Σw fixed (so the deceleration is
    linear in w and the stop distance D = v0 Σ wᵢ tᵢ / Σw is linear too, tᵢ the centre
    of basis i). Each iteration linearises every sample (10 ms grid, all nine
    scenarios) of both cars' acceleration and jerk and both wire tensions in w
    (forward-mode Jacobian through the diffrax solve), solves the LP "min D s.t.
    |a| ≤ margin_acc, |j| ≤ margin_jerk, T ≥ margin_tension, |Δw| ≤ radius·max w"
    (plus one elastic slack, heavily penalised, while infeasible), re-simulates, and
    accepts the step if it is measured better (feasible and shorter, or less
    violating); the trust radius halves on rejection and grows on a feasible success.
    Feasibility is judged on the true limits (0.5, 1.0, 5 kN). The start is
    ``tail_shape(*start)`` stretched to T, fitted by ``fit_free_form_stop``.

    Returns a dict: law (a FreeFormStop that stops in the reached distance, the same
    law), start_law, T, distance, start_distance, feasible, violation, history.
    """
    import diffrax
    from scipy.optimize import linprog

    params, v0 = stack_scenarios(scen)
    opts = df.SolverOptions(rtol=1e-7, atol=1e-7, adjoint=diffrax.ForwardMode())

    def outputs(w):
        law = df.FreeFormDeceleration(jnp.log(jnp.expm1(w)), duration)
        s = run_batch(law, params, v0, dt_save=dt, options=opts)
        y = jnp.stack([s.car1_acceleration, s.car2_acceleration, s.car1_jerk,
                       s.car2_jerk, jnp.minimum(s.wire1_tension, s.wire2_tension)])
        return y, jnp.all(s.ok)

    fwd = jax.jit(outputs)
    jac = jax.jit(jax.jacfwd(lambda w: outputs(w)[0]))
    m = n + 3
    centres = (np.arange(n) + 2) * duration / m

    def distance(w):
        return V0 * float(np.sum(w * centres) / np.sum(w))

    def measure(w):
        y, ok = fwd(jnp.asarray(w))
        y = np.asarray(y)
        acc, jerk, ten = np.abs(y[:2]).max(), np.abs(y[2:4]).max(), y[4].min()
        viol = max(acc / 0.5, jerk / 1.0, 5e3 / max(ten, 1.0))
        return y, bool(ok), viol, (float(acc), float(jerk), float(ten))

    t, a, d = tail_shape(*start)
    stretch = duration / t[-1]
    start_law = fit_free_form_stop(t * stretch, a, n, d * stretch)
    w = np.asarray(jax.nn.softplus(start_law.coefficients))
    total = w.sum()
    y, ok, viol, vals = measure(w)
    cur = (ok and viol <= 1.0, distance(w), viol)
    history = [{"iteration": 0, "distance": cur[1], "violation": viol,
                "peak_acceleration": vals[0], "peak_jerk": vals[1],
                "min_tension": vals[2], "accepted": True, "radius": radius}]
    r = radius
    for it in range(1, iterations + 1):
        G = np.asarray(jac(jnp.asarray(w)))
        rows, rhs = [], []
        for q, lim in ((slice(0, 2), margin_acc), (slice(2, 4), margin_jerk)):
            yy, gg = y[q].reshape(-1), G[q].reshape(-1, n)
            sel = np.abs(yy) > 0.5 * lim  # the rows that can become active
            rows += [gg[sel], -gg[sel]]
            rhs += [lim - yy[sel], lim + yy[sel]]
        yy, gg = y[4].reshape(-1), G[4].reshape(-1, n)
        sel = yy < 3 * margin_tension
        rows.append(-gg[sel])
        rhs.append(yy[sel] - margin_tension)
        a_ub = np.concatenate(rows)
        a_ub = np.hstack([a_ub, -np.ones((a_ub.shape[0], 1))])
        lo = np.maximum(-r * w.max(), 1e-3 * w.max() - w)
        bounds = [*zip(lo, np.full(n, r * w.max()), strict=True), (0.0, None)]
        lp = linprog(np.concatenate([V0 * centres / total, [1e3]]), A_ub=a_ub,
                     b_ub=np.concatenate(rhs),
                     A_eq=np.concatenate([np.ones(n), [0.0]])[None], b_eq=[0.0],
                     bounds=bounds, method="highs")
        if lp.status != 0:
            r *= 0.5
            continue
        w_new = w + lp.x[:n]
        y_new, ok_new, viol_new, vals = measure(w_new)
        d_new = distance(w_new)
        feas_new = ok_new and viol_new <= 1.0
        better = ok_new and ((feas_new and (not cur[0] or d_new < cur[1]))
                             or (not cur[0] and not feas_new and viol_new < cur[2]))
        history.append({"iteration": it, "distance": d_new, "violation": viol_new,
                        "peak_acceleration": vals[0], "peak_jerk": vals[1],
                        "min_tension": vals[2], "accepted": better, "radius": r})
        if better:
            w, y, cur = w_new, y_new, (feas_new, d_new, viol_new)
            if feas_new:
                r = min(1.5 * r, 0.3)
        else:
            r *= 0.5
    law = df.FreeFormStop(jnp.log(jnp.expm1(jnp.asarray(w))), cur[1])
    return {"law": law, "start_law": start_law, "T": duration, "distance": cur[1],
            "start_distance": float(d * stretch), "feasible": cur[0],
            "violation": cur[2], "history": history}


def min_peak_slp(scen, law, *, iterations=15, radius=0.05, dt=0.01,
                 max_distance=18.0, min_tension=5e3, max_residual=5e-3,
                 margins=(0.005, 500.0, 3e-4)):
    """Polish a per-case law by sequential linear programming (minimax), parts 1-2.

    ``law`` is a ``FreeFormStop``; its duration T = ``law.end_time(v0)`` is kept and its
    N B-spline weights w = softplus(c) are the variables, with Σw fixed, as in
    :func:`shortest_stop_slp`. Each iteration linearises, through the solve (forward
    mode), every 10 ms sample of both cars' acceleration in every scenario, both wire
    tensions, both cars' stop distances and residual amplitudes, and solves the LP
    "min s s.t. |a| ≤ s, distance ≤ max_distance − margins[0], tension ≥ min_tension +
    margins[1], residual ≤ max_residual − margins[2], |Δw| ≤ radius·max w" (with one
    elastic slack, heavily penalised, in case the linearised constraints cannot all
    hold); each step is re-simulated and kept only if it is measured feasible on the
    true limits and lowers the worst peak car acceleration. The trust radius halves on
    a rejection and grows by 1.5 on an acceptance.

    Returns a dict: law (a FreeFormStop with the reached weights, stopping in the same
    distance the weights give), peak (measured), feasible, history.
    """
    import diffrax
    from scipy.optimize import linprog

    params, v0 = stack_scenarios(scen)
    opts = df.SolverOptions(rtol=1e-7, atol=1e-7, adjoint=diffrax.ForwardMode())
    duration = float(law.end_time(V0))
    n = law.coefficients.shape[0]

    def outputs(w):
        lw = df.FreeFormDeceleration(jnp.log(jnp.expm1(w)), duration)
        s = run_batch(lw, params, v0, dt_save=dt, options=opts)
        m = df.metrics(s)
        acc = jnp.stack([s.car1_acceleration, s.car2_acceleration]).reshape(-1)
        ten = jnp.minimum(s.wire1_tension, s.wire2_tension).reshape(-1)
        dist = jnp.stack([m["car1_stop_distance"], m["car2_stop_distance"]]).reshape(-1)
        res = jnp.stack([m["car1_residual_amplitude"],
                         m["car2_residual_amplitude"]]).reshape(-1)
        return (acc, ten, dist, res), jnp.all(s.ok)

    fwd = jax.jit(outputs)
    jac = jax.jit(jax.jacfwd(lambda w: outputs(w)[0]))

    def measure(w):
        (acc, ten, dist, res), ok = fwd(jnp.asarray(w))
        y = tuple(np.asarray(q) for q in (acc, ten, dist, res))
        peak = float(np.abs(y[0]).max())
        feas = bool(ok) and (y[1].min() >= min_tension and y[2].max() <= max_distance
                             and y[3].max() <= max_residual)
        return y, feas, peak

    w = np.asarray(jax.nn.softplus(law.coefficients))
    y, feas, peak = measure(w)
    history = [{"iteration": 0, "peak_acceleration": peak, "feasible": feas,
                "accepted": True, "radius": radius}]
    r = radius
    for it in range(1, iterations + 1):
        G = [np.asarray(g) for g in jac(jnp.asarray(w))]
        acc, ten, dist, res = y
        sel = np.abs(acc) > 0.6 * peak  # rows that can become the peak
        rows = [np.hstack([G[0][sel], -np.ones((sel.sum(), 1))]),
                np.hstack([-G[0][sel], -np.ones((sel.sum(), 1))])]
        rhs = [-acc[sel], acc[sel]]
        limited = [(-G[1], ten - (min_tension + margins[1]), ten < 3 * min_tension),
                   (G[2], (max_distance - margins[0]) - dist, np.ones(dist.size, bool)),
                   (G[3], (max_residual - margins[2]) - res, np.ones(res.size, bool))]
        elastic = []
        for g, b, keep in limited:
            rows.append(np.hstack([g[keep], np.zeros((keep.sum(), 1))]))
            rhs.append(b[keep])
            elastic.append(np.full(keep.sum(), -1.0))
        a_ub = np.concatenate(rows)
        e_col = np.concatenate([np.zeros(2 * sel.sum()), *elastic])[:, None]
        a_ub = np.hstack([a_ub, e_col])
        lo = np.maximum(-r * w.max(), 1e-3 * w.max() - w)
        bounds = [*zip(lo, np.full(n, r * w.max()), strict=True), (0.0, None),
                  (0.0, None)]
        lp = linprog(np.concatenate([np.zeros(n), [1.0, 1e3]]), A_ub=a_ub,
                     b_ub=np.concatenate(rhs),
                     A_eq=np.concatenate([np.ones(n), [0.0, 0.0]])[None], b_eq=[0.0],
                     bounds=bounds, method="highs")
        if lp.status != 0:
            r *= 0.5
            history.append({"iteration": it, "accepted": False, "radius": r,
                            "lp_status": int(lp.status)})
            continue
        w_new = w + lp.x[:n]
        y_new, feas_new, peak_new = measure(w_new)
        better = feas_new and (not feas or peak_new < peak)
        history.append({"iteration": it, "peak_acceleration": peak_new,
                        "feasible": feas_new, "accepted": better, "radius": r})
        if better:
            w, y, feas, peak = w_new, y_new, feas_new, peak_new
            r = min(1.5 * r, 0.3)
        else:
            r *= 0.5
        if r < 1e-3:  # converged: steps this small no longer change the peak
            break
    c = jnp.log(jnp.expm1(jnp.asarray(w)))
    distance = float(df.FreeFormDeceleration(c, duration).travel(V0))
    return {"law": df.FreeFormStop(c, distance), "peak": peak, "feasible": feas,
            "T": duration,
            "history": history}


def per_case_feasible(m):
    return m[1] <= 18.0 and m[2] >= 5e3 and m[3] <= 5e-3


def comfort_feasible(m):
    return m[0] <= 0.5 and m[4] <= 1.0 and m[2] >= 5e3


def comfort_violation(m):
    return max(m[0] / 0.5, m[4] / 1.0, 5e3 / max(m[2], 1.0))


def scenarios(cases):
    return [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in cases for n in LOADS]


_run_batch = eqx.filter_jit(run_batch)


def worst_metrics(law, scen, dt=0.01, tol=1e-7):
    params, v0 = stack_scenarios(scen)
    sols = _run_batch(law, params, v0, dt_save=dt,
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
    ap.add_argument("--coefficients", type=int, default=30,
                    help="B-spline coefficients of the laws of parts 1-2")
    ap.add_argument("--comfort-coefficients", type=int, default=20,
                    help="B-spline coefficients of the law of part 3")
    ap.add_argument("--learning-rate", type=float, default=0.01)
    ap.add_argument("--out", default=os.path.join("results", "tune_study"),
                    help="folder of the figures and the full study.json")
    ap.add_argument("--artefact", default=os.path.join("experiments", "results",
                                                       "tune_deceleration.json"),
                    help="the committed result JSON (with provenance) the README quotes")
    ap.add_argument("--parts", default="1,2,3")
    ap.add_argument("--stop-durations", type=float, nargs="+", default=[12.0, 13.0],
                    help="part 3: the fixed law durations T (s) the SLP is run at")
    ap.add_argument("--slp-iterations", type=int, default=40)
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
    if parts != {1, 2, 3} and os.path.exists(args.artefact):  # keep the parts not run now
        import json

        with open(args.artefact) as f:
            study = json.load(f)
        study.pop("provenance", None)
    study.setdefault("runs", {})
    for p in parts:
        study["runs"][str(p)] = {"steps": args.steps, "learning_rate": args.learning_rate,
                                 "coefficients": args.comfort_coefficients if p == 3 else n,
                                 "slp_polish": args.slp_polish}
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
        law_d, m_d, table = design_free_form_stop(scen, n, distances=(17.9,),
                                                  feasible=per_case_feasible)
        t_design = time.perf_counter() - t0
        res = tune(law_d, scen, problem, steps=args.steps, optimizer=adam(), dt_save=0.02)
        law, w, sols, d_w, which = _final(law_d, res, scen, per_case_w)
        t_tuned, tuned_w, polish = time.perf_counter() - t0, w, None
        if args.slp_polish > 0:
            polish = min_peak_slp(scen, law, iterations=args.slp_polish)
            p_w, p_sols = worst_metrics(polish["law"], scen)
            if per_case_w(p_w) and p_w["_score"] < w["_score"]:
                law, w, sols, which = polish["law"], p_w, p_sols, which + " + SLP"
        wall = time.perf_counter() - t0
        base_w, base_sols = worst_metrics(baseline, scen)
        ok = per_case_w(w)
        fine_w, _ = worst_metrics(law, scen, dt=0.001, tol=1e-9)  # grid/tolerance check
        out = {"wall_time_s": wall, "design_time_s": t_design, "feasible": ok,
               "chosen": which, "law": df.law_to_table(law, "car1"),
               "baseline_worst": base_w, "design_worst": d_w, "tuned_worst": w,
               "tune_feasible": res.feasible, "design_table": table,
               "tuned_worst_1ms_rtol1e-9": fine_w,
               "before_polish_worst": tuned_w, "before_polish_time_s": t_tuned,
               "polish_history": None if polish is None else polish["history"]}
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
        plot_convergence(res.history, os.path.join(args.out, f"convergence_{label}.png"),
                         title=label)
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
    if 3 in parts:
        scen = scenarios("ABC")
        t0 = time.perf_counter()
        runs = []
        for T in args.stop_durations:
            res3 = shortest_stop_slp(scen, args.comfort_coefficients, T,
                                     iterations=args.slp_iterations)
            runs.append(res3)
            print(f"  SLP T = {T:.1f} s: start {res3['start_distance']:.3f} m -> "
                  f"{'feasible' if res3['feasible'] else 'NOT feasible'} "
                  f"{res3['distance']:.3f} m", flush=True)
        wall = time.perf_counter() - t0
        feas = [r for r in runs if r["feasible"]]
        pick = min(feas, key=lambda r: r["distance"]) if feas else min(
            runs, key=lambda r: r["violation"])
        law = pick["law"]
        w, _ = worst_metrics(law, scen)
        d_w, _ = worst_metrics(pick["start_law"], scen)
        ok = comfort_w(w)
        study["shortest_stop"] = {
            "wall_time_s": wall, "feasible": ok, "method": "designed start + SLP",
            "law": df.law_to_table(law, "car1"), "stop_duration_s": pick["T"],
            "design_worst": d_w, "tuned_worst": w,
            "slp_runs": [{k: v for k, v in r.items() if k not in ("law", "start_law")}
                         for r in runs]}
        print(f"shortest comfortable stop: start {d_w['stop_distance']:.3f} m -> SLP "
              f"{w['stop_distance']:.3f} m (floor 9 m), peak "
              f"{w['peak_car_acceleration']:.4f} m/s^2, jerk {w['peak_jerk']:.4f} m/s^3, "
              f"min T {w['min_tension']:.0f} N, feasible {ok}, {wall:.0f} s", flush=True)
    write_json(path, study)
    write_artefact(args.artefact, study)
    print(f"wrote {args.out} and {args.artefact}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
