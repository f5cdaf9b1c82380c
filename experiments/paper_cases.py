"""The figures of the README's "The paper's cases" table and of the tension-only case
A, measured with this code.

Usage: python experiments/paper_cases.py [--out experiments/results/paper_cases.json]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import difffun as df  # noqa: E402
from _artefact import write_artefact  # noqa: E402


def paper_cases() -> dict:
    """The paper's law (0.25 m/s² on car 1, 24 s) in cases A, B and C."""
    out = {}
    for case in df.CASES:
        sol = df.plan(*df.paper_case(case), df.ConstantDeceleration(0.25))
        m = sol.metrics()
        out[case] = {k: m[k] for k in ("car2_peak_acceleration", "wire1_min_tension",
                                        "wire2_min_tension", "motor_peak_torque")}
    return out


def tension_only_case_a() -> dict:
    """Case A with tension-only wires under the paper's law: slack intervals."""
    p, v0 = df.paper_case("A", tension_only=True)
    sol = df.plan(p, v0, df.ConstantDeceleration(0.25))
    d = sol.slack.to_dict()
    return {
        "wire2_slack_intervals": len(d["wire2"]),
        "wire2_slack_time_s": float(sol.slack.total_time()[1]),
        "wire2_first_slack": d["wire2"][0],
        "wire2_min_force": float(np.min(sol.wire2_tension)),
        "car2_peak_acceleration": sol.metrics()["car2_peak_acceleration"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join("experiments", "results",
                                                  "paper_cases.json"))
    args = ap.parse_args(argv)
    doc = write_artefact(args.out, {"cases": paper_cases(),
                                    "tension_only_A": tension_only_case_a()})
    for case, m in doc["cases"].items():
        print(case, {k: round(v, 4) for k, v in m.items()})
    print("tension-only A:", doc["tension_only_A"])
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
