"""difffun against an independent NumPy/SciPy reference of model.md (issue 12, A.4).

Everything below the ``# -- reference`` line is written from model.md alone: the
three-body equations with variable car masses, the stiffness EA/l of the changing free
lengths, wire and car damping, tanh-smoothed Coulomb friction and gravity, the initial
steady state, and both drives (prescribed capstan kinematics, and the planner with the
law imposed on car 1 or on car 2). It is integrated with
``scipy.integrate.solve_ivp`` (DOP853) piecewise between the law's breakpoints. It
imports nothing from difffun: difffun is used only for the public API under test
(``paper_case``, ``simulate``, ``plan``, the two laws and the ``FunicularParams``
fields).

The comparison is made per signal as max|difffun − reference| / max|reference| over
the samples (a per-sample relative error is meaningless where a signal crosses zero).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import difffun as df

# -- reference -----------------------------------------------------------------------

NAMES = (
    "car_mass", "passenger_mass", "passengers_1", "passengers_2",
    "wire_mass_per_length", "wire_area", "wire_modulus", "wire_length_1",
    "wire_length_2", "slope_angle", "capstan_radius", "capstan_inertia",
    "rolling_friction", "car_damping", "wire_damping", "gravity",
    "friction_velocity_scale",
)


class Plant:
    """model.md's quantities for one parameter set (plain floats)."""

    def __init__(self, p: dict[str, float], v0: float):
        self.__dict__.update(p)
        self.EA = p["wire_modulus"] * p["wire_area"]
        self.l01, self.l02 = p["wire_length_1"], p["wire_length_2"]
        self.R = p["capstan_radius"]
        self.rho = p["wire_mass_per_length"]
        self.sw, self.sc = p["wire_damping"], p["car_damping"]
        self.mu, self.g = p["rolling_friction"], p["gravity"]
        self.ve = p["friction_velocity_scale"]
        self.sa, self.ca = math.sin(p["slope_angle"]), math.cos(p["slope_angle"])
        self.I = p["capstan_inertia"] + self.rho * (self.l01 + self.l02) * self.R**2 / 2
        m1, m2 = self.masses(0.0, 0.0)
        S = self.sign(v0)
        T1 = m1 * self.g * self.sa + self.mu * m1 * self.g * self.ca * S + self.sc * v0
        T2 = m2 * self.g * self.sa - self.mu * m2 * self.g * self.ca * S - self.sc * v0
        assert T1 > 0 and T2 > 0, "slack at t = 0"
        self.d1 = T1 / (self.EA / self.l01)
        self.d2 = T2 / (self.EA / self.l02)

    def masses(self, x1, x2):
        base = self.car_mass
        m1 = base + self.passengers_1 * self.passenger_mass
        m2 = base + self.passengers_2 * self.passenger_mass
        return m1 + self.rho * (self.l01 - x1) / 2, m2 + self.rho * (self.l02 + x2) / 2

    def sign(self, v):
        return math.tanh(v / self.ve)

    def dsign(self, v):
        return (1.0 - math.tanh(v / self.ve) ** 2) / self.ve

    def stiff(self, x1, x2):
        return self.EA / (self.l01 - x1), self.EA / (self.l02 + x2)

    def tensions(self, s, vs, x1, v1, x2, v2):
        k1, k2 = self.stiff(x1, x2)
        T1 = k1 * (s - x1 + self.d1) + self.sw * (vs - v1)
        T2 = k2 * (x2 - s + self.d2) + self.sw * (v2 - vs)
        return T1, T2

    def car_acc(self, T1, T2, x1, v1, x2, v2):
        m1, m2 = self.masses(x1, x2)
        gs, gc = self.g * self.sa, self.mu * self.g * self.ca
        a1 = (T1 - m1 * gs - m1 * gc * self.sign(v1) - self.sc * v1) / m1
        a2 = (-T2 + m2 * gs - m2 * gc * self.sign(v2) - self.sc * v2) / m2
        return a1, a2


class ConstDecel:
    """x(t) of the paper's law: constant deceleration d from v0 to rest."""

    def __init__(self, d):
        self.d = d

    def end(self, v0):
        return abs(v0) / self.d

    def __call__(self, t, v0):  # (x, v, a, jerk); right limit at the breakpoints
        T, a = self.end(v0), -math.copysign(self.d, v0)
        if t >= T:
            return v0 * T + 0.5 * a * T * T, 0.0, 0.0, 0.0
        return v0 * t + 0.5 * a * t * t, v0 + a * t, a, 0.0

    def breaks(self, v0):
        return [self.end(v0)]


