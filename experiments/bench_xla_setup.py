"""What the XLA option of ``import difffun`` (difffun/_xla_setup.py) does to each kind
of program: with it and without it (``DIFFFUN_XLA_SETUP=0``), in alternated child
processes (XLA reads its options once per process), best time per workload and mode.

For every workload a child also records whether XLA compiled its loops as one function
(:func:`loops_left`: the ``while`` loops its compiled text still runs kernel by kernel;
the option's mechanism is to make that 0) and its result, so that the two modes'
values can be compared.

Workloads (paper preset, case A, cycloidal 12 s stop on the capstan, one CPU device):

* single runs at rtol = atol = 1e-8: ``simulate`` to the final state and with its 2,401
  samples, ``plan`` (0.25 m/s² on car 1), ``jax.jacfwd`` (``diffrax.ForwardMode``) and
  ``jax.grad`` of car 2's final position w.r.t. all 18 parameter fields;
* batches at rtol = atol = 1e-6 over ``passengers_1``: ``vmap(simulate)`` of 16, 64 and
  1024 points; ``df.sweep`` of 16 and 1024 points (stop distances), and of 1024 points
  with all 13 metrics (issue 14.1's program).
* the SLP's batched Jacobians over the nine paper scenarios (cases A, B, C × 0, 75,
  150 passengers; :func:`slp_jacobians`), which the CLI's ``difffun tune`` problems
  spend most of their time in: min-peak on the capstan (150 weights), on car 1 (30)
  and the shortest stop on the capstan (150), each at its first iteration.

Usage: python experiments/bench_xla_setup.py [--rounds 2]
       [--out experiments/results/bench_xla_setup.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from _hlo import computations  # noqa: E402


def loops_left(hlo: str) -> int:
    """The ``while`` loops of a compiled program's text that XLA:CPU still runs kernel
    by kernel: those not inside a computation called as one function (a call with the
    ``xla_cpu_small_call`` attribute, or what such a computation calls)."""
    comps = computations(hlo)
    called = re.compile(r"(?:to_apply|body|condition|calls)=%([\w.\-]+)")
    inside = {c for lines in comps.values() for x in lines
              if "xla_cpu_small_call" in x for c in called.findall(x)}
    todo = list(inside)
    while todo:
        for c in called.findall(" ".join(comps.get(todo.pop(), []))):
            if c not in inside:
                inside.add(c)
                todo.append(c)
    return sum(" while(" in x for c, lines in comps.items() if c not in inside
               for x in lines)


def slp_jacobians() -> dict:
    """The SLP's batched Jacobians (jitted ``jax.jacfwd`` over the nine paper
    scenarios) at their first iteration, taken from difffun's own SLP routines with the
    CLI's defaults: min-peak's first stage on the capstan (150 weights), min-peak on
    car 1 (30 weights: bench_slp.py's steps) and the shortest stop on the capstan
    (150 weights, T = 12 s). Name -> (jitted Jacobian, weights)."""
    import jax.numpy as jnp

    import difffun as df
    from difffun._tune import polish  # internal on purpose: the SLP's programs
    from difffun._tune.stop import starting_law

    class Caught(Exception):
        pass

    scen = [df.Scenario(*df.paper_case(c, passengers_1=n))
            for c in "ABC" for n in (0.0, 75.0, 150.0)]
    got, orig = {}, polish._trust_region

    def catch(name, run):
        def region(w, y, cur, *, jac, **kw):
            got[name] = (jac, jnp.asarray(w))
            raise Caught
        polish._trust_region = region
        try:
            run()
        except Caught:
            pass
        finally:
            polish._trust_region = orig

    catch("slp_min_peak_capstan_150", lambda: polish.lowest_peak(
        scen, coefficients=(150,), iterations=(1,)))
    catch("slp_min_peak_car1_30", lambda: polish.polish_min_peak(
        starting_law("free_form_stop", 3.0, 18.0, 30), scen, iterations=1))
    catch("slp_shortest_stop_capstan_150", lambda: polish.shortest_stop(
        scen, on="capstan", coefficients=150, durations=(12.0,), iterations=1,
        guard=0.01))  # the guard its artefact ran with (the default until 2026-12-25)
    return got


def child() -> dict:
    import diffrax
    import jax
    import jax.numpy as jnp
    import numpy as np

    import difffun as df
    from difffun._batch import dispatch  # internal on purpose: the sweep's programs

    params, v0 = df.paper_case("A")
    law = df.Cycloidal(12.0)
    o8 = df.SolverOptions(rtol=1e-8, atol=1e-8)
    o6 = df.SolverOptions(rtol=1e-6, atol=1e-6)
    fwd8 = df.SolverOptions(rtol=1e-8, atol=1e-8, adjoint=diffrax.ForwardMode())

    def final(p, options=o8):
        return df.simulate(p, v0, law, options=options, dt_save=24.0).car2_position[-1]

    single = {
        "forward_final_state": final,
        "forward_2401_samples": lambda p: df.simulate(
            p, v0, law, options=o8).car2_position,
        "planner": lambda p: df.plan(
            p, v0, df.ConstantDeceleration(0.25), options=o8).car2_position,
        "gradient_jacfwd_18": jax.jacfwd(lambda p: final(p, fwd8)),
        "gradient_grad_18": jax.grad(final),
    }
    out = {}

    def timed(f, arg, n):
        best = np.inf
        for i in range(n):
            t0 = time.perf_counter()
            jax.block_until_ready(f(arg(i)))
            best = min(best, time.perf_counter() - t0)
        return best

    def value(x):
        leaves = jax.tree_util.tree_leaves(x)
        return float(np.sum([np.sum(np.asarray(v, dtype=float)) for v in leaves]))

    for name, fn in single.items():
        f = jax.jit(fn)
        text = f.lower(params).compile().as_text()
        r = f(params)
        t = timed(f, lambda i: params.replace(car_mass=12_000.0 + i), 30)
        out[name] = {"time_s": t, "loops_left": loops_left(text),
                     "value": value(r), "points": 1}
    for n in (16, 64, 1024):
        batch = params.replace(passengers_1=jnp.linspace(0.0, 150.0, n))
        f = jax.jit(jax.vmap(lambda p: final(p, o6),
                             in_axes=(df.batch_axes(batch, "passengers_1"),)))
        text = f.lower(batch).compile().as_text()
        r = f(batch)
        t = timed(f, lambda i: batch.replace(car_mass=12_000.0 + i),
                  10 if n < 1024 else 4)
        out[f"vmap_simulate_{n}"] = {"time_s": t, "loops_left": loops_left(text),
                                     "value": value(r), "points": n}
    base = df.Scenario(params, v0, law, on="capstan", options=o6)
    stops = ("car1_stop_distance", "car2_stop_distance")
    for name, n, metrics in (("sweep_stops_16", 16, stops),
                             ("sweep_stops_1024", 1024, stops),
                             ("sweep_all_13_1024", 1024, None)):
        dispatch._COMPILED.clear()
        best, tab = np.inf, None
        for k in range(5 if n < 1024 else 4):
            pts = {"passengers_1": np.linspace(0.0, 150.0, n) + 1e-3 * k}
            tab = df.sweep(base, pts, metrics=metrics)
            if k:
                best = min(best, tab.info["run_s"])
        texts = [compiled.as_text() for compiled, _ in dispatch._COMPILED.values()]
        names = stops if metrics else tab.metrics
        out[name] = {"time_s": best,
                     "loops_left": sum(loops_left(t) for t in texts),
                     "value": float(sum(np.nansum(np.asarray(tab[m])) for m in names)),
                     "points": n}
    for name, (jac, w) in slp_jacobians().items():
        compiled = jac.lower(w).compile()
        r = compiled(w)
        out[name] = {"time_s": timed(compiled, lambda i: w + 1e-6 * i, 3),
                     "loops_left": loops_left(compiled.as_text()),
                     "value": value(r), "points": 9}
    grads = [np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(
        jax.jit(single[k])(params))])
        for k in ("gradient_jacfwd_18", "gradient_grad_18")]
    # Components whose effect on the position, g·p, is above 1e-5 m (1000 times the
    # solver's atol): below it, a sensitivity is not resolved by an rtol 1e-8 solve
    # (wire_damping's and friction_velocity_scale's are about 1e-8 m here) and
    # forward and reverse mode may differ even in sign.
    p = np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(params)])
    big = np.abs(grads[0] * p) > 1e-5
    reverse_vs_forward = float(np.max(np.abs(grads[1] - grads[0])[big]
                                      / np.abs(grads[0])[big]))
    return {"xla_setup": df.xla_setup().as_dict(), "workloads": out,
            "reverse_vs_forward_mode": reverse_vs_forward}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=os.path.join("experiments", "results",
                                                  "bench_xla_setup.json"))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child()))
        return 0

    from difffun._xla_setup import strip_from

    from _artefact import write_artefact

    runs = {"off": [], "on": []}  # each child's report, per mode
    for r in range(args.rounds):
        for mode in ("off", "on") if r % 2 == 0 else ("on", "off"):
            env = strip_from(os.environ)  # the child decides, not this process
            env["DIFFFUN_XLA_SETUP"] = "0" if mode == "off" else "1"
            env["JAX_PLATFORMS"] = "cpu"
            t0 = time.perf_counter()
            argv = [sys.executable, os.path.abspath(__file__), "--child"]
            done = subprocess.run(argv, env=env, capture_output=True, text=True,
                                  check=True)
            doc = json.loads(done.stdout.strip().splitlines()[-1])
            want = "opted_out" if mode == "off" else "applied"
            assert doc["xla_setup"]["status"] == want, doc["xla_setup"]
            runs[mode].append(doc)
            print(f"round {r + 1} {mode:3s} ({time.perf_counter() - t0:.0f} s)",
                  flush=True)
    rows = {}
    for name in runs["on"][0]["workloads"]:
        best = {m: min(d["workloads"][name]["time_s"] for d in runs[m]) for m in runs}
        off, on = (runs[m][0]["workloads"][name] for m in ("off", "on"))
        rows[name] = {
            "points": on["points"],
            "best_s_off": best["off"], "best_s_on": best["on"],
            "speedup": best["off"] / best["on"],
            "loops_left_off": off["loops_left"], "loops_left_on": on["loops_left"],
            "value_off": off["value"], "value_on": on["value"],
            "value_relative_difference": abs(on["value"] - off["value"])
            / max(abs(off["value"]), 1e-300),
        }
        r = rows[name]
        print(f"  {name:22s} off {1e3 * r['best_s_off']:9.3f} ms  on "
              f"{1e3 * r['best_s_on']:9.3f} ms  x{r['speedup']:5.2f}  loops left "
              f"{r['loops_left_off']}/{r['loops_left_on']}  values differ by "
              f"{r['value_relative_difference']:.1e}")
    rvf = {m: max(d["reverse_vs_forward_mode"] for d in runs[m]) for m in runs}
    print("reverse vs forward mode, largest relative difference of a gradient "
          f"component: off {rvf['off']:.1e}, on {rvf['on']:.1e}")
    report = {"rounds": args.rounds, "reverse_vs_forward_mode": rvf,
              "note": "best time over the rounds of each mode; off = "
              "DIFFFUN_XLA_SETUP=0 (XLA's default), on = the option; child processes "
              "alternated (off, on, on, off, ...), one CPU device each",
              "workloads": rows}
    write_artefact(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
