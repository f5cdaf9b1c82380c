"""Where the time of the comfort metrics along the steps goes (issue 14.1): XLA:CPU's
own per-kernel profile of ``df.sweep``'s loop, for the workload of ``bench_batch.py``'s
issue-14.1 table (1024 points of case C, cycloidal 12 s on the capstan, rtol = atol =
1e-6, one JAX device per core).

Each variant runs in its own process, interleaved there with the stop-distance-only
sweep (the reference of the 0.5x goal), and is profiled with ``jax.profiler``: the sum
of the kernels (XLA "thunks") per run and per device, and the costliest kernels.

* ``stop``: the two stop distances only (the reference);
* ``all13``: all 13 metrics, peaks along the steps (the default);
* ``all13_no_refinement``: the same with the refinement replaced by the running
  maxima alone, so that XLA drops the kept steps (since 2026-12-25 only the jerks
  are refined; before, every operand was, and this variant was the cost of the
  signals at every step end by themselves);
* ``all13_end_estimates``: the estimates' candidates replaced by the step ends (the
  cost of the cubic Hermite candidates);
* ``all13_no_rates``: the signals' rates at the step ends replaced by zeros (the cost
  of the JVP of the drive's motion at every step end).

Each is a floor of one piece's cost, not a result: its metrics are less accurate
(or wrong) and not used. They patch ``difffun._batch.peaks`` in their own process
only.

Usage: python experiments/profile_batch_peaks.py
       [--out experiments/results/profile_batch_peaks.json]
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

VARIANTS = ("all13", "all13_no_refinement", "all13_end_estimates", "all13_no_rates")
N_POINTS = 1024


def _child(variant: str) -> dict:
    devices = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    flags = os.environ.get("XLA_FLAGS", "")
    os.environ["XLA_FLAGS"] = (
        f"{flags} --xla_force_host_platform_device_count={devices}")
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    from jax.profiler import ProfileData

    import difffun as df
    from difffun._batch import peaks

    if variant == "all13_no_refinement":
        peaks.StepPeaks.refine = lambda self, lane, S: dict(
            zip(self.spec, S["peaks"], strict=True))
    elif variant == "all13_end_estimates":
        def ends_only(s0, d0, s1, d1, h, lo):
            lo = jnp.broadcast_to(lo, s0.shape)
            one = jnp.ones_like(s0)
            return (peaks._pick([lo, one], [s0, s1]), peaks._pick([lo, one], [d0, d1]))
        peaks.step_estimates = ends_only
    elif variant == "all13_no_rates":
        exact = peaks.StepPeaks.signals

        def no_rates(self, lane, t, y, f, motion=None):
            values, rates = exact(self, lane, t, y, f, motion)
            if motion is None:  # the start and a breakpoint's right limit
                return values, rates
            return values, tuple(jnp.zeros_like(r) for r in rates)
        peaks.StepPeaks.signals = no_rates

    params, v0 = df.paper_case("C")
    base = df.Scenario(params, v0, df.Cycloidal(12.0), on="capstan",
                       options=df.SolverOptions(rtol=1e-6, atol=1e-6))
    sets = {"stop": ("car1_stop_distance", "car2_stop_distance"), variant: None}

    def points(k):
        return {"passengers_1": np.linspace(0.0, 150.0, N_POINTS) + 1e-3 * k}

    best, steps = {}, None
    for name, metrics in sets.items():  # compile
        df.sweep(base, points(0), metrics=metrics)
    k = 1
    for _ in range(4):  # interleaved rounds, best of 3 each
        for name, metrics in sets.items():
            for _ in range(3):
                tab = df.sweep(base, points(k), metrics=metrics)
                k += 1
                best[name] = min(best.get(name, np.inf), tab.info["run_s"])
                steps = tab.info.get("mean_steps", steps)
    out = {"devices": devices, "mean_steps": steps,
           "sims_per_s": {n: N_POINTS / v for n, v in best.items()},
           "ratio_to_stop": best["stop"] / best[variant], "kernels": {}}
    for name, metrics in sets.items():
        with tempfile.TemporaryDirectory() as d:
            with jax.profiler.trace(d):
                for _ in range(3):
                    df.sweep(base, points(k), metrics=metrics)
                    k += 1
            pd = ProfileData.from_file(glob.glob(d + "/**/*.xplane.pb",
                                                 recursive=True)[0])
        tot, cnt = collections.Counter(), collections.Counter()
        for plane in pd.planes:
            for line in plane.lines:
                if not line.name.startswith("tf_XLAEigen"):
                    continue
                for ev in line.events:
                    if not ev.name.startswith("ThunkExecutor"):
                        tot[ev.name] += ev.duration_ns
                        cnt[ev.name] += 1
        runs = 3 * devices
        # Kernels of the step loop run once per iteration (about mean_steps times per
        # run); the rest run less often: the set-up, for all13 the refinement, and the
        # kernels of a rarely taken branch inside the loop (a breakpoint's refresh).
        in_loop = {k for k in tot if cnt[k] / runs >= 0.5 * steps}
        out["kernels"][name] = {
            "sum_ms_per_run_and_device": sum(tot.values()) / runs / 1e6,
            "in_loop_ms_per_run_and_device":
                sum(tot[k] for k in in_loop) / runs / 1e6,
            "outside_loop_ms_per_run_and_device":
                sum(v for k, v in tot.items() if k not in in_loop) / runs / 1e6,
            "kernels_per_run_and_device": sum(cnt.values()) / runs,
            "top": [{"kernel": kname, "ms": v / runs / 1e6, "calls": cnt[kname] // runs}
                    for kname, v in tot.most_common(8)],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join("experiments", "results",
                                                  "profile_batch_peaks.json"))
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print("RESULT " + json.dumps(_child(args.child)), flush=True)
        return
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _artefact import write_artefact

    results, t0 = {}, time.perf_counter()
    for v in VARIANTS:
        run = subprocess.run([sys.executable, __file__, "--child", v],
                             capture_output=True, text=True, check=True)
        line = [x for x in run.stdout.splitlines() if x.startswith("RESULT ")][-1]
        results[v] = json.loads(line[len("RESULT "):])
        r = results[v]
        rate, ks = r["sims_per_s"], r["kernels"]
        mine, ref = ks[v], ks["stop"]
        print(f"{v}: {rate[v]:,.0f} sims/s vs stop {rate['stop']:,.0f}"
              f" = {r['ratio_to_stop']:.3f}x; kernels"
              f" {mine['sum_ms_per_run_and_device']:.1f} ms vs"
              f" {ref['sum_ms_per_run_and_device']:.1f} ms per run and device"
              f" (in the step loop {mine['in_loop_ms_per_run_and_device']:.1f} vs"
              f" {ref['in_loop_ms_per_run_and_device']:.1f}, outside it"
              f" {mine['outside_loop_ms_per_run_and_device']:.1f} vs"
              f" {ref['outside_loop_ms_per_run_and_device']:.1f});"
              f" costliest {mine['top'][0]['kernel']} {mine['top'][0]['ms']:.1f} ms",
              flush=True)
    write_artefact(args.out, {
        "workload": {"case": "C", "law": "Cycloidal(12.0)", "on": "capstan",
                     "rtol": 1e-6, "atol": 1e-6, "points": N_POINTS},
        "variants": results, "wall_s": time.perf_counter() - t0})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
