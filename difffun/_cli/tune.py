"""`difffun tune`: tune a deceleration law for the paper's cases and loads."""

from __future__ import annotations

import os
import time

import jax
import numpy as np

from .._engine.solution import COLUMN_UNITS
from .._errors import DifffunInputError, did_you_mean
from .._io import OutputSet
from .._laws import ConstantDeceleration
from .._plant.params import CASES, paper_case
from .._scenario import LAW_KINDS, Scenario, law_to_table, law_to_toml
from .._tune.stop import tune_stop
from .._tune.tune import run_batch, stack_scenarios
from ..plotting import plot_before_after, plot_convergence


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
        raise DifffunInputError(
            f"--loads: give passenger counts like 0,75,150; got {text!r}") from None
    if not loads or any(n < 0 or not np.isfinite(n) for n in loads):
        raise DifffunInputError("--loads: passenger counts must be finite and >= 0")
    return loads


def _cases(text: str) -> list[str]:
    cases = [c.strip().upper() for c in text.split(",") if c.strip()]
    for c in cases:
        if c not in CASES:
            raise DifffunInputError(f"--cases: unknown case {c!r}; use A, B, C")
    return cases


def _worst(metric_dicts: list[dict]) -> dict:
    """The worst value of each core metric over scenarios (min for min tensions)."""
    return {name: (min if name.endswith("_min_tension") else max)(
        m[name] for m in metric_dicts) for name in metric_dicts[0]}


def _check_options(args) -> None:
    """The numeric options, named as on the command line (before any run)."""
    if not args.max_distance > 0:
        raise DifffunInputError("--max-distance must be > 0 m")
    if args.coefficients < 1:
        raise DifffunInputError("--coefficients must be >= 1 (B-spline weights)")
    if args.steps < 0 or not args.learning_rate > 0:
        raise DifffunInputError("--steps must be >= 0 and --learning-rate > 0")
    if args.law not in LAW_KINDS:
        raise DifffunInputError(f"--law: unknown kind {args.law!r}"
                                f"{did_you_mean(args.law, LAW_KINDS)}; use one of "
                                f"{', '.join(LAW_KINDS)}")


def main(args) -> int:
    cases, loads = _cases(args.cases), _loads(args.loads)
    _check_options(args)
    groups = {c: [c] for c in cases} if args.per_case else {"all": cases}
    t0 = time.perf_counter()
    results = {}
    for name, group in groups.items():
        scen = [Scenario(*paper_case(c, passengers_1=n)) for c in group for n in loads]
        print(f"tuning {args.law} for {name}: {len(scen)} scenarios")
        run = tune_stop(scen, law=args.law, max_distance=args.max_distance,
                        min_tension=args.min_tension, max_residual=args.max_residual,
                        design=args.design, coefficients=args.coefficients,
                        steps=args.steps, learning_rate=args.learning_rate,
                        progress=False if args.quiet else None)
        params, v0 = stack_scenarios(scen)
        base = run_batch(ConstantDeceleration(0.25), params, v0, dt_save=0.01)
        tuned = run_batch(run.law, params, v0, dt_save=0.01)
        results[name] = (group, run, base, tuned)
    wall = time.perf_counter() - t0

    # Everything computed: render and write together (all files or none).
    outputs, scenarios_out, all_base, all_tuned, parameters = OutputSet(), [], [], [], {}
    for name, (group, run, base, tuned) in results.items():
        parameters[name] = law_to_table(run.law, "car1")
        for i in range(len(group) * len(loads)):
            b = jax.tree_util.tree_map(lambda x, i=i: x[i], base)
            t = jax.tree_util.tree_map(lambda x, i=i: x[i], tuned)
            case, load = group[i // len(loads)], loads[i % len(loads)]
            mb, mt = b.metrics(), t.metrics()
            all_base.append(mb)
            all_tuned.append(mt)
            scenarios_out.append({"case": case, "passengers_1": load, "group": name,
                                  "baseline": mb, "tuned": mt})
            outputs.table(os.path.join(args.out, f"tuned_{case}_{load:g}.csv"),
                          t.columns(), COLUMN_UNITS, "--out")
            outputs.add(os.path.join(args.out, f"before_after_{case}_{load:g}.png"),
                        lambda tmp, b=b, t=t, c=case, n=load: plot_before_after(
                            b, t, tmp, title=f"case {c}, {n:g} passengers"), "--out")
        outputs.add(os.path.join(args.out, f"convergence_{name}.png"),
                    lambda tmp, h=run.result.history, n=name: plot_convergence(
                        h, tmp, title=f"{args.law}, {n}"), "--out")
        outputs.text(os.path.join(args.out, f"law_{name}.toml"), law_to_toml(
            run.law, "car1", case=group[0] if len(group) == 1 else None,
            comment="tuned by `difffun tune`; run with `difffun simulate` this file"),
            "--out")
    summary = {
        "law": args.law,
        "parameters": parameters if args.per_case else parameters["all"],
        "scenarios": scenarios_out,
        "worst": {"baseline": _worst(all_base), "tuned": _worst(all_tuned)},
        "feasible": {name: r[1].result.feasible for name, r in results.items()},
        "chosen": {name: r[1].chosen for name, r in results.items()},
        "start": "designed" if args.law == "free_form_stop" and args.design else "default",
        "wall_time_s": wall,
    }
    outputs.json(os.path.join(args.out, "summary.json"), summary, "--out")
    outputs.write()
    w = summary["worst"]

    def peak(m):
        return max(m["car1_peak_acceleration"], m["car2_peak_acceleration"])

    print(f"worst peak car acceleration: baseline {peak(w['baseline']):.3f} -> tuned "
          f"{peak(w['tuned']):.3f} m/s^2 ({wall:.0f} s); wrote {args.out}")
    return 0
