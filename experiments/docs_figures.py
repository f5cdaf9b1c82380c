"""The figures of the documentation site's job pages, from the public API.

Writes docs/figures/*.png: the paper's case A (reproduce), a scenario run with its
synthetic log (simulate), one experiment of the identification bed fitted
(identify), a 2-D sweep's heatmap of one metric (sweep), the crane's slide run 2
(crane), and car 2 at the stop under tanh and stick-slip friction (simulate). Every
figure is what the page's own example draws.

Usage: python experiments/docs_figures.py [--out docs/figures]
"""

from __future__ import annotations

import argparse
import os
import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")

import difffun as df  # noqa: E402
import difffun.crane as crane  # noqa: E402
from difffun import plotting  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import identify_wire as bed  # noqa: E402  (the identification test bed)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join("docs", "figures"))
    args = ap.parse_args(argv)
    out = args.out
    os.makedirs(out, exist_ok=True)

    # reproduce: the paper's case A (law on car 1, wire 2 goes slack)
    sol = df.paper_scenario("A").run()
    plotting.plot_solution(sol, os.path.join(out, "reproduce_A.png"), title="case A")

    # identify: the bed's first experiment, fitted (one seed)
    runs = bed.truth_runs()
    logs = bed.logs_for(runs, seed=0)
    res = df.identify(logs, bed.scenarios(), fit=bed.FIT)
    plotting.plot_identification(res, 0, os.path.join(out, "identify_B_up.png"))

    # sweep: case A, cycloidal capstan stop, car 2's peak over wire length × load
    base = df.Scenario(*df.paper_case("A"), df.Cycloidal(12.0), on="capstan")
    table = df.sweep(base, df.grid(wire_length_1=np.linspace(39.0, 1283.0, 24),
                                   passengers_1=np.linspace(0.0, 150.0, 8)),
                     metrics=("car2_peak_acceleration",))
    plotting.plot_sweep_metric(table, "car2_peak_acceleration",
                               path=os.path.join(out, "sweep_car2_peak.png"))

    # crane: slide run 2 under the default IDA-PBC gains
    run = crane.slide_run(2)
    csol = crane.simulate(run, crane.default_gains(run.params, run.target))
    crane.plot_run(csol, os.path.join(out, "crane_run2.png"), title="slide run 2")
    friction_figure(os.path.join(out, "stick_slip_B.png"))
    print(f"wrote {out}")
    return 0


def friction_figure(path: str) -> None:
    """Case B, a 12 s 4-5-6-7 stop of car 1: car 2's speed and acceleration at the
    stop under tanh friction (v_eps = 0.005, 0.01 m/s) and stick-slip, with the
    stick-slip transitions marked."""
    from matplotlib.figure import Figure

    law = df.Polynomial4567(12.0)
    runs = {}
    for label, changes in (("tanh, v_eps = 0.005 m/s", {"friction_velocity_scale": 0.005}),
                           ("tanh, v_eps = 0.01 m/s", {}),
                           ("stick-slip", {"friction_model": "stick_slip"})):
        p, v0 = df.paper_case("B", **changes)
        runs[label] = df.plan(p, v0, law, duration=16.0, dt_save=0.002)
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax_v, ax_a = fig.subplots(2, 1, sharex=True)
    for label, sol in runs.items():
        t = np.asarray(sol.t)
        ax_v.plot(t, 1e3 * np.asarray(sol.car2_speed), label=label)
        ax_a.plot(t, np.asarray(sol.car2_acceleration), label=label)
    ev = runs["stick-slip"].friction_events
    for te, phase in zip(np.asarray(ev.time[: int(ev.count)]),
                         np.asarray(ev.phase[: int(ev.count)]), strict=True):
        for ax in (ax_v, ax_a):
            ax.axvline(te, color="0.6", lw=0.8, ls=":")
        ax_v.annotate("sticks" if phase[1] == 0 else "slides", (te, 0),
                      textcoords="offset points", xytext=(3, 6), fontsize=8)
    ax_v.set_xlim(8.0, 16.0)
    ax_v.set_ylim(-2, 40)
    ax_v.set_ylabel("car 2 speed (mm/s)")
    ax_a.set_ylabel("car 2 acceleration (m/s²)")
    ax_a.set_xlabel("t (s)")
    ax_v.legend(fontsize=8)
    ax_v.set_title("case B, 4-5-6-7 stop of car 1 in 12 s: car 2 at the stop")
    for ax in (ax_v, ax_a):
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
