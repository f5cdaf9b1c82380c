"""Identify the wire and resistance parameters of a funicular from two braking logs.

The test bed of issue 4 (the same as tests/test_identify.py):

* two 20 s braking manoeuvres logged at 100 Hz; the capstan imposes a 6 s cycloidal
  stop from 3 m/s (``Cycloidal(6.0)``, peak 1 m/s²):
  ``B_up`` — case B geometry (car 1 on a 39 m wire, near the upper station),
  v0 = +3 m/s, 150 passengers in car 1; ``C_down`` — case C geometry (both cars
  mid-track), v0 = −3 m/s, 60 passengers;
* the true plant differs from the paper preset: wire_modulus −12%, wire_damping −25%,
  car_damping +60%, rolling_friction +50%;
* logged with white noise: capstan speed 1e-3 rad/s, car positions 5 mm, car
  accelerations 0.02 m/s², motor torque 500 N m;
* the fit starts from the preset and frees wire_modulus, wire_damping, car_damping
  and rolling_friction; noise levels are estimated.

Why a 6 s stop rather than the paper's 12 s: the Fisher information of a 12 s
cycloidal stop gives wire_damping a 2.2% standard error (it barely excites the
wires), above the 2% accuracy target; the 6 s stop gives 0.5%.

It reports the error of every estimate, its standard error and interval, optionally
the coverage of the 95% intervals over many noise realisations (``--realisations``),
and times the CLI end to end in a fresh process (``difffun simulate --log`` writes the
logs, ``difffun identify`` fits them).

Usage: python experiments/identify_wire.py [--realisations 20] [--no-cli]
       [--out experiments/results]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

import difffun as df

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import write_artefact  # noqa: E402

from difffun import identify, synthetic_log  # noqa: E402
from difffun.plotting import plot_identification  # noqa: E402


FIT = ("wire_modulus", "wire_damping", "car_damping", "rolling_friction")
PLANT = {
    "wire_modulus": 0.88,
    "wire_damping": 0.75,
    "car_damping": 1.6,
    "rolling_friction": 1.5,
}
NOISE = {
    "capstan_speed": 1e-3,
    "car1_position": 5e-3,
    "car1_acceleration": 0.02,
    "car2_position": 5e-3,
    "car2_acceleration": 0.02,
    "motor_torque": 500.0,
}
TARGETS = {
    "wire_modulus": 0.005,
    "wire_damping": 0.02,
    "car_damping": 0.03,
    "rolling_friction": 0.03,
}
LAW = df.Cycloidal(6.0)
DURATION = 20.0
EXPERIMENTS = {"B_up": ("B", 150.0, 3.0), "C_down": ("C", 60.0, -3.0)}


def preset(name):
    case, n1, _ = EXPERIMENTS[name]
    return df.paper_case(case, passengers_1=n1)[0]


def plant(name):
    p = preset(name)
    return p.replace(**{k: float(getattr(p, k)) * f for k, f in PLANT.items()})


TRUTH = {k: float(getattr(plant("B_up"), k)) for k in FIT}


def scenarios():
    return [
        df.Scenario(preset(n), v0, LAW, on="capstan", duration=DURATION)
        for n, (_, _, v0) in EXPERIMENTS.items()
    ]


def truth_runs():
    return {
        n: df.simulate(plant(n), v0, LAW, duration=DURATION, dt_save=0.01)
        for n, (_, _, v0) in EXPERIMENTS.items()
    }


def logs_for(runs, seed):
    return [
        synthetic_log(sol, NOISE, seed=1000 * seed + i, name=n)
        for i, (n, sol) in enumerate(runs.items())
    ]


def summarise(res) -> dict:
    out = {}
    for k in FIT:
        lo, hi = res.ci95[k]
        out[k] = {
            "truth": TRUTH[k],
            "preset": float(getattr(preset("B_up"), k)),
            "estimate": res.estimates[k],
            "error_percent": 100 * (res.estimates[k] / TRUTH[k] - 1),
            "std_error_percent": 100 * res.std_errors[k] / res.estimates[k],
            "ci95": [lo, hi],
            "covers_truth": bool(lo <= TRUTH[k] <= hi),
            "target_percent": 100 * TARGETS[k],
            "within_target": bool(abs(res.estimates[k] / TRUTH[k] - 1) <= TARGETS[k]),
        }
    return out


def _toml(name, truth):
    case, n1, v0 = EXPERIMENTS[name]
    lines = [f'case = "{case}"', "[params]", f"passengers_1 = {n1}"]
    if truth:
        lines += [f"{k} = {TRUTH[k]!r}" for k in FIT]
    lines += [
        "[initial]",
        f"speed = {v0}",
        "[law]",
        'kind = "cycloidal"',
        'on = "capstan"',
        "duration = 6.0",
        "[run]",
        f"duration = {DURATION}",
    ]
    return "\n".join(lines) + "\n"


def run_cli(workdir, seed=0) -> dict:
    """``difffun simulate --log`` for both logs, then a timed ``difffun identify``."""
    noise = ",".join(f"{k}={v}" for k, v in NOISE.items())
    logs, scen = [], []
    for i, name in enumerate(EXPERIMENTS):
        truth = os.path.join(workdir, f"truth_{name}.toml")
        with open(truth, "w") as f:
            f.write(_toml(name, True))
        guess = os.path.join(workdir, f"{name}.toml")
        with open(guess, "w") as f:
            f.write(_toml(name, False))
        log = os.path.join(workdir, f"{name}.csv")
        subprocess.run(
            [
                sys.executable,
                "-m",
                "difffun",
                "simulate",
                truth,
                "--out",
                os.path.join(workdir, f"sim_{name}"),
                "--log",
                log,
                "--noise",
                noise,
                "--seed",
                str(seed * 10 + i),
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        logs.append(log)
        scen.append(guess)
    out = os.path.join(workdir, "fit")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "difffun",
            "identify",
            *logs,
            "--scenario",
            *scen,
            "--fit",
            ",".join(FIT),
            "--out",
            out,
        ],
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    import json

    doc = (
        json.loads(open(os.path.join(out, "result.json")).read())
        if proc.returncode == 0
        else {}
    )
    return {
        "returncode": proc.returncode,
        "wall_s": wall,
        "cpu_s": (after.ru_utime - before.ru_utime)
        + (after.ru_stime - before.ru_stime),
        "load_average": list(os.getloadavg()),
        "identify_wall_time_s": doc.get("wall_time_s"),
        "iterations": doc.get("iterations"),
        "errors_percent": {k: 100 * (doc["estimates"][k] / TRUTH[k] - 1) for k in FIT}
        if doc
        else None,
        "stderr": proc.stderr.strip()[-500:],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join("results", "identify_wire"),
                    help="folder of the figures")
    ap.add_argument("--artefact", default=os.path.join("experiments", "results",
                                                       "identify_wire.json"),
                    help="the committed result JSON (with provenance) the README quotes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--realisations",
        type=int,
        default=0,
        help="also fit this many noise realisations and count coverage",
    )
    ap.add_argument("--no-cli", action="store_true", help="skip the timed CLI run")
    args = ap.parse_args(argv)

    runs = truth_runs()
    res = identify(logs_for(runs, args.seed), scenarios(), fit=FIT)
    table = summarise(res)
    print(
        f"seed {args.seed}: {'converged' if res.converged else 'NOT CONVERGED'} in "
        f"{res.iterations} iterations, {res.wall_time_s:.2f} s (compile included)"
    )
    print(
        f"{'parameter':18s} {'truth':>12s} {'estimate':>12s} {'error':>8s} "
        f"{'std err':>8s} {'target':>7s}  95% interval"
    )
    for k, row in table.items():
        print(
            f"{k:18s} {row['truth']:12.6g} {row['estimate']:12.6g} "
            f"{row['error_percent']:+7.3f}% {row['std_error_percent']:7.3f}% "
            f"{row['target_percent']:6.1f}%  "
            f"[{row['ci95'][0]:.6g}, {row['ci95'][1]:.6g}]"
        )
    print("correlation:\n", np.array2string(np.asarray(res.correlation), precision=3))
    os.makedirs(args.out, exist_ok=True)
    for i, name in enumerate(res.experiments):
        plot_identification(res, i, os.path.join(args.out, f"identify_wire_{name}.png"))
    report = {
        "test_bed": {
            "law": "Cycloidal(6.0) on the capstan",
            "duration_s": DURATION,
            "rate_hz": 100,
            "experiments": EXPERIMENTS,
            "plant_factors": PLANT,
            "noise": NOISE,
            "fit": FIT,
        },
        "single_fit": {"seed": args.seed, "parameters": table, "result": res.to_json()},
    }

    if args.realisations:
        covered = dict.fromkeys(FIT, 0)
        errors = {k: [] for k in FIT}
        z = {k: [] for k in FIT}
        times = []
        for seed in range(100, 100 + args.realisations):
            r = identify(logs_for(runs, seed), scenarios(), fit=FIT, warn=False)
            times.append(r.wall_time_s)
            for k in FIT:
                lo, hi = r.ci95[k]
                covered[k] += lo <= TRUTH[k] <= hi
                errors[k].append(100 * (r.estimates[k] / TRUTH[k] - 1))
                z[k].append((r.estimates[k] - TRUTH[k]) / r.std_errors[k])
        report["coverage"] = {
            "realisations": args.realisations,
            "covered": covered,
            "max_abs_error_percent": {
                k: float(np.max(np.abs(v))) for k, v in errors.items()
            },
            "mean_z": {k: float(np.mean(v)) for k, v in z.items()},
            "std_z": {k: float(np.std(v)) for k, v in z.items()},
            "fit_time_s_median": float(np.median(times)),
        }
        print(f"coverage over {args.realisations} realisations: {covered}")
        print(
            "max |error| %:",
            {
                k: round(v, 3)
                for k, v in report["coverage"]["max_abs_error_percent"].items()
            },
        )
        print(
            "z mean / std:",
            {
                k: (
                    round(report["coverage"]["mean_z"][k], 2),
                    round(report["coverage"]["std_z"][k], 2),
                )
                for k in FIT
            },
        )

    if not args.no_cli:
        with tempfile.TemporaryDirectory() as work:
            cli = run_cli(work, seed=args.seed)
        report["cli"] = cli
        print(
            "CLI identify (fresh process, compile included): "
            f"wall {cli['wall_s']:.1f} s, CPU {cli['cpu_s']:.1f} s, "
            f"load average {cli['load_average'][0]:.1f}, "
            f"exit {cli['returncode']}"
        )
    write_artefact(args.artefact, report)
    print(f"wrote {args.artefact}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
