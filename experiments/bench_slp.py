"""What an SLP step of ``difffun tune`` costs, and the LP solved two ways.

Both SLP problems of the CLI, one law for all nine scenarios (A/B/C × 0/75/150
passengers), each for a few SLP steps:

* ``shortest-stop``: ``df.shortest_stop`` with the CLI's defaults until 2026-12-17
  (law on the capstan, 100 weights, T = 12 s, samples every 10 ms);
* ``min-peak``: ``df.polish_min_peak`` of a 30-weight ``FreeFormStop`` on car 1 (the
  law size of the CLI's car-1 pipeline), stop ≤ 18 m, from a flat start (no design,
  no Adam: its LPs are not the CLI's).

The step's figures are medians: the LPs over every step, the linearisation and the
re-simulation over the steps after the first (which compiles); a step is their sum
(building the LP's rows is left out). Since 2026-12-24 a step after a rejected one
reuses the Jacobian (the weights did not move), so such a step costs its LP and
re-simulation only; where fewer than three linearisations were computed, the last is
repeated, compiled, to time one.

Each step's linearisation (``jax.jacfwd`` through the solve) and re-simulation are
timed, and every LP the steps posed is kept and solved again two ways in this run:
HiGHS given every row at once (the SLP before 2026-12-17's constraint generation)
and ``_trust_lp`` (constraint generation). The table gives both times, their ratio,
the rows solved, and the largest difference of the two optima. With ``--end-to-end``
it also runs ``difffun tune --problem shortest-stop --one-law`` in fresh processes:
with the defaults it had before constraint generation (100 weights, T = 12 s, 40
steps, a 1% guard) once with the full LP and once with constraint generation, then
with today's defaults (whose law is re-simulated at 1 ms / rtol 1e-9): the stop
distance each reaches and its wall time; and ``difffun tune --one-law`` (min-peak)
with today's defaults (on the capstan, SLP stages of 150 and 300 weights since
2026-12-24), its law re-simulated at 1 ms / rtol 1e-9: the worst peak car
acceleration it reaches and its wall time; and ``difffun tune`` (min-peak, per case,
the CLI's default problem) with today's defaults: each case's worst peak car
acceleration (10 ms samples) and the wall time.

Writes ``experiments/results/bench_slp.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import difffun as df  # noqa: E402
from difffun._plant.params import CASES  # noqa: E402
from difffun._tune import polish  # noqa: E402
from difffun._tune.stop import starting_law  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import write_artefact  # noqa: E402

LOADS = (0.0, 75.0, 150.0)


def full_lp(cost, a_ub, b_ub, w, r, n_extra):
    """The LP with every row at once (what ``_trust_lp`` did before)."""
    from scipy.optimize import linprog

    n = w.size
    lo = np.maximum(-r * w.max(), 1e-3 * w.max() - w)
    bounds = [*zip(lo, np.full(n, r * w.max()), strict=True)] + [(0.0, None)] * n_extra
    lp = linprog(cost, A_ub=a_ub, b_ub=b_ub,
                 A_eq=np.concatenate([np.ones(n), np.zeros(n_extra)])[None], b_eq=[0.0],
                 bounds=bounds, method="highs")
    return (None if lp.status != 0 else lp.x[:n]), int(lp.status), lp


def lp_value(cost, a_ub, b_ub, step, n_extra):
    """The LP's objective at ``step``, its extra variables at the least values (≥ 0)
    that make their rows hold (in the SLP each row has at most one extra variable,
    with a negative coefficient), and the largest violation of the rows without an
    extra variable (hard rows): how the two solutions are compared."""
    n = step.size
    excess = a_ub[:, :n] @ step - b_ub
    extras = np.zeros(n_extra)
    for j in range(n_extra):
        col = a_ub[:, n + j]
        on = col < 0
        if on.any():
            extras[j] = max(0.0, float((excess[on] / -col[on]).max()))
    hard = ~(a_ub[:, n:] != 0).any(axis=1)
    return float(cost[n:] @ extras), float(max(0.0, excess[hard].max(initial=0.0)))


def record_steps(problem: str, steps: int) -> dict:
    """Run ``steps`` SLP steps of ``problem``, timing the linearisation, each LP and
    each re-simulation; return the times and the LPs posed."""
    scen = [df.Scenario(*df.paper_case(c, passengers_1=n))
            for c in CASES for n in LOADS]
    times = {"jacobian_s": [], "lp_s": [], "resimulation_s": []}
    lps = []
    orig_region, orig_lp = polish._trust_region, polish._trust_lp

    last = {}

    def region(w, y, cur, *, jac, measure, **kw):
        def timed_jac(x):
            last.update(jac=jac, x=x)
            t0 = time.perf_counter()
            out = jax.block_until_ready(jac(x))
            times["jacobian_s"].append(time.perf_counter() - t0)
            return out

        def timed_measure(x):
            t0 = time.perf_counter()
            out = measure(x)
            times["resimulation_s"].append(time.perf_counter() - t0)
            return out

        return orig_region(w, y, cur, jac=timed_jac, measure=timed_measure, **kw)

    def lp(*args):
        lps.append(args)
        t0 = time.perf_counter()
        out = orig_lp(*args)
        times["lp_s"].append(time.perf_counter() - t0)
        return out

    polish._trust_region, polish._trust_lp = region, lp
    try:
        t0 = time.perf_counter()
        if problem == "shortest-stop":
            res = polish.shortest_stop(scen, on="capstan", coefficients=100,
                                       durations=(12.0,), iterations=steps,
                                       guard=0.01)  # those defaults' guard
        else:
            law = starting_law("free_form_stop", 3.0, 18.0, 30)
            res = polish.polish_min_peak(law, scen, iterations=steps)
        wall = time.perf_counter() - t0
        # A step after a rejection reuses the Jacobian (the weights did not move): if
        # fewer than three were computed, the last one again, compiled, to time it.
        while len(times["jacobian_s"]) < 3:
            t1 = time.perf_counter()
            jax.block_until_ready(last["jac"](last["x"]))
            times["jacobian_s"].append(time.perf_counter() - t1)
    finally:
        polish._trust_region, polish._trust_lp = orig_region, orig_lp
    return {"times": times, "lps": lps, "wall_s": wall,
            "accepted_steps": sum(bool(h["accepted"]) for h in res.history[1:])}


def compare_lps(lps, repeat: int) -> list[dict]:
    rows = []
    for args in lps:
        cost, a_ub, b_ub, w, r, n_extra = args
        best_full = best_cg = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            x_full, st_full, _ = full_lp(*args)
            best_full = min(best_full, time.perf_counter() - t0)
            solved = []
            import scipy.optimize

            real = scipy.optimize.linprog

            def counting(c, A_ub, b_ub, real=real, solved=solved, **kw):
                solved.append(A_ub.shape[0])
                return real(c, A_ub=A_ub, b_ub=b_ub, **kw)

            scipy.optimize.linprog = counting
            try:
                t0 = time.perf_counter()
                x_cg, st_cg = polish._trust_lp(*args)
                best_cg = min(best_cg, time.perf_counter() - t0)
            finally:
                scipy.optimize.linprog = real
        entry = {"rows": int(a_ub.shape[0]), "weights": int(w.size),
                 "status_full": st_full, "status_generation": st_cg,
                 "full_s": best_full, "generation_s": best_cg,
                 "speedup": best_full / best_cg, "lps_solved": len(solved),
                 "largest_lp_rows": int(max(solved))}
        if x_full is not None and x_cg is not None:
            vf, hard_full = lp_value(cost, a_ub, b_ub, x_full, n_extra)
            vc, hard_cg = lp_value(cost, a_ub, b_ub, x_cg, n_extra)
            entry.update(value_full=vf, value_generation=vc,
                         hard_row_violation_full=hard_full,
                         hard_row_violation_generation=hard_cg,
                         relative_value_difference=abs(vc - vf) / max(1.0, abs(vf)),
                         largest_step_difference=float(np.abs(x_full - x_cg).max()),
                         step_scale=float(r * w.max()))
        rows.append(entry)
    return rows


_END_TO_END = """
import glob, json, sys, time
sys.argv = ["difffun"]
sys.path.insert(0, {here!r})
if {full!r}:
    import bench_slp
    from difffun._tune import polish
    polish._trust_lp = lambda *a: bench_slp.full_lp(*a)[:2]
