"""The ``difffun crane`` sub-command: the slides' runs, optional tuning, files.

``difffun crane --run 1,2,3 [--tune] [--out results/crane]`` simulates the slides' runs
with the default gains, optionally tunes the gains on the tuning task, then writes
``summary.json`` (per run the metrics of :class:`~difffun.crane.CraneMetrics`), one CSV
trajectory and one PNG per run (and per tuned member). Everything is computed before
anything is written, and every file is written atomically.
"""

from __future__ import annotations

import os

import jax
import numpy as np

from .._errors import DifffunInputError
from .._io import write_json
from ._control import default_gains
from ._params import SLIDE_RUNS, slide_run
from ._plot import plot_comparison, plot_run
from ._simulate import simulate
from ._solution import METRIC_UNITS, metrics
from ._tune import TRANSPORT_LIMITS, TUNING_MASSES, evaluate_gains, transport_task, tune

__all__ = ["add_parser", "main"]


def _run_numbers(text: str) -> list[int]:

    parts = [s.strip() for s in str(text).split(",") if s.strip()]
    if not parts:
        raise DifffunInputError(
            "no slide run given to --run; give some of 1, 2, 3 (e.g. --run 1,2,3)"
        )
    runs = []
    for s in parts:
        if not s.isdigit() or int(s) not in SLIDE_RUNS:
            raise DifffunInputError(
                f"unknown slide run {s!r} in --run; the slides have runs 1, 2 and 3"
            )
        if int(s) not in runs:
            runs.append(int(s))
    return runs


def _tuning(steps: int):
    """Tune on the transport task; the summary entry, solutions and comparison plots."""


    task = transport_task()
    nominal = jax.tree_util.tree_map(lambda a: a[1], task)  # the 1 kg member
    start = default_gains(nominal.params, nominal.target)
    result = tune(start, task, TRANSPORT_LIMITS, steps=steps, progress=None)
    defaults = jax.vmap(lambda s: default_gains(s.params, s.target))(task)
    before = evaluate_gains(defaults, task, TRANSPORT_LIMITS).raise_if_failed()
    after = evaluate_gains(result.gains, task, TRANSPORT_LIMITS).raise_if_failed()
    m_before, m_after = metrics(before), metrics(after)

    def member(sol, i):
        return jax.tree_util.tree_map(lambda a: a[i], sol)

    def per_member(m):
        columns = m.to_dict()
        return [
            {k: v[i] for k, v in columns.items()} for i in range(len(TUNING_MASSES))
        ]

    entry = {
        "masses": list(TUNING_MASSES),
        "limits": TRANSPORT_LIMITS.to_dict(),
        "initial": [float(v) for v in task.initial[0]],
        "target": [float(v) for v in task.target[0]],
        "start_gains": start.to_dict(),
        "tuned_gains": result.gains.to_dict(),
        "steps": steps,
        "losses": [float(v) for v in result.losses],
        "default": per_member(m_before),
        "tuned": per_member(m_after),
        "worst_settling_default": float(np.max(m_before.settling_time)),
        "worst_settling_tuned": float(np.max(m_after.settling_time)),
    }
    solutions, comparisons = {}, {}
    for i, mass in enumerate(TUNING_MASSES):
        label = f"m{mass:g}kg"
        solutions[f"tuning_default_{label}"] = member(before, i)
        solutions[f"tuning_tuned_{label}"] = member(after, i)
        comparisons[f"tuning_compare_{label}"] = {
            "default gains": member(before, i),
            "tuned gains": member(after, i),
        }
    return entry, solutions, comparisons


def add_parser(subparsers):
    """Add the ``crane`` sub-command to an argparse ``subparsers`` object.

    Returns:
        The new sub-parser (its ``func`` default is :func:`main`).
    """
    p = subparsers.add_parser(
        "crane", help="the gantry crane under IDA-PBC (the slides' runs, tuning)"
    )
    p.add_argument("--run", default="1,2,3", help="slide runs to simulate, e.g. 1,2,3")
    p.add_argument(
        "--tune",
        action="store_true",
        help="also tune the gains over payload masses 0.5, 1, 2 kg",
    )
    p.add_argument(
        "--tune-steps", type=int, default=150, help="optimiser steps (--tune)"
    )
    p.add_argument(
        "--out",
        default=os.path.join("results", "crane"),
        help="output folder (default results/crane)",
    )
    p.set_defaults(func=main)
    return p


def main(args) -> int:
    """Run the ``crane`` sub-command; returns the exit code (0).

    Raises:
        DifffunInputError: bad ``--run`` or ``--tune-steps``.
        SimulationError: a solve failed.
    """

    runs = _run_numbers(args.run)
    steps = getattr(args, "tune_steps", 150)
    if getattr(args, "tune", False) and (not isinstance(steps, int) or steps < 1):
        raise DifffunInputError(
            "the number of tuning steps (--tune-steps) must be >= 1"
        )
    out = args.out

    # 1. compute everything
    solutions, summary_runs = {}, {}
    for n in runs:
        scenario = slide_run(n)
        gains = default_gains(scenario.params, scenario.target)
        sol = simulate(scenario, gains)
        solutions[f"run_{n}"] = sol
        summary_runs[str(n)] = {
            "metrics": metrics(sol).to_dict(),
            "params": scenario.params.to_dict(),
            "gains": gains.to_dict(),
            "initial": [float(v) for v in scenario.initial],
            "target": [float(v) for v in scenario.target],
        }
    summary = {"units": METRIC_UNITS, "runs": summary_runs}
    comparisons = {}
    if getattr(args, "tune", False):
        summary["tuning"], tuned_solutions, comparisons = _tuning(steps)
        solutions.update(tuned_solutions)

    # 2. then write, each file atomically

    os.makedirs(out, exist_ok=True)
    for name, sol in solutions.items():
        sol.to_csv(os.path.join(out, f"{name}.csv"))
        plot_run(sol, os.path.join(out, f"{name}.png"), title=name.replace("_", " "))
    for name, named in comparisons.items():
        plot_comparison(named, os.path.join(out, f"{name}.png"), title=name)
    write_json(os.path.join(out, "summary.json"), summary)
    for n in runs:
        m = summary_runs[str(n)]["metrics"]
        print(
            f"run {n}: settling {m['settling_time']:.2f} s, max swing "
            f"{m['max_swing'] * 57.29577951308232:.1f} deg, final errors x "
            f"{m['final_x_error'] * 1e3:.3f} mm, l {m['final_l_error'] * 1e3:.3f} mm; "
            f"peak |F_x| {m['peak_force']:.1f} N, |tau| {m['peak_torque']:.2f} N m; "
            f"min tension {m['min_tension']:.2f} N"
        )
    if "tuning" in summary:
        t = summary["tuning"]
        print(
            f"tuning over payload masses {t['masses']} kg: worst settling time "
            f"{t['worst_settling_default']:.2f} s (default gains) -> "
            f"{t['worst_settling_tuned']:.2f} s (tuned)"
        )
    print(f"wrote {out}")
    return 0
