"""The figures of the documentation site's job pages, from the public API.

Writes docs/figures/*.png: the paper's case A (reproduce), a scenario run with its
synthetic log (simulate), one experiment of the identification bed fitted
(identify), a 2-D sweep's heatmap of one metric (sweep), and the crane's slide run 2
(crane). Every figure is what the page's own example draws.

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
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
