"""Batch throughput of difffun against its machine limit and against peers.

Workloads (paper preset, case A, rtol = atol = 1e-6):

* forward stop: the cycloidal capstan law (12 s stop), 24 s run, final state only
  (``df.simulate(..., dt_save=24.0)``; for the sweep engine: the stop distances);
* planner: the paper's 0.25 m/s^2 law imposed on car 1, 24 s, final state only.

For batch sizes 1, 16, 256, 1024, 4096 it measures, after compilation and best of
several repeats (the machine may be shared: treat single figures loosely):

* ``core``: ``jax.jit(jax.vmap(simulate))`` (the batch helpers of the core);
* ``sweep``: :func:`difffun.sweep`, the metrics-only fast engine, sharded over
  every device (adaptive steps, and constant steps of ``--fixed-dt``);
* for 1024 points also every metric (peaks along the steps, the default);
* issue 14.1's table: 1024 points of case C (cycloidal 12 s) with the stop distances
  only, one peak, all 13 metrics along the steps and all 13 sampled every 10 ms,
  interleaved, as ratios to the stop-distance-only rate of the same run; and the
  accuracy of the peaks along the steps and of 10 ms sampling against 1 ms sampling
  (:func:`metric_accuracy`);
* for 1024 points the two multi-device dispatches of the sweep, interleaved:
  ``per_device`` (the default: the same single-device program on every device,
  bit-identical across device counts, one compile per device) and ``spmd`` (one
  ``shard_map`` program over the mesh, one compile), compile time and sims/s.

Then: compile times, peak memory (``resource.getrusage`` and XLA's
``memory_analysis`` per point), solver steps per simulation, a machine-limit estimate
(RHS evaluations x flops per RHS evaluation from XLA's ``cost_analysis`` of the jitted
vector field, over the peak flop/s of a float64 matmul / fused-FMA microbenchmark) and
the achieved fraction; the float64 elementwise functions' cost per element
(XLA's sin, cos, tanh, exp and difffun's own sincos; :func:`elementwise_costs`);
SciPy ``solve_ivp`` RK45 in a Python loop and over 2 processes, CasADi CVODES ``map``
over 2 threads; ratios. On a GPU the same table is produced.

Usage: python experiments/bench_batch.py [--out experiments/results/bench_batch.json]
       [--quick] [--devices N] [--metrics-only]

``--metrics-only`` runs issue 14.1's table and the accuracy alone (a few minutes), into
``experiments/results/bench_batch_metrics.json`` unless ``--out`` is given.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time

_DEFAULT_DEVICES = (
    len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
)


def _split_cpu(n: int) -> None:
    """One JAX CPU device per core (must run before JAX starts)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}"


if __name__ == "__main__":
    _pre = argparse.ArgumentParser(add_help=False)
    _pre.add_argument("--devices", type=int, default=_DEFAULT_DEVICES)
    _split_cpu(_pre.parse_known_args()[0].devices)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _artefact import write_artefact  # noqa: E402

import difffun as df  # noqa: E402
from difffun import (  # noqa: E402
    compare_tables,
    grid,
    model,  # noqa: E402
    sweep,
)

TOL = 1e-6
OPTS = df.SolverOptions(rtol=TOL, atol=TOL)
FINAL = ("car1_stop_distance", "car2_stop_distance")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def best(fn, repeat):
    times, out = [], None
    for r in range(repeat):
        t0 = time.perf_counter()
        out = fn(r)
        times.append(time.perf_counter() - t0)
    return min(times), out


def repeats(n: int, quick: bool) -> int:
    if quick:
        return 2
    return 7 if n <= 256 else 4


# ----------------------------------------------------------------------------------
# difffun


