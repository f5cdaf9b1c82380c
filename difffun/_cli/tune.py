"""`difffun tune`: tune a deceleration law for the paper's cases and loads."""

from __future__ import annotations

import dataclasses
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import difffun as df

from .. import _laws
from .._errors import DifffunInputError
from .._io import write_json, write_text
from .._scenario import LAW_KINDS, law_from_table, law_to_table
from .._tune.tune import (
    min_peak_acceleration_problem,
    run_batch,
    stack_scenarios,
    tune,
    worst_of_batch,
)
from ..plotting import plot_before_after, plot_convergence

WORST_IS_MIN = ("wire1_min_tension", "wire2_min_tension")


def add_parser(sub) -> None:
    p = sub.add_parser("tune", help="tune a deceleration law by gradient descent")
    p.add_argument("--law", default="free_form_stop", help="law kind (see [law] kinds)")
    p.add_argument("--cases", default="A,B,C")
    p.add_argument("--loads", default="0,75,150", help="passengers_1 values")
    p.add_argument("--max-distance", type=float, default=18.0, help="m")
    p.add_argument("--min-tension", type=float, default=5e3, help="N")
    p.add_argument("--max-residual", type=float, default=5e-3, help="m")
    p.add_argument("--steps", type=int, default=60, help="Adam steps")
    p.add_argument("--learning-rate", type=float, default=0.01,
                   help="initial Adam step; cosine decay to a tenth over --steps")
    p.add_argument("--coefficients", type=int, default=30,
                   help="B-spline coefficients of free_form_stop / free_form laws")
    p.add_argument("--no-design", dest="design", action="store_false", default=True,
                   help="free_form_stop: start from a flat shape instead of the best "
                        "designed stop (difffun.design_free_form_stop)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--per-case", dest="per_case", action="store_true", default=True)
    mode.add_argument("--one-law", dest="per_case", action="store_false")
    p.add_argument("--out", default=os.path.join("results", "tune"))
    p.set_defaults(func=main)


def _loads(text: str) -> list[float]:
    try:
        loads = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise DifffunInputError(f"--loads: give passenger counts like 0,75,150; got {text!r}") from None
    if not loads or any(n < 0 or not np.isfinite(n) for n in loads):
        raise DifffunInputError("--loads: passenger counts must be finite and >= 0")
    return loads


def worst(metric_dicts: list[dict]) -> dict:
    """The worst value of each core metric over scenarios (min for min tensions)."""
    out = {}
    for name in metric_dicts[0]:
        vals = [m[name] for m in metric_dicts]
        out[name] = min(vals) if name in WORST_IS_MIN else max(vals)
    return out


def initial_law(kind: str, v0: float, max_distance: float, n_coefficients: int = 8):
    """A feasible-ish starting law of a kind: stops within ~90% of ``max_distance``."""

    if kind not in LAW_KINDS:
        raise DifffunInputError(f"--law: unknown kind {kind!r}; use one of {', '.join(LAW_KINDS)}")


    d = 0.99 * max_distance
    v = abs(v0)
    starts = {
        # a plateau shape that stops just inside the limit
        "free_form_stop": lambda: _laws.FreeFormStop(jnp.zeros(n_coefficients), d),
        "free_form": lambda: _laws.FreeFormDeceleration(jnp.zeros(n_coefficients),
                                                        2 * d / v),
        "cycloidal": lambda: _laws.Cycloidal(2 * d / v),
        "polynomial_345": lambda: _laws.Polynomial345(2 * d / v),
        "polynomial_4567": lambda: _laws.Polynomial4567(2 * d / v),
        "constant_deceleration": lambda: _laws.ConstantDeceleration(v * v / (2 * d)),
        "fourier": lambda: _laws.FourierDeceleration(jnp.array([[1.0, 0.0], [0.0, 0.0]]),
                                                     2 * d / v),
    }
    if kind in starts:
        return starts[kind]()
    law, _ = law_from_table({"kind": kind, "on": "car1"})
    return law


