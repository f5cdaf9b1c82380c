"""`difffun tune`: tune a deceleration law for the paper's cases and loads."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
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
from .._tune.polish import lowest_peak, shortest_stop, stop_settings
from .._tune.stop import tune_stop
from .._tune.tune import run_batch, stack_scenarios
from ..plotting import plot_before_after, plot_convergence


def _csv(values) -> str:
    return ",".join(f"{v:g}" for v in np.atleast_1d(values))


def add_parser(sub) -> None:
    # the help's defaults are the library's (as _check_options fills them in)
    cap, car = stop_settings("capstan"), stop_settings("car1")
    stages = {k: _csv(_LOWEST_PEAK[k].default) for k in ("coefficients", "iterations")}
    pipeline = {k: _TUNE_STOP[k].default for k in ("coefficients", "polish")}
    p = sub.add_parser("tune", help="tune a deceleration law (SLP on the capstan, or "
                       "gradient descent and SLP on car 1)")
    p.add_argument("--law", default="free_form_stop", help="law kind (see [law] kinds)")
    p.add_argument("--cases", default="A,B,C")
    p.add_argument("--loads", default="0,75,150", help="passengers_1 values")
    p.add_argument("--max-distance", type=float, default=argparse.SUPPRESS,
                   help="min-peak: stop distance limit, m (default: 18.0)")
    p.add_argument("--min-tension", type=float, default=5e3, help="N")
    p.add_argument("--max-residual", type=float, default=5e-3,
                   help="residual oscillation limit after the law's end, m")
    p.add_argument("--steps", type=int, default=argparse.SUPPRESS,
                   help="min-peak on car 1: Adam steps (default: 60)")
    p.add_argument("--learning-rate", type=float, default=argparse.SUPPRESS,
                   help="min-peak on car 1: initial Adam step; cosine decay to a tenth "
                   "over --steps (default: 0.01)")
    p.add_argument("--problem", choices=("min-peak", "shortest-stop"),
                   default="min-peak",
                   help="min-peak: the lowest worst peak car acceleration within "
                   "--max-distance, --min-tension, --max-residual (on the capstan: "
                   "designed start + SLP stages on more and more weights; on car 1: "
                   "design, Adam, SLP polish); shortest-stop: the shortest stop with "
                   "peak car acceleration <= --max-acceleration, jerk <= --max-jerk, "
                   "tensions >= --min-tension and residuals <= --max-residual "
                   "(designed start + SLP at each of --stop-durations)")
    p.add_argument("--coefficients", default=argparse.SUPPRESS, metavar="N[,N...]",
                   help="B-spline coefficients of free_form_stop / free_form laws; "
                   "min-peak on the capstan: one per SLP stage (default: "
                   f"{stages['coefficients']}; min-peak on car 1: "
                   f"{pipeline['coefficients']}; shortest-stop: {cap['coefficients']} "
                   f"on the capstan, {car['coefficients']} on car 1)")
    p.add_argument("--polish", default=argparse.SUPPRESS, metavar="N[,N...]",
                   help="SLP iterations: min-peak on the capstan, one per stage of "
                   f"--coefficients (default: {stages['iterations']}); min-peak on car "
                   "1, the minimax polish after Adam (default: "
                   f"{pipeline['polish']}; 0 for none); shortest-stop, the search at "
                   "each of --stop-durations "
                   f"(default: {cap['iterations']} on the capstan, {car['iterations']} "
                   "on car 1)")
    p.add_argument("--max-acceleration", type=float, default=argparse.SUPPRESS,
                   help="shortest-stop: peak car acceleration limit, m/s^2 "
                   "(default: 0.5)")
    p.add_argument("--max-jerk", type=float, default=argparse.SUPPRESS,
                   help="shortest-stop: peak car jerk limit, m/s^3 (default: 1.0)")
    p.add_argument("--stop-durations", default=argparse.SUPPRESS, metavar="T,...",
                   help="shortest-stop: the law durations tried, s, in turn (default: "
                   f"{_csv(cap['durations'])} on the capstan, {_csv(car['durations'])} "
                   "on car 1)")
    p.add_argument("--sample-interval", type=float, default=argparse.SUPPRESS,
                   metavar="S",
                   help="shortest-stop: the SLP's sample interval, s, in (0, 0.1]; the "
                   "run is split into equal intervals, the nearest to S (default: "
                   "0.01)")
    p.add_argument("--guard", type=float, default=argparse.SUPPRESS,
                   metavar="FRACTION",
                   help="shortest-stop: the fraction in [0, 1) by which the SLP "
                   "tightens the acceleration, jerk and residual limits, so that the "
                   f"peaks between its samples meet them (default: {cap['guard']:g} on "
                   f"the capstan, {car['guard']:g} on car 1)")
    p.add_argument("--warm-start", action=argparse.BooleanOptionalAction,
                   default=argparse.SUPPRESS,
                   help="shortest-stop: start each of --stop-durations after the first "
                   "from the result of the one before (cut to its duration) instead of "
                   "the designed shape (default: on for the capstan, whose defaults "
                   f"shorten the law from {cap['durations'][0]:g} s to "
                   f"{cap['durations'][-1]:g} s; off on car 1)")
    p.add_argument("--on", choices=("car1", "capstan"), default=argparse.SUPPRESS,
                   help="where the law is imposed: car 1 (through the planner) or the "
                   "capstan's rim (default: capstan for free_form_stop; car1 for the "
                   "other laws, which only min-peak's Adam tunes)")
    p.add_argument("--no-design", dest="design", action="store_false",
                   default=argparse.SUPPRESS,
                   help="min-peak on car 1 with free_form_stop: start from a flat "
                   "shape instead of the best designed stop "
                   "(difffun.design_free_form_stop)")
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


#: The options of one problem only, and their defaults (the other problem refuses
#: them: an option that would be ignored is an error, not a silent no-op).
_MIN_PEAK_ONLY = {"max_distance": 18.0, "steps": 60,
                  "learning_rate": 0.01, "design": True}
_SHORTEST_ONLY = {"max_acceleration": 0.5, "max_jerk": 1.0, "stop_durations": None,
                  "sample_interval": 0.01, "guard": None, "warm_start": None}
#: The library's defaults the CLI's are (shortest_stop's: stop_settings, per place).
_LOWEST_PEAK = inspect.signature(lowest_peak).parameters
_TUNE_STOP = inspect.signature(tune_stop).parameters
#: The options of min-peak's pipeline on car 1 (design, Adam, polish) that the
#: capstan's SLP stages do not have.
_CAR1_PIPELINE_ONLY = ("steps", "learning_rate", "design")


def _flag(name: str) -> str:
    return {"design": "--no-design", "warm_start": "--[no-]warm-start"}.get(
        name, "--" + name.replace("_", "-"))


def _counts(text, flag: str, one: bool) -> list[int]:
    """``--coefficients`` / ``--polish``: integers, comma-separated (one only where
    ``one``)."""
    try:
        values = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise DifffunInputError(f"{flag}: give whole numbers like 150,300; got "
                                f"{text!r}") from None
    if not values or (one and len(values) != 1):
        raise DifffunInputError(
            f"{flag}: give one number" + ("" if one else " or one per SLP stage")
            + f" (a list is for --problem min-peak on the capstan); got {text!r}")
    return values


def _problem_options(args) -> None:
    """Refuse the other problem's options; fill in this problem's defaults."""
    shortest = args.problem == "shortest-stop"
    own, other = (_SHORTEST_ONLY, _MIN_PEAK_ONLY) if shortest else (
        _MIN_PEAK_ONLY, _SHORTEST_ONLY)
    for name in other:
        if hasattr(args, name):
            other_problem = "min-peak" if shortest else "shortest-stop"
            raise DifffunInputError(
                f"{_flag(name)} is an option of --problem {other_problem}, not of "
                f"--problem {args.problem}; leave it out")
    if not hasattr(args, "on"):
        args.on = "capstan" if args.law == "free_form_stop" else "car1"
    if not shortest and args.on == "capstan":
        for name in _CAR1_PIPELINE_ONLY:
            if hasattr(args, name):
                raise DifffunInputError(
                    f"{_flag(name)} is an option of --problem min-peak --on car1 (its "
                    "Adam pipeline), not of the capstan's SLP stages; leave it out "
                    "or add --on car1")
    for name, value in {**own, **other}.items():
        if not hasattr(args, name):
            setattr(args, name, value)


def _check_options(args) -> None:
    """The numeric options, named as on the command line (before any run); fills in
    the problem's defaults."""
    _problem_options(args)
    shortest = args.problem == "shortest-stop"
    capstan = args.on == "capstan"
    stages = capstan and not shortest  # min-peak's SLP stages on the capstan
    if args.law not in LAW_KINDS:
        raise DifffunInputError(f"--law: unknown kind {args.law!r}"
                                f"{did_you_mean(args.law, LAW_KINDS)}; use one of "
                                f"{', '.join(LAW_KINDS)}")
    if stages and args.law != "free_form_stop":
        raise DifffunInputError(f"--on capstan tunes a free_form_stop law; got --law "
                                f"{args.law} (add --on car1 for Adam on car 1)")
    args.coefficients = getattr(args, "coefficients", None)  # None: the default
    args.polish = getattr(args, "polish", None)
    polish_given = args.polish is not None
    # the defaults are the library's: lowest_peak's stages on the capstan,
    # tune_stop's pipeline on car 1, shortest_stop's per place
    place = (stop_settings(args.on, guard=args.guard, warm_start=args.warm_start)
             if shortest else None)
    if stages:
        sizes, steps = (_LOWEST_PEAK[k].default for k in ("coefficients", "iterations"))
    elif shortest:
        sizes, steps = place["coefficients"], place["iterations"]
    else:
        sizes, steps = (_TUNE_STOP[k].default for k in ("coefficients", "polish"))
    if args.coefficients is None:
        args.coefficients = _csv(sizes)
    if args.polish is None:
        args.polish = _csv(steps)
    args.coefficients = _counts(args.coefficients, "--coefficients", not stages)
    args.polish = _counts(args.polish, "--polish", not stages)
    if stages and len(args.polish) == 1:  # one number: every stage's
        args.polish = args.polish * len(args.coefficients)
    elif stages and not polish_given and len(args.coefficients) == 1:
        args.polish = args.polish[:1]  # one stage: the first stage's default
    if stages and len(args.coefficients) != len(args.polish):
        raise DifffunInputError(
            "--coefficients and --polish: one number per SLP stage each, as many of "
            f"one as of the other; got {len(args.coefficients)} and "
            f"{len(args.polish)}")
    if not stages:
        args.coefficients, args.polish = args.coefficients[0], args.polish[0]
    if shortest:  # the library's defaults for the place
        if args.stop_durations is None:
            args.stop_durations = _csv(place["durations"])
        args.guard, args.warm_start = place["guard"], place["warm_start"]
    if min(np.atleast_1d(args.polish)) < 0:
        raise DifffunInputError("--polish must be >= 0 SLP iterations")
    if shortest:
        try:
            args.stop_durations = [float(x) for x in
                                   str(args.stop_durations).split(",") if x.strip()]
        except ValueError:
            raise DifffunInputError("--stop-durations: give law durations in s like "
                                    f"12,13; got {args.stop_durations!r}") from None
        if not args.stop_durations or not all(
                T > 0 and np.isfinite(T) for T in args.stop_durations):
            raise DifffunInputError("--stop-durations must be finite and > 0 s")
        if not args.max_acceleration > 0 or not args.max_jerk > 0:
            raise DifffunInputError("--max-acceleration (m/s^2) and --max-jerk "
                                    "(m/s^3) must be > 0")
        if not (0 < args.sample_interval <= 0.1):
            raise DifffunInputError("--sample-interval must be in (0, 0.1] s (the "
                                    f"SLP's samples); got {args.sample_interval}")
        if not (0 <= args.guard < 1):
            raise DifffunInputError("--guard is a fraction in [0, 1) of the limits "
                                    f"(e.g. 0.01 for 1%); got {args.guard}")
        if args.law != "free_form_stop":
            raise DifffunInputError("--problem shortest-stop tunes a free_form_stop "
                                    f"law; got --law {args.law}")
        if args.coefficients < 4:
            raise DifffunInputError("--coefficients must be >= 4 for shortest-stop")
    if not args.max_distance > 0:
        raise DifffunInputError("--max-distance must be > 0 m")
    if not args.max_residual > 0:
        raise DifffunInputError("--max-residual must be > 0 m (the residual "
                                f"oscillation limit); got {args.max_residual}")
    if min(np.atleast_1d(args.coefficients)) < (4 if stages else 1):
        raise DifffunInputError(
            "--coefficients must be >= 4 B-spline weights per SLP stage on the capstan"
            if stages else "--coefficients must be >= 1 (B-spline weights)")
    if args.steps < 0 or not args.learning_rate > 0:
        raise DifffunInputError("--steps must be >= 0 and --learning-rate > 0")