def core_batch(kind: str, n: int, repeat: int) -> dict:
    """jit(vmap(simulate / plan)) with dt_save = duration: the core's batch path."""
    params, v0 = df.paper_case("A")

    def run(p):
        if kind == "forward":
            s = df.simulate(
                p, v0, df.Cycloidal(12.0), options=OPTS, dt_save=24.0, throw=False
            )
        else:
            s = df.plan(
                p,
                v0,
                df.ConstantDeceleration(0.25),
                options=OPTS,
                dt_save=24.0,
                throw=False,
            )
        return s.car2_position[-1], s.num_steps

    batch = params.replace(passengers_1=jnp.linspace(0.0, 150.0, n))
    f = jax.jit(jax.vmap(run, in_axes=(df.batch_axes(batch, "passengers_1"),)))
    t0 = time.perf_counter()
    jax.block_until_ready(f(batch))
    compile_s = time.perf_counter() - t0
    t, out = best(
        lambda r: jax.block_until_ready(f(batch.replace(car_mass=12_000.0 + r + 1))),
        repeat,
    )
    return {
        "compile_s": compile_s,
        "time_s": t,
        "sims_per_s": n / t,
        "steps_per_sim": float(np.mean(np.asarray(out[1]))),
        "peak_rss_mb": peak_rss_mb(),
    }


def sweep_batch(
    kind: str, n: int, repeat: int, *, fixed_dt=None, metrics=FINAL, dispatch=None
) -> dict:
    params, v0 = df.paper_case("A")
    if kind == "forward":
        base = df.Scenario(params, v0, df.Cycloidal(12.0), on="capstan", options=OPTS)
    else:
        base = df.Scenario(
            params, v0, df.ConstantDeceleration(0.25), on="car1", options=OPTS
        )
    opts = df.SolverOptions(rtol=TOL, atol=TOL, fixed_dt=fixed_dt)
    more = {} if dispatch is None else {"dispatch": dispatch}
    first = sweep(
        base,
        {"passengers_1": np.linspace(0.0, 150.0, n)},
        metrics=metrics,
        options=opts,
        **more,
    )
    runs = []
    for r in range(repeat):
        tab = sweep(
            base,
            {"passengers_1": np.linspace(0.0, 150.0, n) + 1e-3 * (r + 1)},
            metrics=metrics,
            options=opts,
            **more,
        )
        runs.append(tab.info)
    fastest = min(runs, key=lambda i: i["run_s"])
    return {
        "compile_s": first.info["compile_s"],
        "time_s": fastest["run_s"],
        "sims_per_s": n / fastest["run_s"],
        "wall_s": min(i["wall_s"] for i in runs),
        "steps_per_sim": fastest["mean_steps"],
        "chunk_size": fastest["chunk_size"],
        "chunks": fastest["chunks"],
        "devices": len(fastest["devices"]),
        "dispatch": fastest["dispatch"],
        "executables": fastest["executables"],
        "bytes_per_point": fastest["bytes_per_point"],
        "ok": fastest["ok"],
        "peak_rss_mb": peak_rss_mb(),
    }


# ----------------------------------------------------------------------------------
# Comfort metrics along the steps (issue 14.1): their cost and their accuracy

#: The metric sets of the cost table, on issue 14's workload.
METRIC_SETS = {
    "stop_distances": FINAL,
    "one_peak": ("car2_peak_acceleration",),
    "all_13_steps": None,
    "all_13_sampled_10ms": None,
}