import difffun
assert difffun.__file__.startswith({root!r}), difffun.__file__
from difffun._cli import main
from difffun._cli import tune as cli_tune
from difffun._cli.main import _build_parser
argv = ["tune", "--problem", {problem!r}, "--out", {out!r}, *{flags!r}]
resolved = _build_parser().parse_args(argv)
cli_tune._check_options(resolved)  # the options as the CLI resolves them
t0 = time.perf_counter()
rc = main(argv)
wall = time.perf_counter() - t0
s = json.load(open({out!r} + "/summary.json"))
w = s["worst"]["tuned"]
out = {{"rc": rc, "wall_s": wall, "flags": {flags!r},
    "resolved": {{"coefficients": resolved.coefficients,
                 "stop_durations": getattr(resolved, "stop_durations", None),
                 "polish": resolved.polish, "guard": getattr(resolved, "guard", None),
                 "warm_start": getattr(resolved, "warm_start", None),
                 "on": resolved.on}},
    "stop_distance_m": max(w["car1_stop_distance"], w["car2_stop_distance"]),
    "peak_acceleration": max(w["car1_peak_acceleration"], w["car2_peak_acceleration"]),
    "peak_jerk": max(w["car1_peak_jerk"], w["car2_peak_jerk"]),
    "residual_m": max(w["car1_residual_amplitude"], w["car2_residual_amplitude"]),
    "feasible": all(s["feasible"].values()), "limits": s["limits"],
    "chosen": s["chosen"],
    "peak_acceleration_per_group": {{g: max(max(x["tuned"]["car1_peak_acceleration"],
                                               x["tuned"]["car2_peak_acceleration"])
                                           for x in s["scenarios"] if x["group"] == g)
                                    for g in s["feasible"]}}}}
