"""Speed of ``difffun.identify`` against SciPy ``least_squares`` on the same problem.

The problem is the test bed of experiments/identify_wire.py (two 20 s braking logs at
100 Hz, four physical parameters from the preset), with the noise levels given (the
true ones), so that both sides minimise the same weighted least-squares objective:

* **plain**: the smoothed capstan speed taken as the exact input (difffun
  ``input_correction=None``): 4 unknowns;
* **corrected** (difffun's default): plus the input correction, cubic B-splines every
  0.5 s for each log's capstan speed, fitted jointly: 4 + 2·43 = 90 unknowns.

The SciPy side is the same equations in NumPy (the constants and output formulas of
experiments/_peers.py, a scalar right-hand side for ``solve_ivp``), the same smoothed
input and correction basis, the same coordinates (log of value/preset; correction in
units of the speed noise), Jacobian by finite differences (``jac="2-point"``, with the
block sparsity declared so the two logs' corrections are differenced together),
``method="trf"``, difference step 1e-4 (in coordinates of order one; SciPy's default
1.5e-8 differentiates the adaptive solver's noise). Both integrate at
rtol = atol = 1e-8 with an explicit 5(4) pair (diffrax Tsit5, SciPy RK45); SciPy
DOP853 is timed too on the plain problem.

difffun is timed cold (first call: tracing and compilation included) and warm (a
second call, compiled code reused); both estimates are compared.

Usage: python experiments/bench_identify.py [--out PATH.json]
       [--quick]   (--quick: plain problem only)
"""

from __future__ import annotations

import argparse
import bisect
import math
import os
import platform
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _peers as pe  # noqa: E402
import identify_wire as bed  # noqa: E402
import jax  # noqa: E402

import difffun as df  # noqa: E402
from _artefact import write_artefact  # noqa: E402

from difffun import identify  # noqa: E402

TOL = 1e-8
OFFSET = ("car1_position", "car2_position")


class _Piecewise:
    """Scalar evaluation of a piecewise polynomial (local coefficients, low first)."""

    def __init__(self, breaks, coefs):
        self.x = [float(v) for v in breaks]
        self.c = np.asarray(coefs, dtype=float)
        self.rows = [list(map(float, r)) for r in self.c]

    def __call__(self, t):
        """(value, first derivative) at scalar t, clamped to the range."""
        x = self.x
        t = min(max(t, x[0]), x[-1])
        i = min(max(bisect.bisect_right(x, t) - 1, 0), len(x) - 2)
        u = t - x[i]
        c = self.rows[i]
        v = d = 0.0
        for k in range(len(c) - 1, -1, -1):
            v = v * u + c[k]
        for k in range(len(c) - 1, 0, -1):
            d = d * u + k * c[k]
        return v, d