def metric_costs(quick: bool) -> dict:
    """Sims/s of 1024 points (case C, cycloidal 12 s, rtol = atol = 1e-6, the
    load swept) for each metric set, interleaved round by round (best of 3 runs per
    round) so that the machine's noise hits every set alike; ratios to the
    stop-distance-only rate of the same run."""
    params, v0 = df.paper_case("C")
    base = df.Scenario(params, v0, df.Cycloidal(12.0), on="capstan", options=OPTS)
    n = 256 if quick else 1024
    best, compile_s, steps = {}, {}, {}
    for r in range(2 if quick else 5):
        for name, metrics in METRIC_SETS.items():
            dt = 0.01 if name.endswith("sampled_10ms") else None
            for k in range(3):
                pts = {"passengers_1": np.linspace(0.0, 150.0, n) + 1e-3 * (3 * r + k)}
                tab = sweep(base, pts, metrics=metrics, dt_save=dt)
                if tab.info["compile_s"] > 0:
                    compile_s[name] = tab.info["compile_s"]
                    continue
                best[name] = min(best.get(name, np.inf), tab.info["run_s"])
                steps[name] = tab.info["mean_steps"]
    rows = {
        name: {
            "sims_per_s": n / best[name],
            "ratio_to_stop_distances": best["stop_distances"] / best[name],
            "compile_s": compile_s.get(name),
            "steps_per_sim": steps[name],
        }
        for name in METRIC_SETS
    }
    return {"workload": "case C, Cycloidal(12.0) on the capstan, rtol = atol = 1e-6, "
                        f"{n} points over passengers_1 = 0...150",
            "points": n, "rows": rows}


#: Relative deviations below this are not an estimator's (see metric_accuracy).
FLOOR = 1e-9


def _max_rel(a, b, names) -> dict:
    return {m: float(np.max(np.abs(a[m] - b[m]) / np.maximum(np.abs(b[m]), 1e-300)))
            for m in names}


def metric_accuracy(quick: bool) -> dict:
    """The peaks along the steps and 10 ms sampling against 1 ms sampling.

    ``estimator``: every run at rtol = atol = 1e-10, so that the runs' numerical
    solutions agree to far below the estimators' errors: the sweep's peaks along the
    steps and ``df.simulate`` sampled every 10 ms (the core engine, the same solution
    as its 1 ms reference), against ``df.simulate`` sampled every 1 ms. ``total``: at
    the workload tolerance 1e-6 (peaks along the steps, and the fast engine sampling
    every 10 ms as before, whose sample clipping changes its steps) against the 1 ms
    reference at 1e-10. Max relative deviation over a 3 x 3 grid (wire_length_1 =
    300/800/1283 m, passengers_1 = 0/75/150) of case C, for the capstan stop and the
    planner (0.25 m/s^2 on car 1). Stop distances are not peaks: listed for scale.
    """
    tight = df.SolverOptions(rtol=1e-10, atol=1e-10, max_steps=100_000)
    pts = grid(wire_length_1=[300.0, 800.0, 1283.0], passengers_1=[0.0, 75.0, 150.0])
    if quick:
        pts = {"wire_length_1": [300.0, 1283.0], "passengers_1": [0.0, 150.0]}
    params, v0 = df.paper_case("C")
    out = {}
    for kind, law, on in (("forward", df.Cycloidal(12.0), "capstan"),
                          ("planner", df.ConstantDeceleration(0.25), "car1")):
        base = df.Scenario(params, v0, law, on=on, options=tight)
        ref = sweep(base, pts, dt_save=0.001, engine="core")
        names = list(df.METRIC_NAMES)
        runs = {"steps": sweep(base, pts),
                "sampled_10ms": sweep(base, pts, dt_save=0.01, engine="core")}
        est = {k: _max_rel(v, ref, names) for k, v in runs.items()}
        amps = [m for m in names if m.endswith("_amplitude")]
        est_abs = {k: {m: float(np.max(np.abs(v[m] - ref[m]))) for m in amps}
                   for k, v in runs.items()}
        total = {
            "steps": _max_rel(sweep(base, pts, options=OPTS), ref, names),
            "sampled_10ms_fast_engine": _max_rel(
                sweep(base, pts, options=OPTS, dt_save=0.01), ref, names),
        }
        peaks = [m for m in names if not m.endswith("_stop_distance")]
        out[kind] = {
            "estimator_rtol_1e-10": est,
            "estimator_rtol_1e-10_amplitudes_abs_m": est_abs,
            "total_rtol_1e-6": total,
            # Below 1e-9 relative (for the residual amplitudes, of um to mm, 1e-10 m)
            # a deviation is the two engines' solutions (their stop distances differ
            # by up to 4e-13), not an estimator's error.
            "steps_at_least_as_close_as_10ms": all(
                est["steps"][m] <= max(est["sampled_10ms"][m], FLOOR)
                or (m in amps and est_abs["steps"][m]
                    <= max(est_abs["sampled_10ms"][m], 1e-10))
                for m in peaks),
            "worst_ratio_10ms_over_steps": min(
                est["sampled_10ms"][m] / max(est["steps"][m], FLOOR) for m in peaks
                if est["sampled_10ms"][m] > FLOOR),
        }
    return out