if {fine!r}:  # the law re-simulated at 1 ms / rtol 1e-9, as the tuning study checks
    import difffun as df
    from difffun._plant.params import CASES
    from tune_deceleration import worst_metrics
    law, on = df.law_from_table(difffun._scenario.read_toml(
        glob.glob({out!r} + "/law_*.toml")[0])["law"])
    scen = [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in CASES
            for n in (0.0, 75.0, 150.0)]
    f, _ = worst_metrics(law, scen, on=on, dt=0.001, tol=1e-9)
    out["fine_1ms_rtol1e-9"] = {{k: f[k] for k in ("stop_distance",
        "peak_car_acceleration", "peak_jerk", "min_tension", "residual")}}
    lim = s["limits"]  # the true limits (the guard tightens only the SLP's samples)
    if {problem!r} == "shortest-stop":
        out["fine_feasible"] = bool(
            f["peak_car_acceleration"] <= lim["max_acceleration"]
            and f["peak_jerk"] <= lim["max_jerk"]
            and f["min_tension"] >= lim["min_tension"]
            and f["residual"] <= lim["max_residual"])
    else:
        out["fine_feasible"] = bool(f["stop_distance"] <= lim["max_distance"]
            and f["min_tension"] >= lim["min_tension"]
            and f["residual"] <= lim["max_residual"])