def main(args) -> int:
    cases, loads = _cases(args.cases), _loads(args.loads)
    _check_options(args)
    groups = {c: [c] for c in cases} if args.per_case else {"all": cases}
    t0 = time.perf_counter()
    results = {}
    for name, group in groups.items():
        scen = [Scenario(*paper_case(c, passengers_1=n)) for c in group for n in loads]
        print(f"tuning {args.law} for {name} ({args.problem}): {len(scen)} scenarios")
        run = _run_problem(args, scen)
        params, v0 = stack_scenarios(scen)
        base = run_batch(ConstantDeceleration(0.25), params, v0, dt_save=0.01)
        tuned = run_batch(run.law, params, v0, on=run.on, dt_save=0.01)
        results[name] = (group, run, base, tuned)
    wall = time.perf_counter() - t0

    # Everything computed: render and write together (all files or none).
    outputs, scenarios_out, all_base, all_tuned, parameters = OutputSet(), [], [], [], {}
    for name, (group, run, base, tuned) in results.items():
        parameters[name] = law_to_table(run.law, run.on)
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
                    lambda tmp, h=run.history, n=name: plot_convergence(
                        h, tmp, title=f"{args.law}, {args.problem}, {n}"), "--out")
        outputs.text(os.path.join(args.out, f"law_{name}.toml"), law_to_toml(
            run.law, run.on, case=group[0] if len(group) == 1 else None,
            comment="tuned by `difffun tune`; run with `difffun simulate` this file"),
            "--out")
    summary = {
        "law": args.law,
        "parameters": parameters if args.per_case else parameters["all"],
        "scenarios": scenarios_out,
        "worst": {"baseline": _worst(all_base), "tuned": _worst(all_tuned)},
        "problem": args.problem,
        "limits": ({"max_acceleration": args.max_acceleration, "max_jerk": args.max_jerk,
                    "min_tension": args.min_tension, "max_residual": args.max_residual,
                    "sample_interval": args.sample_interval, "guard": args.guard,
                    "warm_start": args.warm_start}
                   if args.problem == "shortest-stop" else
                   {"max_distance": args.max_distance, "min_tension": args.min_tension,
                    "max_residual": args.max_residual}),
        "on": args.on,
        "feasible": {name: r[1].feasible for name, r in results.items()},
        "chosen": {name: r[1].chosen for name, r in results.items()},
        "start": (("tail shape, then warm starts" if args.warm_start
                   and len(args.stop_durations) > 1 else "tail shape")
                  if args.problem == "shortest-stop" else "tail shape"
                  if args.on == "capstan" else "designed"
                  if args.law == "free_form_stop" and args.design else "default"),
        "wall_time_s": wall,
    }
    outputs.json(os.path.join(args.out, "summary.json"), summary, "--out")
    outputs.write()
    w = summary["worst"]

    def peak(m):
        return max(m["car1_peak_acceleration"], m["car2_peak_acceleration"])

    def stop(m):
        return max(m["car1_stop_distance"], m["car2_stop_distance"])

    if args.problem == "shortest-stop":
        jerk = max(w["tuned"]["car1_peak_jerk"], w["tuned"]["car2_peak_jerk"])
        res = max(w["tuned"]["car1_residual_amplitude"],
                  w["tuned"]["car2_residual_amplitude"])
        print(f"worst stop distance: {stop(w['tuned']):.3f} m (peak car acceleration "
              f"{peak(w['tuned']):.3f} m/s^2, jerk {jerk:.3f} m/s^3, residual "
              f"{1e3 * res:.2f} mm; feasible "
              f"{all(summary['feasible'].values())}; {wall:.0f} s); wrote {args.out}")
    else:
        print(f"worst peak car acceleration: baseline {peak(w['baseline']):.3f} -> "
              f"tuned {peak(w['tuned']):.4f} m/s^2 ({wall:.0f} s); wrote {args.out}")
    return 0