def rhs_cost(kind: str) -> dict:
    """XLA's cost analysis of one vector-field evaluation (statics as arguments)."""
    params, v0 = df.paper_case("A")
    v0 = jnp.asarray(v0)
    if kind == "forward":
        drive = df.CapstanKinematics(df.Cycloidal(12.0))
    else:
        drive = df.Planner(df.ConstantDeceleration(0.25), car=1)
    st = model.initial_statics(params, v0)
    y = drive.initial_state(params, st, v0)
    f = jax.jit(lambda t, y, p, st, v0: drive.vector_field(t, y, p, st, v0))
    ca = f.lower(jnp.asarray(3.0), y, params, st, v0).compile().cost_analysis()
    if isinstance(ca, list):  # older JAX
        ca = ca[0]
    return {
        "flops": float(ca.get("flops", 0.0)),
        "transcendentals": float(ca.get("transcendentals", 0.0)),
    }


def peak_flops(quick: bool) -> dict:
    """Measured float64 peak: a matmul, and a long fused FMA chain, on all devices."""
    devices = jax.devices()
    n = 1024 if quick else 2048
    a = jnp.ones((n, n)) * 1.0001
    mm = jax.jit(lambda a: a @ a)
    jax.block_until_ready(mm(a))
    t, _ = best(lambda r: jax.block_until_ready(mm(a)), 3 if quick else 5)
    matmul = 2 * n**3 / t

    # Independent FMA chains: every device runs its share (shard_map), 64 FMAs deep.
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    mesh = Mesh(np.array(devices), ("d",))
    m = 1 << 16
    depth, reps = 64, 20

    def chain(x):
        def body(i, x):
            for _ in range(depth):
                x = x * 0.999999 + 1e-7
            return x

        return jax.lax.fori_loop(0, reps, body, x)

    g = jax.jit(jax.shard_map(chain, mesh=mesh, in_specs=P("d"), out_specs=P("d")))
    x = jax.device_put(jnp.ones((m * len(devices),)), NamedSharding(mesh, P("d")))
    jax.block_until_ready(g(x))
    t, _ = best(lambda r: jax.block_until_ready(g(x)), 3 if quick else 5)
    fma = 2 * depth * reps * m * len(devices) / t
    return {"matmul_flops": matmul, "fma_chain_flops": fma, "peak": max(matmul, fma)}


def elementwise_costs(quick: bool) -> dict:
    """ns per element of float64 elementwise functions on one device, 512-element
    arrays (a chunk's lanes per device) inside a loop of 1,000 iterations: XLA's
    ``sin``, ``cos``, ``tanh``, ``exp``, a multiply-add, and difffun's own
    ``sincos`` (difffun/_trig.py, which the cycloidal and Fourier laws use)."""
    from difffun import _trig

    x0 = jnp.linspace(0.0, 6.28, 512)
    funcs = {
        "multiply_add": lambda c: c * 1.0001 + 0.5,
        "xla_sin": jnp.sin,
        "xla_cos": jnp.cos,
        "xla_sin_and_cos": lambda c: jnp.sin(c) + jnp.cos(c),
        "difffun_sincos": lambda c: sum(_trig.sincos(c)),
        "xla_tanh": jnp.tanh,
        "xla_exp": jnp.exp,
    }
    out = {}
    for name, f in funcs.items():
        g = jax.jit(lambda c, f=f: jax.lax.fori_loop(
            0, 1000, lambda i, c: f(c) * 1e-3 + c, c))
        jax.block_until_ready(g(x0))
        t, _ = best(lambda r: jax.block_until_ready(g(x0)), 5 if quick else 20)
        out[name] = t / (1000 * x0.size) * 1e9
    return {"elements": int(x0.size), "iterations": 1000, "ns_per_element": out,
            "note": "each includes the loop's own multiply-add"}