class Cycloid:
    """x(t) of a cycloidal stop in T seconds: a = −(v0/T)(1 − cos 2πt/T)."""

    def __init__(self, T):
        self.T = T

    def end(self, v0):
        return self.T

    def __call__(self, t, v0):
        T = self.T
        w = 2 * math.pi / T
        tc = min(t, T)
        x = v0 * (tc - tc * tc / (2 * T) + (1 - math.cos(w * tc)) / (w * w * T))
        if t >= T:
            return x, 0.0, 0.0, 0.0
        v = v0 * (1 - t / T + math.sin(w * t) / (2 * math.pi))
        return x, v, -(v0 / T) * (1 - math.cos(w * t)), -(v0 / T) * w * math.sin(w * t)

    def breaks(self, v0):
        return [self.T]


# Reference tolerances: far below the 1e-7 asserted. The planner's capstan ODE is
# stiff-ish (time constant σw/k1 = 6 ms for case B's 39 m wire 1): there DOP853 at
# rtol 1e-12 agreed with difffun to 9e-8 and at 1e-13 to 8e-9 (the reference's own
# error; difffun's Tsit5 and Kvaerno5 agree with each other to 1e-9). Radau was as
# accurate but 10x slower in case A.
METHOD, RTOL = "DOP853", 1e-13


def _piecewise(rhs, y0, breaks, duration, ts):
    """Integrate from sample to sample (and breakpoint), so no dense-output
    interpolation enters (DOP853's interpolant was off by 5e-7 near a friction sign
    change). At a breakpoint the sample is the right limit; the state is continuous."""
    edges = [b for b in breaks if 0.0 < b < duration]
    grid = np.unique(np.concatenate([ts, edges, [0.0, duration]]))
    out = np.empty((len(ts), len(y0)))
    y = np.asarray(y0, dtype=float)
    index = {float(t): i for i, t in enumerate(ts)}
    for a, b in zip(grid[:-1], grid[1:]):
        if float(a) in index:
            out[index[float(a)]] = y
        r = solve_ivp(rhs, (a, b), y, method=METHOD, rtol=RTOL, atol=RTOL)
        assert r.success, r.message
        y = r.y[:, -1]
    out[index[float(grid[-1])]] = y
    return out


def reference_capstan(p, v0, law, duration, ts):
    """Drive 1: RΘ(t) prescribed by the law; integrate both cars; M from the capstan."""
    P = Plant(p, v0)

    def rhs(t, y):
        x1, v1, x2, v2 = y
        s, vs, _, _ = law(t, v0)
        T1, T2 = P.tensions(s, vs, x1, v1, x2, v2)
        a1, a2 = P.car_acc(T1, T2, x1, v1, x2, v2)
        return [v1, a1, v2, a2]

    ys = _piecewise(rhs, [0.0, v0, 0.0, v0], law.breaks(v0), duration, ts)
    rows = []
    for t, (x1, v1, x2, v2) in zip(ts, ys):
        s, vs, acc_s, _ = law(t, v0)
        T1, T2 = P.tensions(s, vs, x1, v1, x2, v2)
        a1, a2 = P.car_acc(T1, T2, x1, v1, x2, v2)
        M = P.I * acc_s / P.R + P.R * (T1 - T2)
        rows.append((s, vs, acc_s, x1, v1, a1, x2, v2, a2, T1, T2, M))
    return _columns(rows, P.R)


