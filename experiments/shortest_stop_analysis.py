"""Where the shortest comfortable stop's limits bind, from the tuning study's result.

Reads the law of ``shortest_stop`` in ``experiments/results/tune_deceleration.json``
(written by ``tune_deceleration.py --parts 3``) and measures, in the nine scenarios
(cases A, B, C x 0/75/150 passengers, law on car 1, 24 s, 10 ms grid):

* each car's stop distance and the law's duration;
* the scenario and time of the worst peak car jerk, and, per case, the worst car
  jerk after t = 5 s (the stop's end, where the friction releases);
* the same law with the friction regularisation speed v_eps halved and doubled
  (``friction_velocity_scale``), worst peak jerk and where it occurs.

Usage: python experiments/shortest_stop_analysis.py
       [--study experiments/results/tune_deceleration.json]
       [--out experiments/results/shortest_stop_analysis.json]
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

import difffun as df

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import study_parser, write_artefact  # noqa: E402

LOADS = (0.0, 75.0, 150.0)


def runs(law, **params):
    out = []
    for case in df.CASES:
        for n in LOADS:
            p, v0 = df.paper_case(case, passengers_1=n)
            sol = df.plan(p.replace(**params), v0, law, dt_save=0.01,
                          options=df.SolverOptions(rtol=1e-7, atol=1e-7))
            out.append((case, n, sol))
    return out


def jerk_peaks(results, after: float = 0.0):
    rows = []
    for case, n, sol in results:
        t = np.asarray(sol.t)
        for car in (1, 2):
            j = np.abs(np.asarray(getattr(sol, f"car{car}_jerk")))
            j = np.where(t >= after, j, 0.0)
            i = int(np.argmax(j))
            rows.append({"case": case, "passengers_1": n, "car": car,
                         "peak_jerk": float(j[i]), "t": float(t[i])})
    return rows


def main(argv=None) -> int:
    args = study_parser(__doc__, "shortest_stop_analysis.json").parse_args(argv)
    with open(args.study) as f:
        table = json.load(f)["shortest_stop"]["law"]
    law, _ = df.law_from_table(table)
    base = runs(law)
    stops = [{"case": c, "passengers_1": n,
              "car1_stop_distance": float(s.metrics()["car1_stop_distance"]),
              "car2_stop_distance": float(s.metrics()["car2_stop_distance"])}
             for c, n, s in base]
    peaks = jerk_peaks(base)
    worst = max(peaks, key=lambda r: r["peak_jerk"])
    late = {}
    for case in df.CASES:
        rows = [r for r in jerk_peaks([b for b in base if b[0] == case], after=5.0)]
        late[case] = max(rows, key=lambda r: r["peak_jerk"])
    v_eps = float(df.paper_case("A")[0].friction_velocity_scale)
    sensitivity = {}
    for factor in (0.5, 2.0):
        rows = jerk_peaks(runs(law, friction_velocity_scale=factor * v_eps))
        sensitivity[f"{factor:g}"] = {"friction_speed": factor * v_eps,
                                      **max(rows, key=lambda r: r["peak_jerk"])}
    doc = {"law_duration_s": float(law.end_time(3.0)),
           "car1_stop_distance_max": max(r["car1_stop_distance"] for r in stops),
           "stops": stops, "worst_jerk": worst, "worst_jerk_after_5s": late,
           "friction_speed": v_eps, "friction_speed_sensitivity": sensitivity}
    print(json.dumps({k: v for k, v in doc.items() if k != "stops"}, indent=1))
    write_artefact(args.out, doc)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
