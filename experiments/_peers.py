"""Peer implementations of the funicular model in SciPy and CasADi (no JAX).

These are independent re-implementations of the equations in
``shared/design/model.md``. The benchmark scripts in ``experiments/`` time them against
``difffun``, and their numbers are an independent check of the JAX core. Nothing here
imports ``difffun`` or JAX, and importing this module does no work beyond defining
things (CasADi is imported lazily, on the first CasADi call).

Parameters are plain dicts keyed by model.md's code names (:data:`PARAM_NAMES`); extra
keys are ignored, missing ones raise ``KeyError``.

Two drives are implemented:

* **Forward, prescribed capstan kinematics** (model.md "Ways to drive the capstan"
  1) with the cycloidal law :func:`cycloidal_law`; state ``(x1, v1, x2, v2)``.
* **The paper's planner** (way 3, law on car 1) with the constant-deceleration law
  :func:`constant_decel_law`; state ``(RΘ, x2, v2)``.

Both SciPy drivers split the integration where the law switches branch (t = T, or the
stop time), so no step straddles a kink in the right-hand side. The CasADi integrators
write the laws with ``if_else`` and put the switch time on the output grid.

Run ``python experiments/_peers.py`` for the self-check (agreement, timings, planner
figures for the paper's cases A/B/C).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.integrate import solve_ivp

__all__ = [
    "PARAM_NAMES",
    "PAPER",
    "CASES",
    "paper_params",
    "initial_statics",
    "cycloidal_law",
    "constant_decel_law",
    "forward_rhs",
    "plan_rhs",
    "scipy_forward",
    "scipy_plan",
    "forward_signals",
    "plan_signals",
    "casadi_param_vector",
    "casadi_forward_integrator",
    "casadi_forward",
    "casadi_forward_map",
    "casadi_forward_batch",
    "casadi_plan_integrator",
    "casadi_plan",
    "casadi_plan_map",
    "casadi_plan_batch",
]

#: The parameter names of model.md, in the order of the CasADi parameter vector.
PARAM_NAMES: tuple[str, ...] = (
    "car_mass",
    "passenger_mass",
    "passengers_1",
    "passengers_2",
    "wire_mass_per_length",
    "wire_area",
    "wire_modulus",
    "wire_length_1",
    "wire_length_2",
    "slope_angle",
    "capstan_radius",
    "capstan_inertia",
    "rolling_friction",
    "car_damping",
    "wire_damping",
    "gravity",
    "friction_velocity_scale",
)

#: The ``paper`` preset of model.md (case A's wire lengths).
PAPER: dict[str, float] = {
    "car_mass": 12_000.0,
    "passenger_mass": 70.0,
    "passengers_1": 150.0,
    "passengers_2": 0.0,
    "wire_mass_per_length": 6.0,
    "wire_area": 6.35e-4,
    "wire_modulus": 1.2e11,
    "wire_length_1": 1283.0,
    "wire_length_2": 39.0,
    "slope_angle": math.radians(7.0),
    "capstan_radius": 1.75,
    "capstan_inertia": 1_400.0,
    "rolling_friction": 0.01,
    "car_damping": 500.0,
    "wire_damping": 12_000.0,
    "gravity": 9.81,
    "friction_velocity_scale": 0.01,
}

#: The paper's cases: (wire_length_1 m, wire_length_2 m, initial speed v0 m/s).
CASES: dict[str, tuple[float, float, float]] = {
    "A": (1283.0, 39.0, -3.0),
    "B": (39.0, 1283.0, 3.0),
    "C": (661.0, 661.0, 3.0),
}

_TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------
# Parameters and the initial steady state
# --------------------------------------------------------------------------------------


def paper_params(case: str) -> tuple[dict[str, float], float]:
    """The ``paper`` preset for case ``"A"``, ``"B"`` or ``"C"``, and its initial speed.

    Returns:
        ``(params, v0)``: a fresh dict of all 17 parameters (SI units) with the case's
        wire lengths, and the initial speed v0 in m/s (A: −3, B: +3, C: +3).

    Raises:
        ValueError: for an unknown case letter.
    """
    key = str(case).strip().upper()
    if key not in CASES:
        raise ValueError(f"unknown case {case!r}; the paper's cases are A, B and C")
    l1, l2, v0 = CASES[key]
    p = dict(PAPER)
    p["wire_length_1"] = l1
    p["wire_length_2"] = l2
    return p, v0


def _floats(p: Mapping[str, float]) -> dict[str, float]:
    missing = [name for name in PARAM_NAMES if name not in p]
    if missing:
        raise KeyError(f"missing parameters: {', '.join(missing)}")
    return {name: float(p[name]) for name in PARAM_NAMES}


def initial_statics(p: Mapping[str, float], v0: float) -> tuple[float, float, float]:
    """Static elongations and torque of the steady motion at speed ``v0`` (model.md).

    T1(0) = m1·g·sin α + μ·m1·g·cos α·s(v0) + σc·v0, δ1 = T1(0)/k1(0);
    T2(0) = m2·g·sin α − μ·m2·g·cos α·s(v0) − σc·v0, δ2 = T2(0)/k2(0);
    M(0) = R·(T1(0) − T2(0)), with k_i(0) = E·A/l0i and m_i at t = 0.

    Returns:
        ``(delta1 m, delta2 m, M0 N m)``.

    Raises:
        ValueError: if either initial tension is ≤ 0 (a slack wire).
    """
    q = _floats(p)
    c = _Consts(q, float(v0), math)
    if c.T10 <= 0.0 or c.T20 <= 0.0:
        raise ValueError(
            f"initial wire tensions T1(0) = {c.T10:.6g} N, T2(0) = {c.T20:.6g} N: "
            "a wire would be slack at t = 0 (both must be > 0). Check slope_angle, "
            "the masses and the sign of v0"
        )
    return c.d1, c.d2, c.R * (c.T10 - c.T20)


class _Consts:
    """Derived constants of one parameter set, on floats (``math``) or CasADi SX."""

    def __init__(self, q: Mapping, v0, lib):
        self.EA = q["wire_modulus"] * q["wire_area"]
        self.l01 = q["wire_length_1"]
        self.l02 = q["wire_length_2"]
        self.rho = q["wire_mass_per_length"]
        self.mc1 = q["car_mass"] + q["passengers_1"] * q["passenger_mass"]
        self.mc2 = q["car_mass"] + q["passengers_2"] * q["passenger_mass"]
        self.R = q["capstan_radius"]
        self.I = q["capstan_inertia"] + self.rho * (self.l01 + self.l02) * self.R**2 / 2
        self.gsin = q["gravity"] * lib.sin(q["slope_angle"])
        self.mugcos = q["rolling_friction"] * q["gravity"] * lib.cos(q["slope_angle"])
        self.sc = q["car_damping"]
        self.sw = q["wire_damping"]
        self.ve = q["friction_velocity_scale"]
        m10 = self.mc1 + self.rho * self.l01 / 2
        m20 = self.mc2 + self.rho * self.l02 / 2
        sv0 = lib.tanh(v0 / self.ve)
        self.T10 = m10 * self.gsin + self.mugcos * m10 * sv0 + self.sc * v0
        self.T20 = m20 * self.gsin - self.mugcos * m20 * sv0 - self.sc * v0
        self.d1 = self.T10 * self.l01 / self.EA
        self.d2 = self.T20 * self.l02 / self.EA


# --------------------------------------------------------------------------------------
# Motion laws (NumPy, vectorised)
# --------------------------------------------------------------------------------------


def cycloidal_law(t, v0: float, T: float = 12.0, *, branch: int | None = None):
    """Cycloidal stop of the capstan rim: returns ``(s, v, a)`` of RΘ(t).

    v(t) = v0·(1 − t/T + sin(2πt/T)/(2π)), a(t) = −(2·v0/T)·sin²(πt/T),
    s(t) = v0·[t − t²/(2T) + T/(4π²)·(1 − cos(2πt/T))] for t < T; then at rest at s(T).

    Args:
        t: time(s), s.
        v0: initial rim speed, m/s. T: stop time, s.
        branch: force the moving (0) or resting (1) branch; default chooses by t < T.
    """
    t = np.asarray(t, dtype=float)
    w = _TWO_PI / T
    s_mov = v0 * (t - t * t / (2 * T) + T / (4 * math.pi**2) * (1 - np.cos(w * t)))
    v_mov = v0 * (1 - t / T + np.sin(w * t) / _TWO_PI)
    a_mov = -(2 * v0 / T) * np.sin(math.pi * t / T) ** 2
    s_rest = np.full_like(t, v0 * T / 2)
    zero = np.zeros_like(t)
    if branch == 0:
        return s_mov, v_mov, a_mov
    if branch == 1:
        return s_rest, zero, zero
    moving = t < T
    return (
        np.where(moving, s_mov, s_rest),
        np.where(moving, v_mov, zero),
        np.where(moving, a_mov, zero),
    )


def constant_decel_law(t, v0: float, decel: float = 0.25, *, branch: int | None = None):
    """Constant deceleration from ``v0`` to rest, then at rest: ``(x, v, a)`` of a car.

    The stop time is t_s = |v0|/decel; x(t) = v0·t − sgn(v0)·decel·t²/2 for t < t_s.

    Args:
        t: time(s), s. v0: initial speed, m/s. decel: deceleration magnitude, m/s².
        branch: force the moving (0) or resting (1) branch; default chooses by t < t_s.
    """
    t = np.asarray(t, dtype=float)
    ts = abs(v0) / decel
    acc = -math.copysign(decel, v0)
    x_mov = v0 * t + 0.5 * acc * t * t
    v_mov = v0 + acc * t
    a_mov = np.full_like(t, acc)
    x_rest = np.full_like(t, 0.5 * v0 * ts)
    zero = np.zeros_like(t)
    if branch == 0:
        return x_mov, v_mov, a_mov
    if branch == 1:
        return x_rest, zero, zero
    moving = t < ts
    return (
        np.where(moving, x_mov, x_rest),
        np.where(moving, v_mov, zero),
        np.where(moving, a_mov, zero),
    )


# --------------------------------------------------------------------------------------
# Right-hand sides (scalar, plain Python floats: the fastest fair form for solve_ivp)
# --------------------------------------------------------------------------------------


def forward_rhs(p: Mapping[str, float], v0: float, T: float = 12.0, branch: int = 0):
    """``f(t, y)`` for prescribed capstan kinematics, state ``y = (x1, v1, x2, v2)``.

    ``branch`` 0 uses the cycloidal law's moving branch (t ≤ T), 1 its resting branch.
    """
    q = _floats(p)
    c = _Consts(q, float(v0), math)
    EA, l01, l02, rho = c.EA, c.l01, c.l02, c.rho
    mc1, mc2, gsin, mugcos = c.mc1, c.mc2, c.gsin, c.mugcos
    sc, sw, inv_ve, d1, d2 = c.sc, c.sw, 1.0 / c.ve, c.d1, c.d2
    v0 = float(v0)
    T = float(T)
    w = _TWO_PI / T
    cT = T / (4 * math.pi**2)
    s_rest = v0 * T / 2
    tanh, sin, cos = math.tanh, math.sin, math.cos

    def rhs(t, y):
        x1, v1, x2, v2 = y.tolist()
        if branch == 0:
            s = v0 * (t - t * t / (2 * T) + cT * (1 - cos(w * t)))
            sd = v0 * (1 - t / T + sin(w * t) / _TWO_PI)
        else:
            s = s_rest
            sd = 0.0
        l1 = l01 - x1
        l2 = l02 + x2
        m1 = mc1 + 0.5 * rho * l1
        m2 = mc2 + 0.5 * rho * l2
        T1 = EA / l1 * (s - x1 + d1) + sw * (sd - v1)
        T2 = EA / l2 * (x2 - s + d2) + sw * (v2 - sd)
        a1 = (T1 - sc * v1) / m1 - gsin - mugcos * tanh(v1 * inv_ve)
        a2 = (-T2 - sc * v2) / m2 + gsin - mugcos * tanh(v2 * inv_ve)
        return np.array((v1, a1, v2, a2))

    return rhs


def plan_rhs(p: Mapping[str, float], v0: float, decel: float = 0.25, branch: int = 0):
    """``f(t, y)`` for the planner with the law on car 1, state ``y = (RΘ, x2, v2)``.

    RΘ̇ = ẋ1 + [T1,req − k1·(RΘ − x1 + δ1)]/σw (model.md way 3). ``branch`` 0 uses the
    decelerating branch of :func:`constant_decel_law`, 1 the resting one.

    Raises:
        ValueError: if wire_damping ≤ 0 (the planner ODE needs σw > 0).
    """
    q = _floats(p)
    if q["wire_damping"] <= 0.0:
        raise ValueError("the planner ODE needs wire_damping > 0 N s/m")
    c = _Consts(q, float(v0), math)
    EA, l01, l02, rho = c.EA, c.l01, c.l02, c.rho
    mc1, mc2, gsin, mugcos = c.mc1, c.mc2, c.gsin, c.mugcos
    sc, sw, inv_ve, d1, d2 = c.sc, c.sw, 1.0 / c.ve, c.d1, c.d2
    inv_sw = 1.0 / sw
    v0 = float(v0)
    ts = abs(v0) / decel
    acc = -math.copysign(decel, v0)
    x_rest = 0.5 * v0 * ts
    tanh = math.tanh

    def rhs(t, y):
        rth, x2, v2 = y.tolist()
        if branch == 0:
            x1 = v0 * t + 0.5 * acc * t * t
            v1 = v0 + acc * t
            a1 = acc
        else:
            x1 = x_rest
            v1 = 0.0
            a1 = 0.0
        l1 = l01 - x1
        m1 = mc1 + 0.5 * rho * l1
        T1req = m1 * (a1 + gsin + mugcos * tanh(v1 * inv_ve)) + sc * v1
        rthd = v1 + (T1req - EA / l1 * (rth - x1 + d1)) * inv_sw
        l2 = l02 + x2
        m2 = mc2 + 0.5 * rho * l2
        T2 = EA / l2 * (x2 - rth + d2) + sw * (v2 - rthd)
        a2 = (-T2 - sc * v2) / m2 + gsin - mugcos * tanh(v2 * inv_ve)
        return np.array((rthd, v2, a2))

    return rhs


# --------------------------------------------------------------------------------------
# SciPy drivers
# --------------------------------------------------------------------------------------


def _split_solve(rhs_of_branch, y0, t_switch, duration, t_out, method, rtol, atol):
    """Integrate [0, t_switch] with branch 0 and [t_switch, duration] with branch 1."""
    segments = [(0, 0.0, min(t_switch, duration))]
    if t_switch < duration:
        segments.append((1, t_switch, duration))
    ys = []
    nfev = njev = 0
    y = np.asarray(y0, dtype=float)
    for k, (branch, ta, tb) in enumerate(segments):
        # Output points in (ta, tb], plus ta itself for the first segment; a point at
        # the switch time belongs to the segment that ends there.
        mask = (t_out <= tb) & ((t_out >= ta) if k == 0 else (t_out > ta))
        # Make tb an evaluation point too so the next segment starts from the exact
        # endpoint (solve_ivp's last step ends exactly at tb).
        t_eval = np.unique(np.concatenate([t_out[mask], [tb]]))
        sol = solve_ivp(
            rhs_of_branch(branch),
            (ta, tb),
            y,
            method=method,
            rtol=rtol,
            atol=atol,
            t_eval=t_eval,
        )
        if not sol.success:
            raise RuntimeError(
                f"solve_ivp({method}) failed on [{ta}, {tb}]: {sol.message}"
            )
        keep = np.isin(sol.t, t_out[mask])
        ys.append(sol.y[:, keep])
        y = sol.y[:, -1]
        nfev += sol.nfev
        njev += sol.njev
    return np.concatenate(ys, axis=1), nfev, njev


def scipy_forward(
    p: Mapping[str, float],
    v0: float,
    T: float = 12.0,
    duration: float = 24.0,
    method: str = "RK45",
    rtol: float = 1e-8,
    atol: float = 1e-8,
    n_out: int = 2401,
) -> dict:
    """Forward simulation with the cycloidal capstan law, by SciPy's ``solve_ivp``.

    The integration is split at t = T (the law's resting branch starts there), each part
    with its own smooth right-hand side; outputs come from solve_ivp's dense output at
    ``t_eval``.

    Returns:
        dict with ``t`` (``n_out`` even points on [0, duration]), ``x1, v1, x2, v2``
        (m, m/s), ``nfev`` (RHS evaluations, both parts), ``njev``, ``method``.

    Raises:
        ValueError: slack initial wire.
        RuntimeError: solver failure, or a wire length ≤ 0.
    """
    initial_statics(p, v0)  # validates
    t_out = np.linspace(0.0, duration, n_out)
    y, nfev, njev = _split_solve(
        lambda b: forward_rhs(p, v0, T, b),
        [0.0, v0, 0.0, v0],
        T,
        duration,
        t_out,
        method,
        rtol,
        atol,
    )
    _check_lengths(p, y[0], y[2])
    return {
        "t": t_out,
        "x1": y[0],
        "v1": y[1],
        "x2": y[2],
        "v2": y[3],
        "nfev": nfev,
        "njev": njev,
        "method": method,
    }


def scipy_plan(
    p: Mapping[str, float],
    v0: float,
    decel: float = 0.25,
    duration: float = 24.0,
    method: str = "RK45",
    rtol: float = 1e-8,
    atol: float = 1e-8,
    n_out: int = 2401,
) -> dict:
    """The paper's planner, law on car 1, by ``solve_ivp``; split at the stop time.

    Returns:
        dict with ``t``, ``rtheta`` (RΘ, m), ``x2, v2``, ``nfev``, ``njev``, ``method``.
        Car 1's motion is the law itself (:func:`constant_decel_law`).

    Raises:
        ValueError: slack initial wire, or wire_damping ≤ 0.
        RuntimeError: solver failure.
    """
    initial_statics(p, v0)
    t_out = np.linspace(0.0, duration, n_out)
    ts = abs(v0) / decel
    y, nfev, njev = _split_solve(
        lambda b: plan_rhs(p, v0, decel, b),
        [0.0, 0.0, v0],
        ts,
        duration,
        t_out,
        method,
        rtol,
        atol,
    )
    x1, _, _ = constant_decel_law(t_out, v0, decel)
    _check_lengths(p, x1, y[1])
    return {
        "t": t_out,
        "rtheta": y[0],
        "x2": y[1],
        "v2": y[2],
        "nfev": nfev,
        "njev": njev,
        "method": method,
    }


def _check_lengths(p, x1, x2):
    if np.any(p["wire_length_1"] - x1 <= 0) or np.any(p["wire_length_2"] + x2 <= 0):
        raise RuntimeError("a free wire length became <= 0 m during the run")


# --------------------------------------------------------------------------------------
# Derived signals (model.md column names), vectorised NumPy
# --------------------------------------------------------------------------------------


def _car_terms(c, s, sd, x1, v1, x2, v2):
    """Tensions and car accelerations for rim position/speed (s, sd) and car states."""
    l1 = c.l01 - x1
    l2 = c.l02 + x2
    m1 = c.mc1 + 0.5 * c.rho * l1
    m2 = c.mc2 + 0.5 * c.rho * l2
    T1 = c.EA / l1 * (s - x1 + c.d1) + c.sw * (sd - v1)
    T2 = c.EA / l2 * (x2 - s + c.d2) + c.sw * (v2 - sd)
    a1 = (T1 - m1 * c.gsin - c.mugcos * m1 * np.tanh(v1 / c.ve) - c.sc * v1) / m1
    a2 = (-T2 + m2 * c.gsin - c.mugcos * m2 * np.tanh(v2 / c.ve) - c.sc * v2) / m2
    return T1, T2, a1, a2


def forward_signals(
    p: Mapping[str, float], v0: float, out: dict, T: float = 12.0
) -> dict:
    """All model.md signals of a :func:`scipy_forward` / :func:`casadi_forward` result.

    At t = T the moving branch of the law is used (both branches agree there).
    """
    c = _Consts(_floats(p), float(v0), math)
    t = out["t"]
    s, sd, sdd = cycloidal_law(t, v0, T)
    x1, v1, x2, v2 = out["x1"], out["v1"], out["x2"], out["v2"]
    T1, T2, a1, a2 = _car_terms(c, s, sd, x1, v1, x2, v2)
    return {
        "t": t,
        "capstan_angle": s / c.R,
        "capstan_speed": sd / c.R,
        "capstan_acceleration": sdd / c.R,
        "car1_position": x1,
        "car1_speed": v1,
        "car1_acceleration": a1,
        "car2_position": x2,
        "car2_speed": v2,
        "car2_acceleration": a2,
        "wire1_tension": T1,
        "wire2_tension": T2,
        "motor_torque": c.I * sdd / c.R + c.R * (T1 - T2),
    }


def plan_signals(
    p: Mapping[str, float], v0: float, out: dict, decel: float = 0.25
) -> dict:
    """All model.md signals of a :func:`scipy_plan` / :func:`casadi_plan` result.

    Θ̈ is the analytic derivative of the planner's RΘ̇ between the law's switches (the
    impulses at t = 0 and at the stop time are not represented). At the stop time itself
    the decelerating branch is used, at t = 0 also (the law starts braking at 0⁺).
    """
    c = _Consts(_floats(p), float(v0), math)
    t = out["t"]
    ts = abs(v0) / decel
    x1, v1, a1 = constant_decel_law(t, v0, decel)
    at_stop = np.isclose(t, ts, rtol=0, atol=1e-12)
    a1 = np.where(at_stop, -math.copysign(decel, v0), a1)
    rth, x2, v2 = out["rtheta"], out["x2"], out["v2"]
    l1 = c.l01 - x1
    m1 = c.mc1 + 0.5 * c.rho * l1
    sgn1 = np.tanh(v1 / c.ve)
    T1 = m1 * (a1 + c.gsin + c.mugcos * sgn1) + c.sc * v1
    k1 = c.EA / l1
    e1 = rth - x1 + c.d1
    rthd = v1 + (T1 - k1 * e1) / c.sw
    # d/dt of RΘ̇ with zero jerk: ṁ1 = −ρ ẋ1/2, k̇1 = EA ẋ1/l1².
    dm1 = -0.5 * c.rho * v1
    dT1 = (
        dm1 * (a1 + c.gsin + c.mugcos * sgn1)
        + m1 * c.mugcos * (1 - sgn1**2) / c.ve * a1
        + c.sc * a1
    )
    dk1 = c.EA * v1 / l1**2
    rthdd = a1 + (dT1 - dk1 * e1 - k1 * (rthd - v1)) / c.sw
    _, T2, _, a2 = _car_terms(c, rth, rthd, x1, v1, x2, v2)
    return {
        "t": t,
        "capstan_angle": rth / c.R,
        "capstan_speed": rthd / c.R,
        "capstan_acceleration": rthdd / c.R,
        "car1_position": x1,
        "car1_speed": v1,
        "car1_acceleration": a1,
        "car2_position": x2,
        "car2_speed": v2,
        "car2_acceleration": a2,
        "wire1_tension": T1,
        "wire2_tension": T2,
        "motor_torque": c.I * rthdd / c.R + c.R * (T1 - T2),
    }


# --------------------------------------------------------------------------------------
# CasADi (CVODES) integrators; parameters are a symbolic vector
# --------------------------------------------------------------------------------------

#: Extra entries after PARAM_NAMES in the CasADi parameter vector, per drive.
_FORWARD_EXTRA = ("v0", "T")
_PLAN_EXTRA = ("v0", "decel")


def casadi_param_vector(p: Mapping[str, float], *extra: float) -> np.ndarray:
    """Column ``[PARAM_NAMES..., *extra]``: extra (v0, T) forward, (v0, decel) plan."""
    q = _floats(p)
    return np.array([q[n] for n in PARAM_NAMES] + [float(e) for e in extra])


def _cvodes_opts(rtol, atol, method):
    opts = {"reltol": rtol, "abstol": atol, "max_num_steps": 100_000}
    if method == "adams":
        opts["linear_multistep_method"] = "adams"
        opts["nonlinear_solver_iteration"] = "functional"
    elif method != "bdf":
        raise ValueError(f"method must be 'bdf' or 'adams', got {method!r}")
    return opts


def _tgrid(duration, n_out, t_switch=None):
    if n_out < 2:
        raise ValueError("n_out must be >= 2 (the grid includes t = 0)")
    grid = np.linspace(0.0, duration, n_out)
    if (
        t_switch is not None
        and 0 < t_switch < duration
        and not np.any(np.isclose(grid, t_switch, rtol=0, atol=1e-12))
    ):
        grid = np.sort(np.append(grid, t_switch))
    return grid


@functools.lru_cache(maxsize=32)
def _forward_function(T_switch, duration, rtol, atol, n_out, method):
    import casadi as ca

    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 4)
    P = ca.SX.sym("p", len(PARAM_NAMES) + len(_FORWARD_EXTRA))
    q = {name: P[i] for i, name in enumerate(PARAM_NAMES)}
    v0, T = P[len(PARAM_NAMES)], P[len(PARAM_NAMES) + 1]
    c = _Consts(q, v0, ca)
    w = _TWO_PI / T
    moving = t < T
    s = ca.if_else(
        moving,
        v0 * (t - t * t / (2 * T) + T / (4 * math.pi**2) * (1 - ca.cos(w * t))),
        v0 * T / 2,
    )
    sd = ca.if_else(moving, v0 * (1 - t / T + ca.sin(w * t) / _TWO_PI), 0)
    x1, v1, x2, v2 = x[0], x[1], x[2], x[3]
    l1 = c.l01 - x1
    l2 = c.l02 + x2
    m1 = c.mc1 + 0.5 * c.rho * l1
    m2 = c.mc2 + 0.5 * c.rho * l2
    T1 = c.EA / l1 * (s - x1 + c.d1) + c.sw * (sd - v1)
    T2 = c.EA / l2 * (x2 - s + c.d2) + c.sw * (v2 - sd)
    a1 = (T1 - c.sc * v1) / m1 - c.gsin - c.mugcos * ca.tanh(v1 / c.ve)
    a2 = (-T2 - c.sc * v2) / m2 + c.gsin - c.mugcos * ca.tanh(v2 / c.ve)
    dae = {"t": t, "x": x, "p": P, "ode": ca.vertcat(v1, a1, v2, a2)}
    grid = _tgrid(duration, n_out, T_switch)
    F = ca.integrator(
        "forward", "cvodes", dae, 0.0, grid[1:], _cvodes_opts(rtol, atol, method)
    )
    return F, grid


def casadi_forward_integrator(
    p: Mapping[str, float] | None = None,
    v0: float | None = None,
    T: float = 12.0,
    duration: float = 24.0,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    *,
    n_out: int = 2401,
    method: str = "bdf",
):
    """CVODES integrator of the cycloidal forward problem (built once and cached).

    The model's 17 parameters, v0 and T are one symbolic parameter vector (see
    :func:`casadi_param_vector`), so the same compiled integrator serves any parameter
    set; the law is written with ``if_else(t < T, ...)``. ``T`` here only puts the
    switch time on the output grid (if ``n_out`` does not already hit it); the law's
    T is the parameter entry. ``n_out = 2`` gives the states at T and at ``duration``.

    Returns:
        ``(F, grid, x0, pvec)``: the CasADi integrator ``F(x0=4x1, p=19x1) -> xf`` with
        ``xf`` of shape 4 × (len(grid) − 1) (grid without t = 0), the output grid, and
        ``x0``/``pvec`` for ``p, v0, T`` (``None`` when ``p`` is not given).
    """
    F, grid = _forward_function(
        float(T), float(duration), float(rtol), float(atol), int(n_out), method
    )
    if p is None:
        return F, grid, None, None
    initial_statics(p, v0)
    return F, grid, np.array([0.0, v0, 0.0, v0]), casadi_param_vector(p, v0, T)


def casadi_forward(
    p, v0, T=12.0, duration=24.0, rtol=1e-8, atol=1e-8, *, n_out=2401, method="bdf"
) -> dict:
    """One CVODES run of the cycloidal forward problem; dict as :func:`scipy_forward`.

    ``t`` is the output grid (n_out even points, plus T if they miss it); ``nfev`` is
    CVODES' RHS-evaluation count when CasADi reports it.
    """
    F, grid, x0, pv = casadi_forward_integrator(
        p, v0, T, duration, rtol, atol, n_out=n_out, method=method
    )
    xf = np.asarray(F(x0=x0, p=pv)["xf"])
    y = np.concatenate([x0[:, None], xf], axis=1)
    stats = F.stats()
    return {
        "t": grid,
        "x1": y[0],
        "v1": y[1],
        "x2": y[2],
        "v2": y[3],
        "nfev": stats.get("nfevals"),
        "nsteps": stats.get("nsteps"),
        "method": "cvodes-" + method,
    }


def casadi_forward_map(
    n: int,
    threads: int = 2,
    *,
    T: float = 12.0,
    duration: float = 24.0,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    n_out: int = 2,
    method: str = "bdf",
):
    """``integrator.map(n, "thread", threads)`` of the forward integrator.

    Inputs: ``x0`` 4 × n and ``p`` 19 × n (columns from :func:`casadi_param_vector`).
    Output ``xf``: 4 × (n·(len(grid) − 1)), member by member. Default ``n_out = 2``:
    each member returns its state at T (the switch time is always added to the grid)
    and at ``duration``.
    """
    F, _, _, _ = casadi_forward_integrator(
        None, None, T, duration, rtol, atol, n_out=n_out, method=method
    )
    return F.map(n, "thread", threads)


def casadi_forward_batch(
    p,
    v0,
    vary: str,
    values: Sequence[float],
    threads: int = 2,
    *,
    T=12.0,
    duration=24.0,
    rtol=1e-8,
    atol=1e-8,
    method="bdf",
    mapped=None,
) -> np.ndarray:
    """Final states (n × 4) of the forward problem with ``vary`` set to ``values``.

    Each member stops at T on its way (T is on the output grid), only t = duration is
    returned. ``mapped`` may be a prebuilt :func:`casadi_forward_map` (for timing).
    """
    values = np.asarray(values, dtype=float)
    n = values.size
    base = casadi_param_vector(p, v0, T)
    P = np.repeat(base[:, None], n, axis=1)
    P[PARAM_NAMES.index(vary), :] = values
    for k in range(n):
        initial_statics(dict(zip(PARAM_NAMES, P[: len(PARAM_NAMES), k])), v0)
    X0 = np.repeat(np.array([[0.0], [v0], [0.0], [v0]]), n, axis=1)
    if mapped is None:
        mapped = casadi_forward_map(
            n, threads, T=T, duration=duration, rtol=rtol, atol=atol, method=method
        )
    xf = np.asarray(mapped(x0=X0, p=P)["xf"])  # 4 x (n * outputs per member)
    return xf.reshape(4, n, -1)[:, :, -1].T


@functools.lru_cache(maxsize=32)
def _plan_function(t_switch, duration, rtol, atol, n_out, method):
    import casadi as ca

    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 3)
    P = ca.SX.sym("p", len(PARAM_NAMES) + len(_PLAN_EXTRA))
    q = {name: P[i] for i, name in enumerate(PARAM_NAMES)}
    v0, decel = P[len(PARAM_NAMES)], P[len(PARAM_NAMES) + 1]
    c = _Consts(q, v0, ca)
    ts = ca.fabs(v0) / decel
    acc = -ca.sign(v0) * decel
    moving = t < ts
    x1 = ca.if_else(moving, v0 * t + 0.5 * acc * t * t, 0.5 * v0 * ts)
    v1 = ca.if_else(moving, v0 + acc * t, 0)
    a1 = ca.if_else(moving, acc, 0)
    rth, x2, v2 = x[0], x[1], x[2]
    l1 = c.l01 - x1
    m1 = c.mc1 + 0.5 * c.rho * l1
    T1req = m1 * (a1 + c.gsin + c.mugcos * ca.tanh(v1 / c.ve)) + c.sc * v1
    rthd = v1 + (T1req - c.EA / l1 * (rth - x1 + c.d1)) / c.sw
    l2 = c.l02 + x2
    m2 = c.mc2 + 0.5 * c.rho * l2
    T2 = c.EA / l2 * (x2 - rth + c.d2) + c.sw * (v2 - rthd)
    a2 = (-T2 - c.sc * v2) / m2 + c.gsin - c.mugcos * ca.tanh(v2 / c.ve)
    dae = {"t": t, "x": x, "p": P, "ode": ca.vertcat(rthd, v2, a2)}
    grid = _tgrid(duration, n_out, t_switch)
    F = ca.integrator(
        "plan", "cvodes", dae, 0.0, grid[1:], _cvodes_opts(rtol, atol, method)
    )
    return F, grid


def casadi_plan_integrator(
    p=None,
    v0=None,
    decel=0.25,
    duration=24.0,
    rtol=1e-8,
    atol=1e-8,
    *,
    n_out=2401,
    method="bdf",
):
    """CVODES integrator of the planner (law on car 1), state ``(RΘ, x2, v2)``.

    Parameters: PARAM_NAMES, v0, decel (22 entries). The law uses ``if_else(t < t_s)``;
    ``v0, decel`` given here put t_s = |v0|/decel on the output grid.

    Returns:
        ``(F, grid, x0, pvec)`` as :func:`casadi_forward_integrator`.
    """
    ts = abs(v0) / decel if v0 is not None else None
    F, grid = _plan_function(
        ts, float(duration), float(rtol), float(atol), int(n_out), method
    )
    if p is None:
        return F, grid, None, None
    initial_statics(p, v0)
    if float(p["wire_damping"]) <= 0:
        raise ValueError("the planner ODE needs wire_damping > 0 N s/m")
    return F, grid, np.array([0.0, 0.0, v0]), casadi_param_vector(p, v0, decel)


def casadi_plan(
    p, v0, decel=0.25, duration=24.0, rtol=1e-8, atol=1e-8, *, n_out=2401, method="bdf"
) -> dict:
    """One CVODES planner run; same dict as :func:`scipy_plan`."""
    F, grid, x0, pv = casadi_plan_integrator(
        p, v0, decel, duration, rtol, atol, n_out=n_out, method=method
    )
    xf = np.asarray(F(x0=x0, p=pv)["xf"])
    y = np.concatenate([x0[:, None], xf], axis=1)
    stats = F.stats()
    return {
        "t": grid,
        "rtheta": y[0],
        "x2": y[1],
        "v2": y[2],
        "nfev": stats.get("nfevals"),
        "nsteps": stats.get("nsteps"),
        "method": "cvodes-" + method,
    }


def casadi_plan_map(
    n: int,
    threads: int = 2,
    *,
    v0=None,
    decel=0.25,
    duration=24.0,
    rtol=1e-8,
    atol=1e-8,
    n_out=2,
    method="bdf",
):
    """``map(n, "thread", threads)`` of the planner integrator (x0 3 × n, p 22 × n)."""
    F, _, _, _ = casadi_plan_integrator(
        None, v0, decel, duration, rtol, atol, n_out=n_out, method=method
    )
    return F.map(n, "thread", threads)


def casadi_plan_batch(
    p,
    v0,
    vary: str,
    values: Sequence[float],
    threads: int = 2,
    *,
    decel=0.25,
    duration=24.0,
    rtol=1e-8,
    atol=1e-8,
    method="bdf",
    mapped=None,
) -> np.ndarray:
    """Final planner states (n × 3) with parameter ``vary`` set to ``values``."""
    values = np.asarray(values, dtype=float)
    n = values.size
    base = casadi_param_vector(p, v0, decel)
    P = np.repeat(base[:, None], n, axis=1)
    P[PARAM_NAMES.index(vary), :] = values
    for k in range(n):
        initial_statics(dict(zip(PARAM_NAMES, P[: len(PARAM_NAMES), k])), v0)
    X0 = np.repeat(np.array([[0.0], [0.0], [v0]]), n, axis=1)
    if mapped is None:
        mapped = casadi_plan_map(
            n,
            threads,
            v0=v0,
            decel=decel,
            duration=duration,
            rtol=rtol,
            atol=atol,
            method=method,
        )
    xf = np.asarray(mapped(x0=X0, p=P)["xf"])  # 3 x (n * outputs per member)
    return xf.reshape(3, n, -1)[:, :, -1].T


# --------------------------------------------------------------------------------------
# Self-check
# --------------------------------------------------------------------------------------


def _best_time(fn, repeat=5):
    best = math.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _self_check() -> bool:  # pragma: no cover - a script
    checks: list[tuple[str, bool]] = []
    p, v0 = paper_params("A")
    d1, d2, M0 = initial_statics(p, v0)
    print(
        f"case A statics: delta1 = {d1:.6e} m, delta2 = {d2:.6e} m, M0 = {M0:.6e} N m"
    )

    # The scalar RHS against the vectorised model terms, at random states.
    rng = np.random.default_rng(0)
    c = _Consts(_floats(p), v0, math)
    for branch, tt in ((0, 5.3), (1, 17.0)):
        f = forward_rhs(p, v0, 12.0, branch)
        for _ in range(5):
            y = rng.normal(size=4) * [1.0, 3.0, 1.0, 3.0]
            s, sd, _ = cycloidal_law(tt, v0, 12.0)
            _, _, a1, a2 = _car_terms(c, s, sd, *y)
            ref = np.array([y[1], a1, y[3], a2])
            assert np.allclose(f(tt, y), ref, rtol=1e-12, atol=1e-12)

    print("\n== forward, cycloidal capstan law, case A, x2(24 s) ==")
    ref = scipy_forward(p, v0, method="DOP853", rtol=1e-13, atol=1e-13)
    x2ref = ref["x2"][-1]
    print(
        f"reference DOP853 rtol=atol=1e-13: x2(24) = {x2ref:.12f} m "
        f"(nfev {ref['nfev']})"
    )
    rows = []
    for name, fn in (
        ("scipy RK45", lambda: scipy_forward(p, v0, method="RK45")),
        ("scipy DOP853", lambda: scipy_forward(p, v0, method="DOP853")),
        ("casadi cvodes bdf", lambda: casadi_forward(p, v0, method="bdf")),
        ("casadi cvodes adams", lambda: casadi_forward(p, v0, method="adams")),
        (
            "casadi cvodes bdf (final only)",
            lambda: casadi_forward(p, v0, method="bdf", n_out=2),
        ),
    ):
        fn()  # build / warm up
        dt, out = _best_time(fn, 5)
        rows.append((name, dt, out))
        print(
            f"{name:32s} x2(24) = {out['x2'][-1]:.12f} m  "
            f"err {out['x2'][-1] - x2ref:+.2e}"
            f"  best {dt * 1e3:8.2f} ms  nfev {out['nfev']}"
        )
    x2s = [r[2]["x2"][-1] for r in rows]
    checks.append(
        (
            "forward A: RK45, DOP853, CVODES agree on x2(24 s) to 1e-6 m",
            max(x2s) - min(x2s) < 1e-6,
        )
    )
    print(f"max spread between peers: {max(x2s) - min(x2s):.2e} m")
    # Whole-trajectory agreement on the common even grid.
    rk, dop, cv = rows[0][2], rows[1][2], rows[2][2]
    on_grid = np.isin(cv["t"], rk["t"])
    print(
        "max |x2 - x2 ref| over grid: "
        f"RK45 {np.max(np.abs(rk['x2'] - ref['x2'])):.2e} m; "
        f"DOP853 {np.max(np.abs(dop['x2'] - ref['x2'])):.2e} m; "
        f"cvodes {np.max(np.abs(cv['x2'][on_grid] - ref['x2'])):.2e} m"
    )
    sig = forward_signals(p, v0, ref)
    print(
        "forward A: peak |car2 acc| "
        f"{np.max(np.abs(sig['car2_acceleration'])):.4f} m/s^2, "
        f"min T2 {sig['wire2_tension'].min():.1f} N, peak |M| "
        f"{np.max(np.abs(sig['motor_torque'])):.1f} N m"
    )

    for nmap in (8, 32):
        for vary, values in (
            ("passengers_1", np.linspace(0, 150, nmap)),
            ("wire_damping", np.linspace(6000, 24000, nmap)),
        ):
            for threads in (1, 2):
                mapped = casadi_forward_map(nmap, threads)
                fn = functools.partial(
                    casadi_forward_batch, p, v0, vary, values, threads, mapped=mapped
                )
                fn()
                dt, xf = _best_time(fn, 3)
                print(
                    f"casadi map n={nmap:3d} threads={threads} vary {vary:13s}: best "
                    f"{dt * 1e3:8.2f} ms total, {dt / nmap * 1e3:7.3f} ms/member"
                )
        # Check one member against a single run.
        k = nmap // 3
        single = casadi_forward(dict(p, wire_damping=values[k]), v0, n_out=2)
        assert abs(single["x2"][-1] - xf[k, 2]) < 1e-12, (single["x2"][-1], xf[k, 2])

    print("\n== planner, constant deceleration 0.25 m/s^2 on car 1 ==")
    for case in ("A", "B", "C"):
        pc, v0c = paper_params(case)
        ref = scipy_plan(pc, v0c, method="DOP853", rtol=1e-12, atol=1e-12, n_out=24001)
        sig = plan_signals(pc, v0c, ref)
        a2 = sig["car2_acceleration"]
        ipk = np.argmax(np.abs(a2))
        dtheta_lag = sig["capstan_angle"] * pc["capstan_radius"] - sig["car1_position"]
        print(
            f"case {case}: peak |car2 acc| {abs(a2[ipk]):.4f} m/s^2 at t = "
            f"{sig['t'][ipk]:.2f} s; min T1 {sig['wire1_tension'].min():10.1f} N, "
            f"min T2 {sig['wire2_tension'].min():10.1f} N, max T1 "
            f"{sig['wire1_tension'].max():.1f} N, "
            f"max T2 {sig['wire2_tension'].max():.1f} N;"
            f" peak |M| {np.max(np.abs(sig['motor_torque'])):.1f} N m; "
            f"RΘ - x1 in [{dtheta_lag.min():.4f}, {dtheta_lag.max():.4f}] m"
        )
        before = sig["t"] < abs(v0c) / 0.25
        print(
            f"    peak |car2 acc| before the stop {np.max(np.abs(a2[before])):.4f}, "
            f"after {np.max(np.abs(a2[~before])):.4f} m/s^2"
        )
        peak, t2min, t1min = (
            abs(a2[ipk]),
            sig["wire2_tension"].min(),
            sig["wire1_tension"].min(),
        )
        if case == "A":
            checks.append(("planner A: peak car-2 acc > 5 m/s^2", peak > 5.0))
            checks.append(("planner A: wire 2 goes slack (min T2 < 0)", t2min < 0.0))
        elif case == "B":
            checks.append(("planner B: peak car-2 acc < 0.4 m/s^2", peak < 0.4))
        else:
            checks.append(
                ("planner C: peak car-2 acc in [0.4, 0.5] m/s^2", 0.4 <= peak <= 0.5)
            )
        if case in "BC":
            checks.append(
                (f"planner {case}: no negative tension", min(t1min, t2min) > 0.0)
            )
        for name, fn in (
            ("scipy RK45", lambda: scipy_plan(pc, v0c, method="RK45")),
            ("scipy DOP853", lambda: scipy_plan(pc, v0c, method="DOP853")),
            ("scipy LSODA", lambda: scipy_plan(pc, v0c, method="LSODA")),
            ("casadi cvodes bdf", lambda: casadi_plan(pc, v0c, method="bdf")),
        ):
            fn()
            dt, out = _best_time(fn, 3)
            err = np.max(
                np.abs(
                    out["x2"][np.isin(out["t"], ref["t"])]
                    - ref["x2"][np.isin(ref["t"], out["t"])]
                )
            )
            print(
                f"    {name:20s} x2(24) = {out['x2'][-1]:.10f} m, max |x2 - ref| "
                f"{err:.2e} m, best {dt * 1e3:8.2f} ms, nfev {out['nfev']}"
            )
    n = 16
    mapped = casadi_plan_map(n, 2, v0=v0)
    values = np.linspace(0, 150, n)
    fn = functools.partial(
        casadi_plan_batch, p, v0, "passengers_1", values, 2, mapped=mapped
    )
    fn()
    dt, xf = _best_time(fn, 3)
    single = scipy_plan(
        dict(p, passengers_1=values[5]),
        v0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        n_out=2,
    )
    print(
        f"casadi planner map n={n} threads=2 (case A, vary passengers_1): best "
        f"{dt * 1e3:.2f} ms, {dt / n * 1e3:.3f} ms/member; member 5 x2(24) vs DOP853 "
        f"{xf[5, 1] - single['x2'][-1]:+.2e} m"
    )
    checks.append(
        (
            "planner map member matches a single DOP853 run to 1e-6 m",
            abs(xf[5, 1] - single["x2"][-1]) < 1e-6,
        )
    )

    print()
    for text, ok in checks:
        print(f"{'ok  ' if ok else 'FAIL'} {text}")
    return all(ok for _, ok in checks)


if __name__ == "__main__":
    raise SystemExit(0 if _self_check() else 1)