def reference_planner(p, v0, law, duration, ts, car=1):
    """Drive 3: law on car ``car``; integrate RΘ's first-order ODE and the other car."""
    P = Plant(p, v0)
    gs, gc = P.g * P.sa, P.mu * P.g * P.ca

    def motion(t, y):
        """Everything at (t, y): s, ṡ, s̈, both cars (x, v, a), T1, T2."""
        s, xo, vo = y
        xj, vj, aj, jj = law(t, v0)
        if car == 1:
            x1, v1, a1, x2, v2 = xj, vj, aj, xo, vo
            m1, _ = P.masses(x1, x2)
            k1, _ = P.stiff(x1, x2)
            f = gs + gc * P.sign(v1)
            T1req = m1 * (a1 + f) + P.sc * v1
            e1 = s - x1 + P.d1
            vs = v1 + (T1req - k1 * e1) / P.sw
            dm1 = -P.rho * v1 / 2
            dT1req = dm1 * (a1 + f) + m1 * (jj + gc * P.dsign(v1) * a1) + P.sc * a1
            dk1 = P.EA * v1 / (P.l01 - x1) ** 2
            acc_s = a1 + (dT1req - dk1 * e1 - k1 * (vs - v1)) / P.sw
            T1, T2 = P.tensions(s, vs, x1, v1, x2, v2)
            _, a2 = P.car_acc(T1, T2, x1, v1, x2, v2)
        else:
            x1, v1, x2, v2, a2 = xo, vo, xj, vj, aj
            _, m2 = P.masses(x1, x2)
            _, k2 = P.stiff(x1, x2)
            f = gs - gc * P.sign(v2)
            T2req = m2 * (-a2 + f) - P.sc * v2
            e2 = x2 - s + P.d2
            vs = v2 + (k2 * e2 - T2req) / P.sw
            dm2 = P.rho * v2 / 2
            dT2req = dm2 * (-a2 + f) + m2 * (-jj - gc * P.dsign(v2) * a2) - P.sc * a2
            dk2 = -P.EA * v2 / (P.l02 + x2) ** 2
            acc_s = a2 + (dk2 * e2 + k2 * (v2 - vs) - dT2req) / P.sw
            T1, T2 = P.tensions(s, vs, x1, v1, x2, v2)
            a1, _ = P.car_acc(T1, T2, x1, v1, x2, v2)
        return s, vs, acc_s, x1, v1, a1, x2, v2, a2, T1, T2

    def rhs(t, y):
        m = motion(t, y)
        if car == 1:
            return [m[1], m[7], m[8]]
        return [m[1], m[4], m[5]]

    ys = _piecewise(rhs, [0.0, 0.0, v0], law.breaks(v0), duration, ts)
    rows = []
    for t, y in zip(ts, ys):
        m = motion(t, y)
        M = P.I * m[2] / P.R + P.R * (m[9] - m[10])
        rows.append((*m, M))
    return _columns(rows, P.R), P


def _columns(rows, R):
    a = np.array(rows, dtype=float)
    names = ("capstan_angle", "capstan_speed", "capstan_acceleration",
             "car1_position", "car1_speed", "car1_acceleration",
             "car2_position", "car2_speed", "car2_acceleration",
             "wire1_tension", "wire2_tension", "motor_torque")
    cols = dict(zip(names, a.T))
    for n in ("capstan_angle", "capstan_speed", "capstan_acceleration"):
        cols[n] = cols[n] / R
    return cols


# -- comparison ----------------------------------------------------------------------

OPTS = df.SolverOptions(rtol=1e-12, atol=1e-12, max_steps=400_000)
DT = 0.05
DURATION = 24.0
STATE = ("capstan_angle", "capstan_speed", "car1_position", "car1_speed",
         "car2_position", "car2_speed", "wire1_tension", "wire2_tension")
DERIVED = ("car1_acceleration", "car2_acceleration", "capstan_acceleration",
           "motor_torque")


def _plain(params):
    return {n: float(getattr(params, n)) for n in NAMES}


def _errors(sol, ref):
    out = {}
    for name in STATE + DERIVED:
        got = np.asarray(getattr(sol, name), dtype=float)
        exp = ref[name]
        out[name] = float(np.max(np.abs(got - exp)) / np.max(np.abs(exp)))
    return out


# Agreement asserted: 1e-7, against 7.8e-9 achieved in the default set (worst: case B's
# planner torque, where the remaining error is the reference's own DOP853 error) and
# 2e-11..7e-10 elsewhere. The bar is 1e-6. A 0.1 kg change of car_mass (8e-6
# relative) already gives 7.9e-6 on wire 2's tension in case C.
TOL = 1e-7
# The slow set's worst plants (seed 11, cycloidal, planner: 3e-7 on the capstan
# acceleration, a stiffer plant) get the 1e-6.
TOL_SLOW = 1e-6


def _check(errs, label, tol=TOL):
    worst = max(errs, key=errs.get)
    print(f"{label}: worst {worst} {errs[worst]:.2e}; "
          + ", ".join(f"{k} {v:.1e}" for k, v in errs.items()))
    bad = {k: v for k, v in errs.items() if not v <= tol}
    assert not bad, (label, bad)


