"""The drive study of issue 7, from the public API.

1. Drive sizing: the audit of the paper's cases with a gearbox (ratio 40, η = 0.95,
   motor rotor 2 kg m²) and a helical output mesh: motor torque, power, energy drawn and
   regenerated, gear loss, mesh forces, tension margin and safety factor. Power balance
   residuals for ρ = 0 and ρ > 0.
2. Tension-only wires: case A with the paper's law, slack intervals and peaks, against
   the linear wire.
3. PI speed drive tracking a law: by default the per-case tuned laws of the tuning
   study (``--tuned results/tune_study/study.json``, from
   experiments/tune_deceleration.py), or ``--law TOML`` (a ``[law]`` table such as the
   tuned law written by ``difffun tune``), or ``--tuned none`` for a 12 s 4-5-6-7
   stop on car 1 (asked for, never a silent fallback: a missing study file is an
   error, since the README's PI figures are about the tuned laws), gains tuned with optax through the closed loop over cases A, B, C × loads 0/150,
   under a motor torque limit 1.2 × the ideal law's peak.
4. The energy-shaping stop controller, gains tuned with optax over cases A, B, C ×
   loads 0/150: stop error, minimum tensions, peak accelerations against the same
   (tuned) open-loop laws.

Usage: python experiments/drive_study.py [--steps N] [--law LAW.toml] [--out DIR]
Writes DIR/drive_study.json and the audit figure DIR/audit_C.png.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import optax

import difffun as df
from difffun import write_json

from difffun import stack_scenarios
from difffun.plotting import plot_audit
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _artefact import write_artefact  # noqa: E402

CASES = "ABC"
LOADS = (0.0, 150.0)
GEARBOX = df.Gearbox(ratio=40.0, efficiency=0.95, motor_inertia=2.0)
MESH = df.GearMesh(module=0.02, teeth=80, helix_angle=0.2)


TUNED = os.path.join("experiments", "results", "tune_deceleration.json")


def load_laws(path, tuned):
    """{case: (law, on)} and a description. Priority: --law TOML (one law for every
    case), else the per-case tuned laws of the tuning study (``--tuned`` JSON, written
    by experiments/tune_deceleration.py); ``--tuned none`` asks for a 12 s 4-5-6-7 stop
    on car 1. A ``--tuned`` file that does not exist is an error, not a fallback."""
    if path is not None:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
        law, on = df.law_from_table(dict(doc.get("law", doc)))
        return {c: (law, on) for c in CASES}, path
    if tuned is not None and tuned.lower() != "none":
        import json

        if not os.path.exists(tuned):
            raise SystemExit(
                f"drive_study: {tuned} does not exist: run "
                "experiments/tune_deceleration.py first (its per-case tuned laws are "
                "what the README's PI figures are about), or pass --tuned none for a "
                "12 s 4-5-6-7 stop"
            )

        with open(tuned) as f:
            study = json.load(f)
        laws = {}
        for c in CASES:
            table = dict(study["per_case"][c]["law"])
            laws[c] = df.law_from_table(table)
        return laws, f"per-case tuned laws of {tuned}"
    return {c: (df.Polynomial4567(12.0), "car1") for c in CASES}, "polynomial_4567 (12 s)"


def ideal_run(params, v0, law, on):
    if on == "capstan":
        return df.simulate(params, v0, law, audit=True)
    return df.plan(params, v0, law, car=int(on[-1]), audit=True)


def part_sizing(out):
    rows = {}
    for case in CASES:
        p, v0 = df.paper_case(case, gearbox=GEARBOX)
        sol = df.plan(p, v0, df.ConstantDeceleration(0.25), audit=True)
        smooth = df.plan(p, v0, df.Polynomial4567(12.0), audit=True)
        a = df.audit(smooth, mesh=MESH)
        rows[case] = {
            "paper_law": df.audit(sol, mesh=MESH).summary,
            "polynomial_4567": a.summary,
        }
        if case == "C":
            plot_audit(a, os.path.join(out, "audit_C.png"),
                       title="case C, 4-5-6-7 stop, gearbox i = 40, η = 0.95")
    rho0 = df.plan(df.paper_case("B", wire_mass_per_length=0.0, gearbox=GEARBOX)[0], 3.0,
                   df.Polynomial4567(12.0), audit=True)
    rows["balance"] = {
        "rho_0": float(df.power_balance(rho0)["relative_residual"]),
        "rho_6": float(df.power_balance(
            df.plan(df.paper_case("B", gearbox=GEARBOX)[0], 3.0, df.Polynomial4567(12.0),
                    audit=True))["relative_residual"]),
    }
    return rows


def part_slack():
    p, v0 = df.paper_case("A")
    lin = df.plan(p, v0, df.ConstantDeceleration(0.25))
    one = df.plan(p.replace(tension_only=True), v0, df.ConstantDeceleration(0.25),
                  audit=True)
    return {
        "linear": {"wire2_min_tension": float(lin.wire2_tension.min()),
                   "car2_peak_acceleration": lin.metrics()["car2_peak_acceleration"]},
        "tension_only": {
            "wire2_min_tension": float(one.wire2_tension.min()),
            "car2_peak_acceleration": one.metrics()["car2_peak_acceleration"],
            "slack_intervals": one.slack.to_dict(),
            "slack_time_s": [float(x) for x in one.slack.total_time()],
            "balance_relative_residual": float(df.power_balance(one)["relative_residual"]),
        },
    }


def part_pi(laws, steps):
    results = {}
    t0 = time.perf_counter()
    for case in CASES:
        law, on = laws[case]
        scen = [df.Scenario(*df.paper_case(case, passengers_1=n, gearbox=GEARBOX))
                for n in LOADS]
        ideals = [ideal_run(s.params, s.initial_speed, law, on) for s in scen]
        # One reference per load: the capstan law of each ideal run; the drive is tuned
        # on the worst speed error over the loads. The limit is 1.2x the ideal peak.
        peak = max(float(jnp.max(jnp.abs(GEARBOX.motor_torque(i.motor_torque,
                                                                i.capstan_speed))))
                   for i in ideals)
        limits = df.MotorLimits(max_torque=1.2 * peak)
        refs = [i.capstan_law() for i in ideals]
        target = jnp.stack([i.capstan_speed for i in ideals])
        params, v0 = stack_scenarios(scen)
        ref_stack = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *refs)
        opts = df.SolverOptions(rtol=1e-7, atol=1e-7)

        def run(g, ref, pp, vv):
            ctrl = df.SpeedPI(ref, kp=g["kp"], ki=g["ki"])
            return df.simulate(pp, vv, df.ClosedLoop(ctrl, limits), options=opts,
                               throw=False)

        def loss(u):
            g = {"kp": jnp.exp(u[0]), "ki": jnp.exp(u[1])}
            sols = jax.vmap(run, in_axes=(None, 0, 0, 0))(g, ref_stack, params, v0)
            err = (sols.capstan_speed - target) / jnp.max(jnp.abs(target))
            return df.objectives.smooth_max(jnp.abs(err).reshape(-1)), sols

        vg = jax.jit(jax.value_and_grad(lambda u: loss(u)[0]))
        u = jnp.log(jnp.array([2e5, 4e5]))  # deliberately soft start
        opt = optax.adam(0.2)
        state = opt.init(u)
        hist = []
        for _ in range(steps):
            v, g = vg(u)
            hist.append(float(v))
            upd, state = opt.update(g, state, u)
            u = optax.apply_updates(u, upd)
        _, sols = jax.jit(loss)(u)
        err = jnp.max(jnp.abs(sols.capstan_speed - target)) / jnp.max(jnp.abs(target))
        peaks = {}
        for i, n in enumerate(LOADS):
            mi = ideals[i].metrics()
            mc = jax.tree_util.tree_map(lambda x, i=i: x[i], sols).metrics()
            peaks[str(int(n))] = {
                k: {"ideal": mi[k], "pi": mc[k], "ratio": mc[k] / mi[k]}
                for k in ("car1_peak_acceleration", "car2_peak_acceleration")
            }
        motor = GEARBOX.motor_torque(sols.motor_torque, sols.capstan_speed)
        results[case] = {
            "kp": float(jnp.exp(u[0])), "ki": float(jnp.exp(u[1])),
            "loss_history": hist,
            "speed_error": float(err),
            "torque_limit": 1.2 * peak,
            "peak_motor_torque": float(jnp.max(jnp.abs(motor))),
            "peaks": peaks,
        }
        print(f"  PI case {case}: speed error {float(err):.4%}, kp {results[case]['kp']:.3g}, "
              f"ki {results[case]['ki']:.3g}", flush=True)
    results["wall_time_s"] = time.perf_counter() - t0
    return results


def part_energy(steps, laws):
    scen = [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in CASES for n in LOADS]
    params, v0 = stack_scenarios(scen)
    opts = df.SolverOptions(rtol=1e-7, atol=1e-7)
    names = ("shaped_acceleration", "braking", "stretch_damping", "filter_time")
    start = df.EnergyShapingStop()
    u0 = jnp.log(jnp.array([float(getattr(start, n)) for n in names]))

    def run(g, pp, vv):
        ctrl = df.EnergyShapingStop(target=jnp.sign(vv) * 18.0, **g)
        return df.simulate(pp, vv, df.ClosedLoop(ctrl), duration=30.0, dt_save=0.02,
                           options=opts, throw=False)

    def evaluate(u):
        g = {n: jnp.exp(u[i]) for i, n in enumerate(names)}
        sols = jax.vmap(run, in_axes=(None, 0, 0))(g, params, v0)
        late = sols.car1_position[:, -151:] - jnp.sign(v0)[:, None] * 18.0
        acc = jnp.concatenate([jnp.abs(sols.car1_acceleration),
                               jnp.abs(sols.car2_acceleration)], axis=1)
        tmin = jnp.minimum(jnp.min(sols.wire1_tension, axis=1),
                           jnp.min(sols.wire2_tension, axis=1))
        peak = df.objectives.smooth_max(acc.reshape(-1))
        miss = df.objectives.smooth_max(jnp.abs(late).reshape(-1))
        # Peak acceleration, with penalties on a stop error above 1 cm and a tension
        # below 8 kN (margins under the 2 cm / 5 kN requirements).
        loss = (peak + 50.0 * jax.nn.relu(miss - 0.01) ** 2 * 100
                + 1e-8 * jnp.sum(jax.nn.relu(8e3 - tmin) ** 2))
        return loss, (sols, peak, miss, tmin)

    vg = jax.jit(jax.value_and_grad(lambda u: evaluate(u)[0]))
    ev = jax.jit(evaluate)
    opt = optax.adam(0.03)
    state = opt.init(u0)
    u, hist = u0, []
    best = (jnp.inf, u0)
    t0 = time.perf_counter()
    for k in range(steps):
        v, g = vg(u)
        hist.append(float(v))
        _, (_, _, miss, tmin) = ev(u)
        if float(v) < float(best[0]) and float(miss) <= 0.02 and float(jnp.min(tmin)) > 5e3:
            best = (v, u)
        upd, state = opt.update(g, state, u)
        u = optax.apply_updates(u, upd)
    wall = time.perf_counter() - t0

    def report(uu):
        _, (sols, _, _, _) = ev(uu)
        late = sols.car1_position[:, -1] - jnp.sign(v0) * 18.0
        rows = []
        for i, s in enumerate(scen):
            m = jax.tree_util.tree_map(lambda x, i=i: x[i], sols).metrics()
            ideal = ideal_run(s.params, s.initial_speed, *laws["ABC"[i // 2]]).metrics()
            rows.append({
                "case": "ABC"[i // 2], "passengers_1": LOADS[i % 2],
                "stop_error_m": float(late[i]),
                "wire1_min_tension": m["wire1_min_tension"],
                "wire2_min_tension": m["wire2_min_tension"],
                "car1_peak_acceleration": m["car1_peak_acceleration"],
                "car2_peak_acceleration": m["car2_peak_acceleration"],
                "ideal_law_car1_peak_acceleration": ideal["car1_peak_acceleration"],
                "ideal_law_car2_peak_acceleration": ideal["car2_peak_acceleration"],
            })
        return {"gains": {n: float(jnp.exp(uu[i])) for i, n in enumerate(names)},
                "scenarios": rows}

    return {"start": report(u0), "tuned": report(best[1]), "loss_history": hist,
            "wall_time_s": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=25)
    ap.add_argument("--law", default=None, help="TOML with a [law] table, for every case")
    ap.add_argument("--tuned", default=TUNED,
                    help="study.json of the tuning study: its per-case tuned laws "
                    "('none': a 12 s 4-5-6-7 stop instead)")
    ap.add_argument("--out", default=os.path.join("results", "drive_study"))
    ap.add_argument("--parts", default="1,2,3,4")
    ap.add_argument("--artefact", default=os.path.join("experiments", "results",
                                                       "drive_study.json"),
                    help="the committed result JSON (with provenance) the README quotes")
    args = ap.parse_args(argv)
    parts = {int(x) for x in args.parts.split(",")}
    os.makedirs(args.out, exist_ok=True)
    laws, law_name = load_laws(args.law, args.tuned)
    print("laws:", law_name, flush=True)
    study = {"law": law_name}
    t0 = time.perf_counter()
    if 1 in parts:
        study["sizing"] = part_sizing(args.out)
        print("sizing:", {c: round(study["sizing"][c]["polynomial_4567"]["motor_peak_torque"])
                          for c in CASES}, study["sizing"]["balance"], flush=True)
    if 2 in parts:
        study["slack"] = part_slack()
        s = study["slack"]["tension_only"]
        print(f"slack (case A): {len(s['slack_intervals']['wire2'])} intervals, "
              f"{s['slack_time_s'][1]:.2f} s slack, min force {s['wire2_min_tension']:.3f} N",
              flush=True)
    if 3 in parts:
        study["pi"] = part_pi(laws, args.steps)
    if 4 in parts:
        study["energy"] = part_energy(args.steps, laws)
        for r in study["energy"]["tuned"]["scenarios"]:
            print(f"  energy {r['case']}{int(r['passengers_1'])}: stop error "
                  f"{r['stop_error_m'] * 100:.2f} cm, peaks {r['car1_peak_acceleration']:.3f}/"
                  f"{r['car2_peak_acceleration']:.3f} (ideal law "
                  f"{r['ideal_law_car1_peak_acceleration']:.3f}/"
                  f"{r['ideal_law_car2_peak_acceleration']:.3f}), min T "
                  f"{min(r['wire1_min_tension'], r['wire2_min_tension']) / 1e3:.1f} kN")
    study["wall_time_s"] = time.perf_counter() - t0
    write_json(os.path.join(args.out, "drive_study.json"), study)
    write_artefact(args.artefact, study)
    print(f"wrote {args.out}/drive_study.json and {args.artefact} in "
          f"{study['wall_time_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