# ----------------------------------------------------------------------------------
# Peers


def _scipy_one(args):
    import _peers as pe

    p, v0, kind = args
    if kind == "forward":
        return pe.scipy_forward(p, v0, method="RK45", rtol=TOL, atol=TOL, n_out=2)[
            "nfev"
        ]
    return pe.scipy_plan(p, v0, method="RK45", rtol=TOL, atol=TOL, n_out=2)["nfev"]


def scipy_figures(quick: bool) -> dict:
    import multiprocessing as mp

    import _peers as pe

    p, v0 = pe.paper_params("A")
    res = {}
    for kind in ("forward", "planner"):
        loop_n = 3 if quick else 8
        t, nfev = best(lambda r: [_scipy_one((p, v0, kind)) for _ in range(loop_n)], 2)
        per = t / loop_n
        res[f"{kind}_RK45_loop"] = {
            "time_per_sim_s": per,
            "sims_per_s": 1 / per,
            "rhs_evaluations": int(nfev[0]),
        }
        n = 8 if quick else 32
        pts = []
        for k in range(n):
            q = dict(p)
            q["passengers_1"] = 150.0 * k / max(n - 1, 1)
            pts.append((q, v0, kind))
        with mp.get_context("spawn").Pool(2) as pool:
            pool.map(_scipy_one, pts[:2])  # warm up the workers
            t, _ = best(lambda r: pool.map(_scipy_one, pts), 2)
        res[f"{kind}_RK45_2_processes"] = {"sims": n, "time_s": t, "sims_per_s": n / t}
    return res


def casadi_figures(batches, quick: bool) -> dict:
    try:
        import _peers as pe
        import casadi  # noqa: F401
    except ImportError:
        return {"skipped": "casadi is not installed (pip install -e '.[bench]')"}
    p, v0 = pe.paper_params("A")
    res = {}
    for n in batches:
        if n < 16 or (quick and n > 256):
            continue
        mapped = pe.casadi_forward_map(n, 2, rtol=TOL, atol=TOL)
        values = np.linspace(0.0, 150.0, n)
        pe.casadi_forward_batch(
            p, v0, "passengers_1", values, 2, rtol=TOL, atol=TOL, mapped=mapped
        )
        t, _ = best(
            lambda r: pe.casadi_forward_batch(
                p, v0, "passengers_1", values, 2, rtol=TOL, atol=TOL, mapped=mapped
            ),
            2,
        )
        res[f"forward_map_{n}_threads_2"] = {"time_s": t, "sims_per_s": n / t}
    return res


def _metrics_tables(quick: bool):
    """Issue 14.1's table (:func:`metric_costs`) and the accuracy
    (:func:`metric_accuracy`), printed."""
    costs = metric_costs(quick)
    print(f"  metrics cost ({costs['workload']}):")
    for k, v in costs["rows"].items():
        print(f"    {k:22s} {v['sims_per_s']:9.0f} sims/s = "
              f"{v['ratio_to_stop_distances']:.2f} x stop distances only "
              f"({v['steps_per_sim']:.0f} steps)")
    acc_steps = metric_accuracy(quick)
    for kind, v in acc_steps.items():
        print(f"  peaks along the steps vs 1 ms sampling, {kind}:")
        for m in df.METRIC_NAMES:
            e = v["estimator_rtol_1e-10"]
            t = v["total_rtol_1e-6"]
            print(f"    {m:26s} steps {e['steps'][m]:8.1e}  10 ms "
                  f"{e['sampled_10ms'][m]:8.1e}   | at 1e-6: steps "
                  f"{t['steps'][m]:8.1e}  10 ms "
                  f"{t['sampled_10ms_fast_engine'][m]:8.1e}")
        print(f"    steps at least as close as 10 ms: "
              f"{v['steps_at_least_as_close_as_10ms']}; 10 ms error / steps error >= "
              f"{v['worst_ratio_10ms_over_steps']:.1f}")
    return costs, acc_steps