print("RESULT " + json.dumps(out))
"""

#: The CLI's shortest-stop defaults before 2026-12-17's constraint generation (100
#: weights, T = 12 s, 40 steps, a 1% guard), run with each LP; then the CLI's defaults
#: of today.
_OLD_DEFAULTS = ["--one-law", "--coefficients", "100", "--stop-durations", "12",
                 "--polish", "40", "--guard", "0.01"]
_RUNS = (("full_lp", "shortest-stop", True, _OLD_DEFAULTS, False),
         ("constraint_generation", "shortest-stop", False, _OLD_DEFAULTS, False),
         ("defaults", "shortest-stop", False, ["--one-law"], True),
         ("min_peak_defaults", "min-peak", False, ["--one-law"], True),
         ("min_peak_per_case_defaults", "min-peak", False, ["--per-case"], False))


def end_to_end() -> dict:
    out = {}
    here = os.path.dirname(os.path.abspath(__file__))
    # the child imports the same difffun as this process (a worktree's, say)
    root = os.path.dirname(os.path.dirname(os.path.abspath(df.__file__)))
    env = {**os.environ, "DIFFFUN_NO_CACHE": "1",
           "PYTHONPATH": os.pathsep.join(
               [root, *filter(None, [os.environ.get("PYTHONPATH")])])}
    for name, problem, full, flags, fine in _RUNS:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            run = subprocess.run(
                [sys.executable, "-c", _END_TO_END.format(
                    full=full, here=here, root=root, out=os.path.join(d, "o"),
                    flags=flags, fine=fine, problem=problem)],
                capture_output=True, text=True, env=env, check=True)
            line = [x for x in run.stdout.splitlines() if x.startswith("RESULT ")][-1]
            out[name] = json.loads(line[len("RESULT "):])
            out[name]["process_wall_s"] = time.perf_counter() - t0
        r, key = out[name], ("stop_distance" if problem == "shortest-stop"
                             else "peak_car_acceleration")
        got = r["stop_distance_m" if problem == "shortest-stop"
                else "peak_acceleration"]
        print(f"  CLI {problem} {' '.join(flags) or 'defaults'}, {name}: "
              f"{got:.4f} (feasible {r['feasible']}), {r['wall_s']:.0f} s"
              + (f"; at 1 ms / 1e-9 {r['fine_1ms_rtol1e-9'][key]:.4f}, "
                 f"feasible {r['fine_feasible']}" if fine else ""), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6, help="SLP steps per problem")
    ap.add_argument("--repeat", type=int, default=2, help="solves of each LP (best)")
    ap.add_argument("--end-to-end", action="store_true",
                    help="also run the CLI's one-law problems in fresh processes")
    ap.add_argument("--out", default=os.path.join("experiments", "results",
                                                  "bench_slp.json"))
    args = ap.parse_args()
    res = {"steps": args.steps, "problems": {}}
    for problem in ("shortest-stop", "min-peak"):
        rec = record_steps(problem, args.steps)
        lps = compare_lps(rec["lps"], args.repeat)
        t = rec["times"]
        jac = float(np.median(t["jacobian_s"][1:]))  # the first one compiles
        resim = float(np.median(t["resimulation_s"][1:]))
        lp_full = float(np.median([x["full_s"] for x in lps]))
        lp_cg = float(np.median([x["generation_s"] for x in lps]))
        res["problems"][problem] = {
            "jacobian_s": t["jacobian_s"], "resimulation_s": t["resimulation_s"],
            "lps": lps,
            "median": {"jacobian_s": jac, "resimulation_s": resim, "lp_full_s": lp_full,
                       "lp_generation_s": lp_cg, "lp_speedup": lp_full / lp_cg,
                       "step_full_s": jac + resim + lp_full,
                       "step_generation_s": jac + resim + lp_cg,
                       "step_speedup": (jac + resim + lp_full) / (jac + resim + lp_cg)},
            "largest_relative_value_difference": max(
                x.get("relative_value_difference", 0.0) for x in lps),
            "largest_hard_row_violation": max(
                max(x.get("hard_row_violation_full", 0.0),
                    x.get("hard_row_violation_generation", 0.0)) for x in lps),
            "accepted_steps": rec["accepted_steps"],
        }
        m = res["problems"][problem]["median"]
        print(f"{problem}: {lps[0]['rows']:,} rows x {lps[0]['weights']} weights; "
              f"LP {m['lp_full_s']:.2f} s -> {m['lp_generation_s']:.2f} s "
              f"({m['lp_speedup']:.1f}x); step (jacobian {jac:.2f} s, re-simulation "
              f"{resim:.2f} s) {m['step_full_s']:.2f} s -> "
              f"{m['step_generation_s']:.2f} s "
              f"({m['step_speedup']:.2f}x); optima differ by <= "
              f"{res['problems'][problem]['largest_relative_value_difference']:.1e}",
              flush=True)
    if args.end_to_end:
        res["end_to_end"] = end_to_end()
    write_artefact(args.out, res)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