def main(args) -> int:


    cases = [c.strip().upper() for c in args.cases.split(",") if c.strip()]
    for c in cases:
        if c not in df.CASES:
            raise DifffunInputError(f"--cases: unknown case {c!r}; use A, B, C")
    loads = _loads(args.loads)
    if not args.max_distance > 0:
        raise DifffunInputError("--max-distance must be > 0 m")
    if args.coefficients < 1:
        raise DifffunInputError("--coefficients must be >= 1 (B-spline weights)")
    if args.steps < 0 or not args.learning_rate > 0:
        raise DifffunInputError("--steps must be >= 0 and --learning-rate > 0")

    def feasible(m):  # worst metrics of design_free_form_stop
        return (m[1] <= args.max_distance and m[2] >= args.min_tension
                and m[3] <= args.max_residual)
    problem = min_peak_acceleration_problem(args.max_distance, args.min_tension,
                                            args.max_residual)
    groups = {c: [c] for c in cases} if args.per_case else {"all": cases}
    designed = args.law == "free_form_stop" and args.design

    t0 = time.perf_counter()
    results = {}
    for name, group in groups.items():
        scen = [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in group for n in loads]
        if designed:
            law0, m0, _ = df.design_free_form_stop(
                scen, args.coefficients, distances=(0.995 * args.max_distance,),
                feasible=feasible)
        else:
            law0 = initial_law(args.law, 3.0, args.max_distance, args.coefficients)
        print(f"tuning {args.law} for {name}: {len(scen)} scenarios"
              + (" from the best designed stop" if designed else ""))
        schedule = optax.cosine_decay_schedule(args.learning_rate, max(args.steps, 1), 0.1)
        res = tune(law0, scen, problem, steps=args.steps, optimizer=optax.adam(schedule))
        params, v0 = stack_scenarios(scen)
        base = run_batch(df.ConstantDeceleration(0.25), params, v0, dt_save=0.01)
        tuned = run_batch(res.law, params, v0, dt_save=0.01)
        chosen = "tuned"
        if designed:  # keep the design if tuning did not improve it (measured)
            mt = [float(x) for x in worst_of_batch(tuned)]
            ok_t, ok_0 = bool(mt[5]) and feasible(mt), bool(m0[5]) and feasible(m0)
            if ok_0 and (not ok_t or m0[0] < mt[0]):
                res = dataclasses.replace(res, law=law0, feasible=True)
                tuned, chosen = run_batch(law0, params, v0, dt_save=0.01), "design"
        results[name] = (group, scen, res, base, tuned, chosen)
    wall = time.perf_counter() - t0

    # Everything computed: now write.


    scenarios_out, all_base, all_tuned, parameters = [], [], [], {}
    for name, (group, scen, res, base, tuned, _) in results.items():
        parameters[name] = law_to_table(res.law, "car1")
        for i, sc in enumerate(scen):
            b = jax.tree_util.tree_map(lambda x, i=i: x[i], base)
            t = jax.tree_util.tree_map(lambda x, i=i: x[i], tuned)
            case = group[i // len(loads)]
            load = loads[i % len(loads)]
            mb, mt = b.metrics(), t.metrics()
            all_base.append(mb)
            all_tuned.append(mt)
            scenarios_out.append({"case": case, "passengers_1": load, "group": name,
                                  "baseline": mb, "tuned": mt})
            t.to_csv(os.path.join(args.out, f"tuned_{case}_{load:g}.csv"))
            plot_before_after(b, t, os.path.join(args.out, f"before_after_{case}_{load:g}.png"),
                              title=f"case {case}, {load:g} passengers")
        plot_convergence(res.history, os.path.join(args.out, f"convergence_{name}.png"),
                         title=f"{args.law}, {name}")
        _write_law_toml(os.path.join(args.out, f"law_{name}.toml"), parameters[name],
                        group[0] if len(group) == 1 else None)
    summary = {
        "law": args.law,
        "parameters": parameters if args.per_case else parameters["all"],
        "scenarios": scenarios_out,
        "worst": {"baseline": worst(all_base), "tuned": worst(all_tuned)},
        "feasible": {name: r[2].feasible for name, r in results.items()},
        "chosen": {name: r[5] for name, r in results.items()},
        "start": "designed" if designed else "default",
        "wall_time_s": wall,
    }
    write_json(os.path.join(args.out, "summary.json"), summary)
    w = summary["worst"]
    print(f"worst peak car acceleration: baseline "
          f"{max(w['baseline']['car1_peak_acceleration'], w['baseline']['car2_peak_acceleration']):.3f}"
          f" -> tuned {max(w['tuned']['car1_peak_acceleration'], w['tuned']['car2_peak_acceleration']):.3f}"
          f" m/s^2 ({wall:.0f} s); wrote {args.out}")
    return 0


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def _write_law_toml(path, table: dict, case) -> None:
    lines = ["# tuned by `difffun tune`; run with `difffun simulate` this file", ""]
    if case is not None:
        lines.append(f'case = "{case}"')
        lines.append("")
    lines.append("[law]")
    for k, v in table.items():
        lines.append(f"{k} = {_toml_value(v)}")
    text = "\n".join(lines) + "\n"
    write_text(path, text)
