"""Does a scalar-field state under plain ``jax.vmap`` close the gap to the batch engine?

Issue 11 asks this before the hand-written batch loop may stay. Three ways to run the
same 1024 forward stops (paper case A, cycloidal capstan law over 12 s, 24 s run,
rtol = atol = 1e-6, Tsit5, final state only), in one process, interleaved:

* ``vmap_array``: ``jax.jit(jax.vmap(df.simulate))`` (the state a (4,) array);
* ``vmap_scalar``: ``jax.jit(jax.vmap(diffrax.diffeqsolve))`` over the same drive's
  vector field with the state a tuple of four scalars (each leaf (batch,) under vmap),
  the same PIDController and breakpoints;
* ``sweep``: ``df.sweep`` (the batch engine: one loop per chunk, lanes stepping
  independently), stop distances only.

With ``--devices N`` (N CPU devices, one per core) the two vmaps get their batch
sharded over the devices (``jax.jit`` partitions the vmapped loop; the loop runs
until every lane is done) and the sweep shards its chunks, so each uses every core.
A fourth row, ``vmap_array_one_device``, is plain ``jax.jit(jax.vmap(df.simulate))``
on an unsharded batch (what a user gets without sharding: device 0 only).

Every round times each way once, in turn; a ratio is reported from the best times
(``ratios``) and round by round (``ratios_per_round``, with their median), since the
machine's noise within one run can halve a round's rate.

Usage: python experiments/bench_scalar_state.py [--n 1024] [--repeat 7] [--devices N]
       [--out experiments/results/bench_scalar_state.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

if __name__ == "__main__":  # one JAX CPU device per core, before JAX starts
    _pre = argparse.ArgumentParser(add_help=False)
    _pre.add_argument("--devices", type=int, default=1)
    _n = _pre.parse_known_args()[0].devices
    if _n > 1 and "xla_force_host_platform_device_count" not in os.environ.get(
            "XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + f" --xla_force_host_platform_device_count={_n}")

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

import difffun as df

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import write_artefact  # noqa: E402

TOL = 1e-6
OPTS = df.SolverOptions(rtol=TOL, atol=TOL)


def vmap_array(batch, v0, law):
    def run(p):
        s = df.simulate(p, v0, law, options=OPTS, dt_save=24.0, throw=False)
        return s.car2_position[-1], s.num_steps
    return jax.jit(jax.vmap(run, in_axes=(df.batch_axes(batch, "passengers_1"),)))


def vmap_scalar(batch, v0, law):
    def run(p):
        drive = df.Scenario(p, v0, law, on="capstan").drive()
        st = df.initial_statics(p, v0)

        def field(t, y, args):
            d = drive.vector_field(t, jnp.stack(y), p, st, v0)
            return tuple(d[i] for i in range(len(y)))

        y0 = tuple(drive.initial_state(p, st, v0))
        ctrl = diffrax.ClipStepSizeController(
            diffrax.PIDController(rtol=TOL, atol=TOL),
            jump_ts=jnp.atleast_1d(drive.breakpoints(v0)))
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field), diffrax.Tsit5(), 0.0, 24.0, None, y0,
            saveat=diffrax.SaveAt(t1=True), stepsize_controller=ctrl,
            max_steps=OPTS.max_steps, throw=False)
        return sol.ys[2][-1], sol.stats["num_steps"]
    return jax.jit(jax.vmap(run, in_axes=(df.batch_axes(batch, "passengers_1"),)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--devices", type=int, default=1,
                    help="CPU devices to split the host into (before JAX starts)")
    ap.add_argument("--out", default=os.path.join("experiments", "results",
                                                  "bench_scalar_state.json"))
    args = ap.parse_args(argv)
    p, v0 = df.paper_case("A")
    law = df.Cycloidal(12.0)
    loads = np.linspace(0.0, 150.0, args.n)
    batch = p.replace(passengers_1=jnp.asarray(loads))
    batches = {}
    devices = jax.devices()
    if len(devices) > 1:  # shard the batched field over every device
        batches["vmap_array_one_device"] = batch
        mesh = jax.sharding.Mesh(np.asarray(devices), ("b",))
        spec = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("b"))
        batch = batch.replace(passengers_1=jax.device_put(batch.passengers_1, spec))
    batches.update(vmap_array=batch, vmap_scalar=batch)
    base = df.Scenario(p, v0, law, on="capstan", options=OPTS)
    fns = {"vmap_array": vmap_array(batch, v0, law),
           "vmap_scalar": vmap_scalar(batch, v0, law)}
    if len(devices) > 1:
        fns["vmap_array_one_device"] = vmap_array(batches["vmap_array_one_device"],
                                                  v0, law)
    out = {}
    for name, f in fns.items():
        t0 = time.perf_counter()
        x, steps = jax.block_until_ready(f(batches[name]))
        out[name] = {"compile_s": time.perf_counter() - t0, "times_s": [],
                     "mean_steps": float(np.mean(steps)), "car2_position": np.asarray(x)}
    t0 = time.perf_counter()
    tab = df.sweep(base, {"passengers_1": loads}, metrics=("car2_stop_distance",))
    out["sweep"] = {"compile_s": time.perf_counter() - t0, "times_s": [],
                    "mean_steps": float(tab.info["mean_steps"]),
                    "car2_position": -np.asarray(tab["car2_stop_distance"])}
    for r in range(args.repeat):  # interleaved: the machine may be shared
        for name, f in fns.items():
            b = batches[name].replace(car_mass=12_000.0 + r + 1)
            t0 = time.perf_counter()
            jax.block_until_ready(f(b))
            out[name]["times_s"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        moved = df.Scenario(p.replace(car_mass=12_000.0 + r + 1), v0, law,
                            on="capstan", options=OPTS)
        df.sweep(moved, {"passengers_1": loads}, metrics=("car2_stop_distance",))
        out["sweep"]["times_s"].append(time.perf_counter() - t0)
    ref = out["vmap_array"]["car2_position"]
    rows = {}
    for name, r in out.items():
        best = min(r["times_s"])
        rows[name] = {"compile_s": r["compile_s"], "best_s": best,
                      "sims_per_s": args.n / best, "mean_steps": r["mean_steps"],
                      "max_abs_diff_car2_position_m": float(np.max(np.abs(
                          np.abs(r["car2_position"]) - np.abs(ref))))}
        print(f"{name:12s} {rows[name]['sims_per_s']:9.0f} sims/s  compile "
              f"{r['compile_s']:5.1f} s  steps {r['mean_steps']:.0f}  |dx2| "
              f"{rows[name]['max_abs_diff_car2_position_m']:.1e} m")
    sw = out["sweep"]["times_s"]
    ratios, per_round = {}, {}
    for name in fns:
        ratios[f"sweep_over_{name}"] = (rows["sweep"]["sims_per_s"]
                                        / rows[name]["sims_per_s"])
        per_round[f"sweep_over_{name}"] = [a / b for a, b in
                                           zip(out[name]["times_s"], sw, strict=True)]
    ratios["vmap_scalar_over_vmap_array"] = (rows["vmap_scalar"]["sims_per_s"]
                                             / rows["vmap_array"]["sims_per_s"])
    median = {k: float(np.median(v)) for k, v in per_round.items()}
    print("ratios of the best times:", {k: round(v, 2) for k, v in ratios.items()})
    for k, v in per_round.items():
        print(f"  {k} per round: {[round(x, 2) for x in v]} (median {median[k]:.2f})")
    write_artefact(args.out, {"n": args.n, "rtol": TOL, "devices": len(jax.devices()),
                              "load_average": os.getloadavg(), "rows": rows,
                              "ratios": ratios, "ratios_per_round": per_round,
                              "median_ratio_per_round": median})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