def _run(params, v0, mode, law_kind, law_arg, car=1):
    ts = np.round(np.arange(0.0, DURATION + DT / 2, DT), 12)
    if law_kind == "const":
        law, ref_law = df.ConstantDeceleration(law_arg), ConstDecel(law_arg)
    else:
        law, ref_law = df.Cycloidal(law_arg), Cycloid(law_arg)
    p = _plain(params)
    if mode == "capstan":
        sol = df.simulate(params, v0, law, duration=DURATION, dt_save=DT, options=OPTS)
        ref = reference_capstan(p, v0, ref_law, DURATION, ts)
    else:
        sol = df.plan(params, v0, law, car=car, duration=DURATION, dt_save=DT,
                      options=OPTS)
        ref, _ = reference_planner(p, v0, ref_law, DURATION, ts, car=car)
    np.testing.assert_allclose(np.asarray(sol.t), ts, rtol=0, atol=1e-12)
    return sol, ref


@pytest.mark.parametrize("case", "ABC")
def test_paper_case_planner_matches_the_reference(case):
    """The paper's runs (planner, law on car 1, 0.25 m/s² from ±3 m/s) to 1e-6."""
    params, v0 = df.paper_case(case)
    sol, ref = _run(params, v0, "planner", "const", 0.25)
    _check(_errors(sol, ref), f"case {case} planner")


@pytest.mark.parametrize("case", "ABC")
def test_paper_case_capstan_kinematics_matches_the_reference(case):
    params, v0 = df.paper_case(case)
    sol, ref = _run(params, v0, "capstan", "const", 0.25)
    _check(_errors(sol, ref), f"case {case} capstan")


def test_planner_with_the_law_on_car_2_matches_the_reference():
    """model.md's j = 2 equations: case C's plant, a cycloidal stop imposed on car 2
    (a smooth law, so the jerk term of dT2,req/dt is exercised too)."""
    params, v0 = df.paper_case("C", passengers_2=40.0)
    sol, ref = _run(params, v0, "planner", "cyc", 12.0, car=2)
    _check(_errors(sol, ref), "case C planner, car 2")


def _random_plant(rng):
    """A plausible plant far from the preset (every field changed) and a v0."""
    while True:
        total = rng.uniform(600.0, 2000.0)
        l1 = rng.uniform(40.0, total - 40.0)
        p = dict(
            car_mass=rng.uniform(4e3, 2e4), passenger_mass=rng.uniform(55.0, 95.0),
            passengers_1=rng.uniform(0.0, 150.0), passengers_2=rng.uniform(0.0, 150.0),
            wire_mass_per_length=rng.uniform(0.0, 9.0),
            wire_area=rng.uniform(3e-4, 9e-4),
            wire_modulus=rng.uniform(0.8e11, 1.6e11), wire_length_1=l1,
            wire_length_2=total - l1, slope_angle=rng.uniform(0.05, 0.45),
            capstan_radius=rng.uniform(1.0, 2.5),
            capstan_inertia=rng.uniform(400.0, 6000.0),
            rolling_friction=rng.uniform(0.002, 0.02),
            car_damping=rng.uniform(0.0, 1500.0),
            wire_damping=rng.uniform(4e3, 3e4), gravity=rng.uniform(9.78, 9.83),
            friction_velocity_scale=rng.uniform(0.005, 0.05),
        )
        v0 = float(rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 5.0))
        try:
            Plant(p, v0)
        except AssertionError:
            continue
        return df.paper(**p), v0


# (seed, drive, law, car): the random plants. Each seed draws a new plant. The default
# run reuses the three compiled drives of the tests above (each new one costs ~7 s of
# compilation); the slow set covers every combination.
RANDOM = [
    (0, "planner", ("const", 0.3), 1),
    (1, "planner", ("cyc", 11.0), 2),
    (3, "capstan", ("const", 0.4), 1),
]
RANDOM_SLOW = [
    pytest.param(seed, mode, law, car, marks=pytest.mark.slow)
    for seed in range(10, 14)
    for mode, car in (("planner", 1), ("planner", 2), ("capstan", 1))
    for law in (("const", 0.3), ("cyc", 10.0))
]


@pytest.mark.parametrize("seed,mode,law,car", RANDOM + RANDOM_SLOW)
def test_random_plant_matches_the_reference(seed, mode, law, car):
    params, v0 = _random_plant(np.random.default_rng(1000 + seed))
    kind, arg = law
    if kind == "const":  # a stop within the run, whatever v0
        arg = max(arg, abs(v0) / 20.0)
    sol, ref = _run(params, v0, mode, kind, arg, car=car)
    _check(_errors(sol, ref), f"random plant {seed} {mode} car {car} {kind}",
           tol=TOL if seed < 10 else TOL_SLOW)