class SciPyExperiment:
    """One log as a NumPy/SciPy model: rim angle = ∫(smoothed speed + correction)."""

    def __init__(self, log, params, noise, spacing):
        self.log = log
        self.p = params.to_dict()
        self.t = log.t
        self.channels = list(log.names)
        if spacing is None:
            self.channels.remove("capstan_speed")
        # difffun's own smoothed input and correction basis (the public law that
        # identify() builds), so that both sides fit the same problem
        law, _ = df.SmoothingSplineLaw.from_speed(
            log.t, log["capstan_speed"], 1.0, correction=spacing
        )
        self.base = _Piecewise(np.asarray(law.breaks), np.asarray(law.coefs))  # rad
        self.cb = np.asarray(law.corr_breaks)
        self.cbasis = np.asarray(law.corr_basis)
        self.K = self.cbasis.shape[2]
        self.unit = noise["capstan_speed"]
        self.w = np.array([1.0 / noise[c] for c in self.channels])
        self.y = np.stack([log[c] for c in self.channels])
        # input samples at the log times: angle, speed, acceleration
        self.base_s, self.corr_s = law.samples(log.t)

    def residuals(self, values: dict, corr: np.ndarray, method="RK45"):
        q = dict(self.p, **values)
        c = corr * self.unit
        corr_pp = (
            _Piecewise(self.cb, np.einsum("jmk,k->jm", self.cbasis, c))
            if self.K
            else None
        )
        R = q["capstan_radius"]
        w0 = self.base(0.0)[1] + (corr_pp(0.0)[1] if corr_pp else 0.0)
        v0 = R * w0
        k = pe._Consts(pe._floats(q), v0, math)
        EA, l01, l02, rho = k.EA, k.l01, k.l02, k.rho
        mc1, mc2, gsin, mugcos = k.mc1, k.mc2, k.gsin, k.mugcos
        sc, sw, inv_ve, d1, d2 = k.sc, k.sw, 1.0 / k.ve, k.d1, k.d2
        base = self.base
        tanh = math.tanh

        def rhs(t, y):
            x1, v1, x2, v2 = y.tolist()
            th, om = base(t)
            if corr_pp is not None:
                a, b = corr_pp(t)
                th, om = th + a, om + b
            s, sd = R * th, R * om
            l1 = l01 - x1
            l2 = l02 + x2
            m1 = mc1 + 0.5 * rho * l1
            m2 = mc2 + 0.5 * rho * l2
            T1 = EA / l1 * (s - x1 + d1) + sw * (sd - v1)
            T2 = EA / l2 * (x2 - s + d2) + sw * (v2 - sd)
            a1 = (T1 - sc * v1) / m1 - gsin - mugcos * tanh(v1 * inv_ve)
            a2 = (-T2 - sc * v2) / m2 + gsin - mugcos * tanh(v2 * inv_ve)
            return np.array((v1, a1, v2, a2))

        sol = solve_ivp(
            rhs,
            (self.t[0], self.t[-1]),
            [0.0, v0, 0.0, v0],
            method=method,
            rtol=TOL,
            atol=TOL,
            t_eval=self.t,
        )
        if not sol.success:
            return np.full(self.y.size, 1e6)
        x1, v1, x2, v2 = sol.y
        ang = self.base_s + self.corr_s @ c if self.K else self.base_s
        s, sd, sdd = R * ang[0], R * ang[1], R * ang[2]
        T1, T2, a1, a2 = pe._car_terms(k, s, sd, x1, v1, x2, v2)
        sig = {
            "capstan_speed": sd / R,
            "car1_position": x1,
            "car1_acceleration": a1,
            "car2_position": x2,
            "car2_acceleration": a2,
            "motor_torque": k.I * sdd / R + R * (T1 - T2),
        }
        pred = np.stack([sig[ch] for ch in self.channels])
        r = pred - self.y
        for i, ch in enumerate(self.channels):
            if ch in OFFSET:
                r[i] -= r[i].mean()
        return (r * self.w[:, None]).ravel(), pred


def scipy_fit(logs, spacing, method="RK45"):
    scen = bed.scenarios()
    exps = [
        SciPyExperiment(log, sc.params, bed.NOISE, spacing)
        for log, sc in zip(logs, scen, strict=True)
    ]
    ref = {k: float(getattr(scen[0].params, k)) for k in bed.FIT}
    n = len(bed.FIT)
    blocks, at = [], n
    for e in exps:
        blocks.append((at, at + e.K))
        at += e.K
    calls = [0]

    def fun(theta):
        calls[0] += 1
        values = {k: ref[k] * math.exp(theta[j]) for j, k in enumerate(bed.FIT)}
        return np.concatenate(
            [
                e.residuals(values, theta[a:b], method)[0]
                for e, (a, b) in zip(exps, blocks, strict=True)
            ]
        )

    sizes = [e.y.size for e in exps]
    sparsity = lil_matrix((sum(sizes), at), dtype=int)
    row = 0
    for size, (a, b) in zip(sizes, blocks, strict=True):
        sparsity[row : row + size, :n] = 1
        sparsity[row : row + size, a:b] = 1
        row += size
    t0 = time.perf_counter()
    # The difference step is what a careful user picks for an adaptive solver at
    # 1e-8 tolerance (~its square root); SciPy's default (1.5e-8) differentiates the
    # solver's step-size noise and wanders.
    res = least_squares(
        fun,
        np.zeros(at),
        jac="2-point",
        method="trf",
        jac_sparsity=sparsity if at > n else None,
        x_scale=1.0,
        diff_step=1e-4,
        max_nfev=200,
    )
    wall = time.perf_counter() - t0
    est = {k: ref[k] * math.exp(res.x[j]) for j, k in enumerate(bed.FIT)}
    return {
        "time_s": wall,
        "estimates": est,
        "nfev": int(res.nfev),
        "njev": int(res.njev or 0),
        "fun_calls": calls[0],
        "status": int(res.status),
        "message": res.message,
        "unknowns": at,
    }