def _metrics_targets(costs, acc_steps) -> dict:
    """Issue 14.1's two targets."""
    return {
        "all_13_metrics_ge_50pct_of_stop_distances": costs["rows"]["all_13_steps"][
            "ratio_to_stop_distances"] >= 0.5,
        "peaks_along_steps_at_least_as_close_as_10ms": all(
            v["steps_at_least_as_close_as_10ms"] for v in acc_steps.values()),
    }


# ----------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="default experiments/results/"
                    "bench_batch.json (bench_batch_metrics.json with --metrics-only)")
    ap.add_argument(
        "--quick", action="store_true", help="batches 1/16/256, few repeats"
    )
    ap.add_argument(
        "--devices",
        type=int,
        default=_DEFAULT_DEVICES,
        help="CPU devices to split the host into (before JAX starts)",
    )
    ap.add_argument(
        "--metrics-only", action="store_true",
        help="only issue 14.1's metrics table and accuracy (to --out, default "
             "experiments/results/bench_batch_metrics.json)")
    ap.add_argument(
        "--fixed-dt",
        type=float,
        default=0.1,
        help="constant step of the fixed-step rows, s",
    )
    args = ap.parse_args(argv)
    if args.out is None:
        name = "bench_batch_metrics.json" if args.metrics_only else "bench_batch.json"
        args.out = os.path.join("experiments", "results", name)
    batches = [1, 16, 256] if args.quick else [1, 16, 256, 1024, 4096]
    devices = jax.devices()
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    print(
        f"devices: {len(devices)} x {devices[0].device_kind} ({devices[0].platform}); "
        f"load average {load}; rtol = atol = {TOL:g}"
    )
    machine = {
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_at_start": load,
        "jax": jax.__version__,
        "devices": [str(d) for d in devices],
        "device_kind": devices[0].device_kind,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    if args.metrics_only:
        costs, acc_steps = _metrics_tables(args.quick)
        report = {"machine": machine, "tolerance": TOL, "metrics_cost": costs,
                  "metrics_accuracy": acc_steps,
                  "targets_met": _metrics_targets(costs, acc_steps),
                  "peak_rss_mb": peak_rss_mb()}
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        write_artefact(args.out, report)
        print(f"wrote {args.out}")
        return 0

    table: dict = {"forward": {}, "planner": {}}
    for kind in ("forward", "planner"):
        for n in batches:
            rep = repeats(n, args.quick)
            row = {"core": core_batch(kind, n, rep), "sweep": sweep_batch(kind, n, rep)}
            if kind == "forward":
                row["sweep_fixed"] = sweep_batch(kind, n, rep, fixed_dt=args.fixed_dt)
            table[kind][str(n)] = row
            print(
                f"  {kind:8s} batch {n:5d}: "
                + "  ".join(
                    f"{k} {v['sims_per_s']:9.0f}/s (compile {v['compile_s']:4.1f} s, "
                    f"{v['steps_per_sim']:.0f} steps)"
                    for k, v in row.items()
                )
            )
    n_all = 256 if args.quick else 1024
    metrics_rows = {
        "adaptive": sweep_batch("forward", n_all, 2 if args.quick else 3, metrics=None),
        "fixed": sweep_batch(
            "forward",
            n_all,
            2 if args.quick else 3,
            metrics=None,
            fixed_dt=args.fixed_dt,
        ),
    }
    for k, v in metrics_rows.items():
        print(
            f"  all 13 metrics (along the steps), {k:8s} batch {n_all}: "
            f"{v['sims_per_s']:8.0f}/s, compile {v['compile_s']:.1f} s"
        )

    costs, acc_steps = _metrics_tables(args.quick)

    # The two dispatches on the same workload, interleaved round by round (the machine
    # may be shared), each compiled afresh once.
    dispatch_rows: dict = {}
    if len(devices) > 1:
        n_d = 256 if args.quick else 1024
        for name in df.SWEEP_DISPATCHES:
            df.clear_caches()
            dispatch_rows[name] = [sweep_batch("forward", n_d, 1, dispatch=name)]
        for _ in range(1 if args.quick else 3):
            for name in df.SWEEP_DISPATCHES:
                dispatch_rows[name].append(
                    sweep_batch("forward", n_d, 1, dispatch=name)
                )
        for name, rows in dispatch_rows.items():
            best = max(rows, key=lambda r: r["sims_per_s"])
            dispatch_rows[name] = {
                **best,
                "compile_s": rows[0]["compile_s"],
                "sims_per_s_all_rounds": [r["sims_per_s"] for r in rows],
            }
            print(
                f"  dispatch {name:10s} batch {n_d}: {best['sims_per_s']:8.0f}/s, "
                f"compile {rows[0]['compile_s']:.1f} s ({best['executables']} "
                f"executable(s) on {best['devices']} devices)"
            )

    # Accuracy on a 16 x 4 grid that includes the stiffest points (39 m wires), against
    # an adaptive reference at rtol = atol = 1e-9: adaptive 1e-6 and fixed steps.
    params, v0 = df.paper_case("A")
    ref_opts = df.SolverOptions(rtol=1e-9, atol=1e-9)
    base = df.Scenario(params, v0, df.Cycloidal(12.0), on="capstan", options=ref_opts)
    pts = grid(
        wire_length_1=np.linspace(39.0, 1283.0, 16),
        passengers_1=np.linspace(0.0, 150.0, 4),
    )
    reference = sweep(base, pts)
    accuracy = {
        "reference": "adaptive Tsit5, rtol = atol = 1e-9",
        "adaptive_1e-6": compare_tables(sweep(base, pts, options=OPTS), reference),
    }
    for dt in sorted({0.05, args.fixed_dt, 0.2}):
        opts = df.SolverOptions(rtol=TOL, atol=TOL, fixed_dt=dt)
        accuracy[f"fixed_{dt:g}"] = compare_tables(
            sweep(base, pts, options=opts), reference
        )
    for k, v in accuracy.items():
        if isinstance(v, dict):
            per = {
                m: (f"{x['max_rel']:.1e}" if x else "-")
                for m, x in v["metrics"].items()
            }
            print(
                f"  accuracy {k:14s}: ok mismatch {v['ok_mismatch']}, max rel "
                f"{v['max_rel']:.2e}; " + ", ".join(f"{m} {x}" for m, x in per.items())
            )

    # Machine limit.
    peak = peak_flops(args.quick)
    elementwise = elementwise_costs(args.quick)
    print("  float64 elementwise, ns per element (512 lanes): " + ", ".join(
        f"{k} {v:.2f}" for k, v in elementwise["ns_per_element"].items()))
    limits = {}
    for kind in ("forward", "planner"):
        cost = rhs_cost(kind)
        big = table[kind][str(batches[-1])]
        rows = {"sweep": big["sweep"]}
        if "sweep_fixed" in big:
            rows["sweep_fixed"] = big["sweep_fixed"]
        for name, r in rows.items():
            # Tsit5: 6 new stages per step (FSAL), plus the initial step's 2.
            evals = 6 * r["steps_per_sim"] + 2
            flops_per_sim = evals * cost["flops"]
            limit = peak["peak"] / flops_per_sim
            limits[f"{kind}_{name}"] = {
                "rhs_flops": cost["flops"],
                "rhs_transcendentals": cost["transcendentals"],
                "rhs_evaluations_per_sim": evals,
                "flops_per_sim": flops_per_sim,
                "limit_sims_per_s": limit,
                "achieved_sims_per_s": r["sims_per_s"],
                "fraction": r["sims_per_s"] / limit,
            }
    print(
        f"  peak float64: matmul {peak['matmul_flops'] / 1e9:.1f} GFLOP/s, FMA chains "
        f"{peak['fma_chain_flops'] / 1e9:.1f} GFLOP/s"
    )
    for k, v in limits.items():
        print(
            f"  limit {k:20s}: {v['rhs_flops']:.0f} flops + "
            f"{v['rhs_transcendentals']:.0f} transcendentals per RHS x "
            f"{v['rhs_evaluations_per_sim']:.0f} RHS = {v['flops_per_sim']:.3g} "
            f"flops/sim -> {v['limit_sims_per_s']:.3g} sims/s; achieved "
            f"{v['fraction']:.1%}"
        )

    s = scipy_figures(args.quick)
    c = casadi_figures(batches, args.quick)
    rk45 = s["forward_RK45_loop"]["sims_per_s"]
    ratios = {}
    for n in batches:
        row = table["forward"][str(n)]
        for name in ("core", "sweep", "sweep_fixed"):
            ratios[f"forward_{n}_{name}_vs_scipy_RK45_loop"] = (
                row[name]["sims_per_s"] / rk45
            )
            ratios[f"forward_{n}_{name}_vs_scipy_RK45_2_processes"] = (
                row[name]["sims_per_s"] / s["forward_RK45_2_processes"]["sims_per_s"]
            )
            key = f"forward_map_{n}_threads_2"
            if key in c:
                ratios[f"forward_{n}_{name}_vs_casadi_map"] = (
                    row[name]["sims_per_s"] / c[key]["sims_per_s"]
                )
        prow = table["planner"][str(n)]
        for name in ("core", "sweep"):
            ratios[f"planner_{n}_{name}_vs_scipy_RK45_loop"] = (
                prow[name]["sims_per_s"] / s["planner_RK45_loop"]["sims_per_s"]
            )
    big = [n for n in batches if n >= 1024]
    targets = {}
    if big:
        targets = {
            "sweep_6000_per_s_for_batches_ge_1024": all(
                table["forward"][str(n)]["sweep"]["sims_per_s"] >= 6000 for n in big
            ),
            "sweep_fixed_25000_per_s_for_batches_ge_1024 (goal)": all(
                table["forward"][str(n)]["sweep_fixed"]["sims_per_s"] >= 25000
                for n in big
            ),
            "sweep_300x_scipy_RK45_loop_at_1024": ratios[
                "forward_1024_sweep_vs_scipy_RK45_loop"
            ]
            >= 300,
            **_metrics_targets(costs, acc_steps),
            "compile_le_5_s": max(
                table["forward"][str(n)]["sweep"]["compile_s"] for n in batches
            )
            <= 5,
        }
    print("peers:")
    for k, v in s.items():
        print(f"  scipy {k:24s} {v['sims_per_s']:9.1f} sims/s")
    for k, v in c.items():
        print(f"  casadi {k:24s} {v['sims_per_s'] if isinstance(v, dict) else v}")
    print("ratios (difffun sims/s over peer sims/s):")
    for k, v in ratios.items():
        print(f"  {k:52s} {v:10.1f}")
    print("targets:", json.dumps(targets))
    report = {
        "machine": machine,
        "tolerance": TOL,
        "fixed_dt": args.fixed_dt,
        "batches": table,
        "all_metrics_1024": metrics_rows,
        "metrics_cost": costs,
        "metrics_accuracy": acc_steps,
        "dispatch_1024": dispatch_rows,
        "accuracy": accuracy,
        "peak_flops": peak,
        "elementwise_ns": elementwise,
        "machine_limit": limits,
        "scipy": s,
        "casadi": c,
        "ratios": ratios,
        "targets_met": targets,
        "peak_rss_mb": peak_rss_mb(),
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_artefact(args.out, report)
    print(f"peak RSS {peak_rss_mb():.0f} MB; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
