"""The tuned laws' comfort under each friction model (issue 14.4).

Reads the laws of ``experiments/results/tune_deceleration.json`` (the per-case laws,
the one law for all nine scenarios and the shortest comfortable stop) and re-simulates
each in its scenarios (per case: that case x 0/75/150 passengers; the others: all
nine; law on car 1 through the planner, 24 s, 10 ms grid, rtol = atol = 1e-8, as the
tuning study measures) under

* the paper's smooth friction mu*N*tanh(v/v_eps), v_eps = 0.005, 0.01 (the preset,
  what the laws were tuned for) and 0.02 m/s;
* event-exact stick-slip friction (``friction_model = "stick_slip"``, static
  friction = rolling friction), where the friction steps at every stick and
  breakaway: the jerk there is a Dirac, reported as the largest step in a car's
  acceleration at a transition, beside the regular part of the jerk.

For each law and model: the worst (over scenarios and both cars) peak acceleration,
peak jerk, stop distance and residual amplitude, the least wire tension, and for
stick-slip the largest acceleration step and the most transitions in one run.

And the cost of the events, tanh against stick-slip in the same run: case A, a 12 s
cycloidal stop on the capstan, 24 s at 1e-8, jitted (car 1's final position): compile
and best-of-5 run time of the forward run and of its jacfwd with respect to the law's
duration (diffrax.ForwardMode).

Usage: python experiments/friction_study.py
       [--study experiments/results/tune_deceleration.json]
       [--out experiments/results/friction_study.json]
"""

from __future__ import annotations

import json
import os
import sys
import time

import diffrax
import jax

import difffun as df

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import study_parser, write_artefact  # noqa: E402

LOADS = (0.0, 75.0, 150.0)
MODELS = {
    "tanh_0.005": {"friction_velocity_scale": 0.005},
    "tanh_0.01": {"friction_velocity_scale": 0.01},
    "tanh_0.02": {"friction_velocity_scale": 0.02},
    "stick_slip": {"friction_model": "stick_slip"},
}


def worst(sols) -> dict:
    """Worst-case comfort metrics over a list of Solutions (both cars)."""
    ms = [s.metrics() for s in sols]

    def over(key, fn=max):
        return fn(fn(m[f"car1_{key}"], m[f"car2_{key}"]) for m in ms)

    out = {
        "peak_acceleration": over("peak_acceleration"),
        "peak_jerk": over("peak_jerk"),
        "stop_distance": over("stop_distance"),
        "residual_amplitude": over("residual_amplitude"),
        "min_tension": min(min(m["wire1_min_tension"], m["wire2_min_tension"])
                           for m in ms),
    }
    events = [s.friction_events for s in sols if s.friction_events is not None]
    if events:
        out["largest_acceleration_step"] = max(float(e.largest_jump()) for e in events)
        out["most_transitions"] = max(int(e.count) for e in events)
    return out


def cost(model: str) -> dict:
    """Compile and run times (s) of a forward run and its jacfwd under ``model``."""
    p, v0 = df.paper_case("A", friction_model=model)
    fwd = df.SolverOptions(adjoint=diffrax.ForwardMode())

    def final(d, options=df.SolverOptions()):
        sol = df.simulate(p, v0, df.Cycloidal(d), options=options, throw=False)
        return sol.car1_position[-1]

    out = {}
    for name, fn in (("forward", jax.jit(final)),
                     ("jacfwd", jax.jit(jax.jacfwd(lambda d: final(d, fwd))))):
        t0 = time.perf_counter()
        fn(12.0).block_until_ready()
        out[f"{name}_compile_s"] = time.perf_counter() - t0
        runs = []
        for i in range(5):
            t0 = time.perf_counter()
            fn(12.0 + 1e-3 * (i + 1)).block_until_ready()
            runs.append(time.perf_counter() - t0)
        out[f"{name}_run_s"] = min(runs)
    return out


def scenarios(which: str):
    cases = df.CASES if which in ("one_law", "shortest_stop") else (which,)
    return [(c, n) for c in cases for n in LOADS]


def main(argv=None) -> int:
    args = study_parser(__doc__, "friction_study.json").parse_args(argv)
    with open(args.study) as f:
        study = json.load(f)
    laws = {c: study["per_case"][c]["law"] for c in df.CASES}
    laws["one_law"] = study["one_law"]["law"]
    laws["shortest_stop"] = study["shortest_stop"]["law"]
    t0 = time.perf_counter()
    table = {}
    for name, law_table in laws.items():
        law, on = df.law_from_table(dict(law_table))
        car = int(on[-1])
        table[name] = {}
        for model, changes in MODELS.items():
            sols = []
            for case, n in scenarios(name):
                p, v0 = df.paper_case(case, passengers_1=n, **changes)
                sols.append(df.plan(p, v0, law, car=car))
            table[name][model] = worst(sols)
            row = table[name][model]
            print(f"{name:14s} {model:11s} peak acc {row['peak_acceleration']:.4f} "
                  f"jerk {row['peak_jerk']:.3f} stop {row['stop_distance']:.3f} "
                  f"residual {row['residual_amplitude'] * 1e3:.2f} mm "
                  f"step {row.get('largest_acceleration_step', float('nan')):.4f}",
                  flush=True)
    wall = time.perf_counter() - t0
    costs = {m: cost(m) for m in ("tanh", "stick_slip")}
    for m, c in costs.items():
        print(f"cost {m:10s} forward compile {c['forward_compile_s']:.1f} s, run "
              f"{c['forward_run_s'] * 1e3:.2f} ms; jacfwd compile "
              f"{c['jacfwd_compile_s']:.1f} s, run {c['jacfwd_run_s'] * 1e3:.2f} ms")
    doc = {"study": os.path.relpath(args.study), "models": MODELS, "loads": LOADS,
           "grid_s": 0.01, "rtol": 1e-8, "table": table, "wall_time_s": wall,
           "cost": costs, "load_average_at_end": os.getloadavg()[0]}
    write_artefact(args.out, doc)
    print(f"wrote {args.out} ({doc['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