def difffun_fit(logs, spacing):
    scen = bed.scenarios()
    kw = dict(fit=bed.FIT, noise=bed.NOISE, input_correction=spacing, warn=False)
    t0 = time.perf_counter()
    identify(logs, scen, **kw)  # cold: tracing and compilation included
    cold_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    warm = identify(logs, scen, **kw)
    warm_s = time.perf_counter() - t0
    return {
        "cold_s": cold_s,
        "warm_s": warm_s,
        "estimates": warm.estimates,
        "std_errors": warm.std_errors,
        "iterations": warm.iterations,
        "converged": warm.converged,
    }


def compare(name, d, s):
    diff = {
        k: (s["estimates"][k] - d["estimates"][k]) / d["std_errors"][k] for k in bed.FIT
    }
    return {
        "problem": name,
        "difffun": d,
        "scipy": s,
        "estimate_difference_in_std_errors": diff,
        # A timing is only comparable if both reached the same minimum.
        "same_minimum": bool(max(abs(v) for v in diff.values()) < 0.1),
        "ratio_warm": s["time_s"] / d["warm_s"],
        "ratio_cold": s["time_s"] / d["cold_s"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out", default=os.path.join("experiments", "results", "bench_identify.json")
    )
    ap.add_argument("--quick", action="store_true", help="the plain problem only")
    args = ap.parse_args(argv)
    runs = bed.truth_runs()
    logs = bed.logs_for(runs, 1)
    results = {}
    problems = [("plain", None)] + ([] if args.quick else [("corrected", 0.5)])
    for name, spacing in problems:
        d = difffun_fit(logs, spacing)
        print(
            f"[{name}] difffun: cold {d['cold_s']:.2f} s (compile included), warm "
            f"{d['warm_s']:.2f} s, {d['iterations']} iterations",
            flush=True,
        )
        s = scipy_fit(logs, spacing, "RK45")
        print(
            f"[{name}] scipy least_squares + solve_ivp(RK45): {s['time_s']:.1f} s, "
            f"{s['nfev']} residual evaluations ({s['fun_calls']} calls), "
            f"{s['unknowns']} unknowns",
            flush=True,
        )
        results[name] = compare(name, d, s)
        r = results[name]
        print(
            f"[{name}] ratio scipy/difffun: warm {r['ratio_warm']:.1f}x, cold "
            f"{r['ratio_cold']:.1f}x; estimates differ by "
            + ", ".join(
                f"{k} {v:+.3f}"
                for k, v in r["estimate_difference_in_std_errors"].items()
            )
            + " standard errors",
            flush=True,
        )
        if name == "plain":
            s8 = scipy_fit(logs, spacing, "DOP853")
            results["plain_dop853"] = compare("plain (SciPy DOP853)", d, s8)
            print(
                f"[plain] scipy with DOP853: {s8['time_s']:.1f} s; ratio warm "
                f"{results['plain_dop853']['ratio_warm']:.1f}x"
                + (
                    ""
                    if results["plain_dop853"]["same_minimum"]
                    else " (NOT the same minimum: SciPy stopped elsewhere)"
                ),
                flush=True,
            )
    report = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average": list(os.getloadavg()),
            "jax": jax.__version__,
            "difffun": df.__version__,
        },
        "tolerance": TOL,
        "results": results,
    }
    write_artefact(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