@dataclasses.dataclass(frozen=True)
class _Run:
    law: object
    feasible: bool
    chosen: str
    history: dict  # for plot_convergence: step, objective, max_violation
    on: str = "car1"


def _run_problem(args, scen) -> _Run:
    """Call the library for the chosen problem (no decisions of its own)."""
    progress = False if args.quiet else None  # the bars: unless -q, on a terminal
    if args.problem == "shortest-stop":
        res = shortest_stop(scen, on=args.on, coefficients=args.coefficients,
                            durations=args.stop_durations, iterations=args.polish,
                            max_acceleration=args.max_acceleration,
                            max_jerk=args.max_jerk, min_tension=args.min_tension,
                            max_residual=args.max_residual,
                            dt_save=args.sample_interval, guard=args.guard,
                            warm_start=args.warm_start,
                            progress=progress)
        h = [r for r in res.history if r["accepted"]]  # the iterates, not the trials
        return _Run(res.law, res.feasible, f"SLP at T = {res.duration:g} s", {
            "step": [r["iteration"] for r in h],
            "objective": [r["distance"] for r in h],
            "max_violation": [r["violation"] - 1.0 for r in h]}, res.on)
    if args.on == "capstan":  # the SLP stages from the designed start
        res = lowest_peak(scen, coefficients=args.coefficients,
                          iterations=args.polish, max_distance=args.max_distance,
                          min_tension=args.min_tension, max_residual=args.max_residual,
                          progress=progress)
        h = [r for r in res.history if r["accepted"]]
        return _Run(res.law, res.feasible,
                    "SLP stages of " + ", ".join(map(str, args.coefficients))
                    + f" weights (the {res.law.coefficients.shape[0]}-weight stage's "
                    f"law) at T = {res.duration:.3f} s", {
                        "step": list(range(len(h))),
                        "objective": [r["peak_acceleration"] for r in h],
                        "max_violation": [np.nan if r["violation"] is None
                                          else r["violation"] for r in h]}, res.on)
    run = tune_stop(scen, law=args.law, max_distance=args.max_distance,
                    min_tension=args.min_tension, max_residual=args.max_residual,
                    design=args.design, coefficients=args.coefficients,
                    steps=args.steps, learning_rate=args.learning_rate,
                    polish=args.polish, progress=progress)
    return _Run(run.law, run.feasible, run.chosen, run.result.history)
