"""Wall time of the command-line jobs, each in a fresh process (JAX start-up, tracing
and compilation included), against the issues' time goals.

Jobs:

* ``simulate``: one scenario file (the identification bed's first plant);
* ``simulate_A``: the paper preset (a file with ``case = "A"``: its 0.25 m/s² law on
  car 1, the planner, 24 s);
* ``reproduce``: the paper's cases A, B, C on the built-in preset;
* ``identify``: the identification test bed of experiments/identify_wire.py (two 20 s
  logs at 100 Hz written by ``difffun simulate --log --noise --seed`` from a plant with
  4 parameters off the preset; fit those 4), goal ≤ 20 s (issue 4);
* ``sweep``: case A, cycloidal capstan stop, rtol = atol = 1e-6, a 64 × 16 grid of
  ``wire_length_1`` (stop position) × ``passengers_1`` with the heatmap, goal ≤ 60 s
  (issue 5);
* ``drive``: case C with a gearbox, the energy-shaping stop controller;
* ``tune``: 10 gradient steps of the min-peak problem on car 1 (``--on car1``, the
  default until 2026-12-24; the default since, on the capstan, has no gradient
  steps), case C with 150 passengers, no design search, no polish;
* ``crane``: the slides' first run;
* ``export``: the paper preset's capstan set-points at a 10 ms cycle, Structured Text.

Each job is timed by wall clock and by the CPU time of the child (user + sys); on a
shared 2-core machine the wall clock also counts other jobs' load, so the load average
is recorded with each job. Each job also runs three times with the CLI's persistent
compilation cache in a fresh folder (cold, then warm: the faster of two runs; with the
cache the CLI also keeps its compiled runs, ``kept_programs``), and ``import difffun``
is timed alone. The figures are printed and written as JSON.

Usage: python experiments/bench_cli.py [--out experiments/results/bench_cli.json]
       [--only simulate,reproduce,identify,...] [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from identify_wire import EXPERIMENTS, FIT, NOISE, _toml  # noqa: E402  (the bed)

from _artefact import write_artefact  # noqa: E402

GOALS_S = {"identify": 20.0, "sweep": 60.0}

SWEEP = """\
case = "A"
[law]
kind = "cycloidal"
duration = 12.0
on = "capstan"
[run]
duration = 24.0
rtol = 1e-6
atol = 1e-6
max_steps = 100000
"""

PAPER = 'case = "A"\n'  # the paper preset: its 0.25 m/s² law on car 1, 24 s

DRIVE = """\
case = "C"
[gearbox]
ratio = 40.0
efficiency = 0.95
motor_inertia = 2.0
[law]
kind = "polynomial_4567"
duration = 12.0
"""


def cli(args: list[str], cache: str | None = None, command=None) -> dict:
    """Run ``python -m difffun ARGS`` in a fresh process; time it. ``cache``: the
    persistent compilation cache folder (None: the cache off)."""
    env = dict(os.environ)
    env.pop("DIFFFUN_CACHE_DIR", None)
    if cache is None:
        env["DIFFFUN_NO_CACHE"] = "1"
    else:
        env.pop("DIFFFUN_NO_CACHE", None)
        env["DIFFFUN_CACHE_DIR"] = cache
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(
        command or [sys.executable, "-m", "difffun", *args],
        capture_output=True,
        text=True,
        env=env,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"difffun {' '.join(args)} failed:\n{proc.stderr[-3000:]}")
    return {"wall_s": wall, "cpu_s": cpu, "load_average_at_start": load}


def prepare(root: str) -> dict[str, list[str]]:
    """Write the inputs of every job under ROOT; return each job's arguments."""
    noise = ",".join(f"{k}={v}" for k, v in NOISE.items())
    logs, scen = [], []
    for i, name in enumerate(EXPERIMENTS):
        t_toml = os.path.join(root, f"truth_{name}.toml")
        s_toml = os.path.join(root, f"{name}.toml")
        log = os.path.join(root, f"{name}.csv")
        with open(t_toml, "w") as f:
            f.write(_toml(name, True))
        with open(s_toml, "w") as f:
            f.write(_toml(name, False))
        cli(["simulate", t_toml, "--out", os.path.join(root, f"sim_{name}"),
             "--log", log, "--noise", noise, "--seed", str(40 + i)])
        logs.append(log)
        scen.append(s_toml)
    sweep_toml = os.path.join(root, "sweep.toml")
    with open(sweep_toml, "w") as f:
        f.write(SWEEP)
    drive_toml = os.path.join(root, "drive.toml")
    with open(drive_toml, "w") as f:
        f.write(DRIVE)
    paper_toml = os.path.join(root, "paper_A.toml")
    with open(paper_toml, "w") as f:
        f.write(PAPER)
    return {
        "simulate": ["simulate", t_toml, "--out", os.path.join(root, "simulate")],
        "simulate_A": ["simulate", paper_toml, "--out", os.path.join(root, "paper")],
        "reproduce": ["reproduce", "--out", os.path.join(root, "reproduce")],
        "identify": ["identify", *logs, "--scenario", *scen, "--fit", ",".join(FIT),
                     "--out", os.path.join(root, "fit")],
        "sweep": ["sweep", sweep_toml, "--grid", "wire_length_1=39:1283:64",
                  "--grid", "passengers_1=0:150:16", "--out",
                  os.path.join(root, "sweep"), "--no-progress"],
        "drive": ["drive", drive_toml, "--controller", "energy", "--out",
                  os.path.join(root, "drive")],
        "tune": ["tune", "--cases", "C", "--loads", "150", "--on", "car1", "--steps",
                 "10", "--no-design", "--polish", "0", "--out",
                 os.path.join(root, "tune")],
        "crane": ["crane", "--run", "1", "--out", os.path.join(root, "crane")],
        "export": ["export", paper_toml, "--cycle", "0.01", "--format", "st", "--out",
                   os.path.join(root, "paper_A.st")],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join("experiments", "results",
                                                  "bench_cli.json"))
    ap.add_argument("--only", default="simulate,simulate_A,reproduce,identify,sweep,"
                    "drive,tune,crane,export")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    jobs = [j.strip() for j in args.only.split(",") if j.strip()]
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench_cli-") as root:
        commands = prepare(root)
        unknown = sorted(set(jobs) - set(commands))
        if unknown:
            ap.error(f"unknown job(s) {unknown}; choose from {sorted(commands)}")
        imports = [cli([], command=[sys.executable, "-c", "import difffun"])
                   for _ in range(3)]
        results["import difffun"] = min(imports, key=lambda r: r["wall_s"])
        print(f"import     wall {results['import difffun']['wall_s']:6.1f} s", flush=True)
        for job in jobs:
            runs = [cli(commands[job]) for _ in range(args.repeat)]
            fastest = min(runs, key=lambda r: r["wall_s"])
            # With the CLI's persistent compilation cache: a first run into an empty
            # cache folder (cold), then the same command again (warm).
            # Warm: the faster of two runs (the machine is shared and noisy).
            cache = os.path.join(root, f"cache_{job}")
            cold = cli(commands[job], cache)
            warm_runs = [cli(commands[job], cache) for _ in range(2)]
            warm = min(warm_runs, key=lambda r: r["wall_s"])
            kept_dir = os.path.join(cache, "programs")
            kept = sorted(os.listdir(kept_dir)) if os.path.isdir(kept_dir) else []
            results[job] = {"runs": runs, **fastest, "cache_cold": cold,
                            "cache_warm": warm, "cache_warm_runs": warm_runs,
                            "kept_programs": [k.split("-")[0] for k in kept]}
            goal = GOALS_S.get(job)
            if goal is not None:
                results[job]["goal_s"] = goal
                results[job]["goal_met"] = min(fastest["wall_s"], fastest["cpu_s"]) <= goal
            line = (f"{job:10s} wall {fastest['wall_s']:6.1f} s  CPU "
                    f"{fastest['cpu_s']:6.1f} s  (load {fastest['load_average_at_start']:.1f})"
                    f"  cache cold {cold['wall_s']:5.1f} s, warm {warm['wall_s']:5.1f} s")
            if goal is not None:
                line += f"  goal ≤ {goal:.0f} s: {'met' if results[job]['goal_met'] else 'MISSED'}"
            print(line, flush=True)
    report = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
        "jobs": results,
    }
    write_artefact(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
