"""The stopping laws: exact kinematics, exact stops, symmetry, gradients, references.

Every law is checked for: speed = d/dt position, acceleration = d/dt speed and
jerk = d/dt acceleration (forward-mode autodiff in t at random times off the
breakpoints), rest exactly at and after ``end_time``, oddness in v0, the gradient of a
stop functional against central differences, and the TOML round trip. The S-curve is
compared with Ruckig, and the varying-frequency shaper with a fixed-frequency one in a
simulation.
"""

import json
import math
import tomllib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
# A test dependency (pyproject's test extra): imported plainly so that a missing ruckig
# fails the run instead of silently skipping the three reference tests.
import ruckig
from scipy.integrate import quad

import difffun as df
from difffun import (
    FourierDeceleration,
    FreeFormDeceleration,
    InputShaped,
    Polynomial345,
    Polynomial4567,
    SCurve,
)

PARAMS_A, V0_A = df.paper_case("A")  # wire 2 shortens from 39 m to 21 m in the stop


def _laws():
    base = df.ConstantDeceleration(0.25)
    return {
        "poly345": Polynomial345(12.0),
        "poly4567": Polynomial4567(10.0),
        "scurve_plateau": SCurve(0.25, 0.1),  # |v0| >= a²/j: a_max is reached
        "scurve_triangle": SCurve(0.5, 0.05),  # |v0| < a²/j = 5 m/s
        "free_form": FreeFormDeceleration([0.3, -1.0, 2.0, 0.5, -0.2], 11.0),
        "free_form_stop": df.FreeFormStop([0.3, -1.0, 2.0, 0.5, -0.2], 17.0),
        "fourier": FourierDeceleration([[1.0, 0.3], [0.4, -0.2], [-0.1, 0.05]], 12.0),
        "shaped_zvd_varying": InputShaped.for_span(base, PARAMS_A, 2, "ZVD"),
        "shaped_ei_fixed": InputShaped.for_span(
            df.Cycloidal(10.0), PARAMS_A, 2, "EI", vary=False, tolerance=0.1
        ),
    }


LAWS = _laws()
# A shaped S-curve on wire 1 (direction -1, a base with four breakpoints): the same
# checks, in the slow run only, since each shaped law costs a few compilations.
SLOW_LAWS = {
    "shaped_zv_scurve_span1": InputShaped.for_span(
        SCurve(0.3, 0.2), df.paper_case("B")[0], 1, "ZV"
    ),
}
ALL_LAWS = {**LAWS, **SLOW_LAWS}
NAMES = [*LAWS, *(pytest.param(k, marks=pytest.mark.slow) for k in SLOW_LAWS)]
ODD = [
    k
    for k, law in LAWS.items()
    if not isinstance(law, InputShaped) or float(law.direction) == 0.0
]
SPEEDS = (3.0, -2.5)


# Compiled once per law structure: v0 is always an array and time grids have one length.
N_T = 256


@eqx.filter_jit
def _eval_jit(law, t, v0):
    """Kinematics at each t, and d/dt of (position, speed, acceleration) by jvp."""

    def one(tt):
        def f(s):
            return jnp.stack(law.kinematics(s, v0))

        value, tangent = jax.jvp(f, (tt,), (jnp.ones_like(tt),))
        return value, tangent[:3]

    return jax.vmap(one)(t)


def _eval(law, t, v0):
    """(kinematics, jvp derivatives) at the times t (at most N_T), as NumPy arrays.

    The times are padded to one length, so each law compiles once."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    n = t.shape[0]
    padded = jnp.asarray(np.concatenate([t, np.zeros(N_T - n)]))
    value, tangent = _eval_jit(law, padded, jnp.asarray(v0, dtype=float))
    value, tangent = np.asarray(value)[:n], np.asarray(tangent)[:n]
    return df.Kinematics(*value.T), tangent


def _kin(law, t, v0):
    return _eval(law, t, v0)[0]


_shaping_jit = eqx.filter_jit(lambda law, v0: law._shaping(v0))


@eqx.filter_jit
def _meta_jit(law, v0):
    return law.end_time(v0), law.breakpoints(v0), law.travel(v0)


def _meta(law, v0):
    """(end_time, breakpoints, travel) as NumPy values."""
    end, breaks, travel = _meta_jit(law, jnp.asarray(v0, dtype=float))
    return float(end), np.asarray(breaks), float(travel)


def _random_times(law, v0, n=N_T, seed=0):
    """n random times in (−1 s, end + 2 s), at least 1e-6 s from every breakpoint."""
    rng = np.random.default_rng(seed)
    end, breaks, _ = _meta(law, v0)
    breaks = np.concatenate([breaks, [0.0, end]])
    t = rng.uniform(-1.0, end + 2.0, n)
    while True:
        near = np.min(np.abs(t[:, None] - breaks[None, :]), axis=1) <= 1e-6
        if not near.any():
            return jnp.asarray(t)
        t[near] = rng.uniform(-1.0, end + 2.0, near.sum())


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("v0", SPEEDS)
def test_kinematics_are_exact_derivatives(name, v0):
    law = ALL_LAWS[name]
    t = _random_times(law, v0)
    k, jvp = _eval(law, t, v0)
    closed = np.stack([k.speed, k.acceleration, k.jerk], axis=1)
    # Scales: |v0| for speed, the peak acceleration and jerk over the samples.
    scale = np.maximum(np.max(np.abs(closed), axis=0), abs(v0) * 1e-3)
    err = np.max(np.abs(jvp - closed), axis=0) / scale
    assert np.all(err < 1e-9), (name, err)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("v0", SPEEDS)
def test_stops_exactly_and_stays_at_rest(name, v0):
    law = ALL_LAWS[name]
    end, _, travel = _meta(law, v0)
    k = _kin(law, [end, end + 1e-3, end + 1.0, end + 50.0], v0)
    assert np.all(np.asarray(k.speed) == 0.0)
    assert np.all(np.asarray(k.acceleration) == 0.0)
    assert np.all(np.asarray(k.jerk) == 0.0)
    x = np.asarray(k.position)
    assert np.all(x == x[0])
    assert travel == pytest.approx(x[0], rel=1e-14)
    assert np.sign(x[0]) == np.sign(v0)
    # Continuity into the stop: the speed just before the end is ~0 already.
    before = _kin(law, [end - 1e-7], v0)
    assert abs(float(before.speed[0])) < 1e-6 * abs(v0)
    assert abs(float(before.position[0]) - x[0]) < 1e-6
    # and the start is steady motion at v0.
    k0 = _kin(law, [0.0, -0.5], v0)
    assert np.allclose(np.asarray(k0.speed), v0, rtol=0, atol=1e-12)
    assert np.allclose(np.asarray(k0.position), [0.0, -0.5 * v0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_breakpoints_are_sorted_and_span_the_stop(name):
    law = ALL_LAWS[name]
    for v0 in SPEEDS:
        end, b, _ = _meta(law, v0)
        assert b.ndim == 1 and np.all(np.diff(b) >= 0)
        assert b[0] == 0.0
        assert b[-1] == pytest.approx(end, abs=1e-12)


@pytest.mark.parametrize("name", ODD)
def test_odd_in_initial_speed(name):
    law = ALL_LAWS[name]
    v0 = 2.7
    assert _meta(law, v0)[0] == _meta(law, -v0)[0]
    t = _random_times(law, v0, seed=1)
    plus, minus = _kin(law, t, v0), _kin(law, t, -v0)
    for a, b in zip(plus, minus, strict=True):
        np.testing.assert_allclose(
            np.asarray(b), -np.asarray(a), rtol=1e-13, atol=1e-15
        )


def test_varying_shaper_has_the_mirror_symmetry_instead():
    """The span shortens at −v0 and lengthens at +v0: the law at −v0 with the opposite
    direction is the negative, and the law itself is (deliberately) not odd."""
    law = LAWS["shaped_zvd_varying"]
    mirror = eqx.tree_at(lambda m: m.direction, law, -law.direction)
    v0 = 3.0
    t = _random_times(law, v0, seed=2)
    plus, minus = _kin(law, t, v0), _kin(mirror, t, -v0)
    for a, b in zip(plus, minus, strict=True):
        np.testing.assert_allclose(
            np.asarray(b), -np.asarray(a), rtol=1e-12, atol=1e-14
        )
    assert _meta(law, v0)[0] != pytest.approx(_meta(law, -v0)[0], abs=1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_at_rest_when_v0_is_zero(name):
    law = ALL_LAWS[name]
    k = _kin(law, np.linspace(-1.0, 20.0, N_T), 0.0)
    for field in k:
        assert np.all(np.asarray(field) == 0.0)


# -- gradients ---------------------------------------------------------------------

# Times through the stop, and one long after it: its position is the stop distance.
_GRAD_T = jnp.asarray(np.append(np.random.default_rng(3).uniform(0.0, 13.0, 24), 60.0))


def _stop_functional(law, v0):
    """Stop distance plus mean position and speed over fixed times (m)."""
    k = law.kinematics(_GRAD_T, v0)
    return k.position[-1] + jnp.mean(k.position) + 10.0 * jnp.mean(k.speed)


_value_and_grad = eqx.filter_jit(eqx.filter_value_and_grad(_stop_functional))


@pytest.mark.parametrize("name", NAMES)
def test_gradient_matches_central_differences(name):
    law, v0 = ALL_LAWS[name], jnp.asarray(2.8)
    _, grad = _value_and_grad(law, v0)
    leaves, _ = jax.tree_util.tree_flatten_with_path(eqx.filter(law, eqx.is_array))
    grads = jax.tree_util.tree_leaves(eqx.filter(grad, eqx.is_array))
    labels, sensitive = set(), set()
    for (path, leaf), g in zip(leaves, grads, strict=True):
        label = jax.tree_util.keystr(path)
        if label.endswith("direction"):
            continue  # a sign, not a tunable parameter
        labels.add(label)
        flat, g = np.asarray(leaf, dtype=float).ravel(), np.asarray(g).ravel()
        for i in range(flat.size):
            scale = max(abs(flat[i]), 1.0)  # compare d f / d log(x): unit-free
            h = 1e-6 * scale

            def shifted(dx, path=path, i=i, leaf=leaf):
                new = np.asarray(leaf, dtype=float).copy().ravel()
                new[i] += dx
                where = lambda m, path=path: _at(m, path)  # noqa: E731
                moved = eqx.tree_at(
                    where, law, jnp.asarray(new.reshape(np.shape(leaf)))
                )
                return float(_value_and_grad(moved, v0)[0])

            fd = (shifted(h) - shifted(-h)) / (2 * h)
            assert g[i] * scale == pytest.approx(fd * scale, rel=1e-5, abs=1e-7), (
                label,
                i,
            )
            if abs(fd) * scale > 1e-6:
                sensitive.add(label)
    # Every parameter matters, except those that provably do not here.
    assert sensitive == labels - INSENSITIVE.get(name, set())


# Parameters with no effect on the functional: a_max is never reached in the
# triangular S-curve; ZV and ZVD shapers do not use the EI tolerance.
INSENSITIVE = {
    "scurve_triangle": {".max_deceleration"},
    "shaped_zvd_varying": {".tolerance"},
    "shaped_zv_scurve_span1": {".tolerance"},
}


def _at(tree, path):
    for key in path:
        tree = getattr(tree, key.name)
    return tree


# -- the S-curve against Ruckig -------------------------------------------------------

RUCKIG_CASES = [
    (3.0, 0.25, 0.1),  # plateau
    (-3.0, 0.25, 0.1),
    (3.0, 0.5, 0.05),  # triangle
    (-1.2, 0.8, 0.3),  # triangle
    (5.0, 1.0, 2.0),  # plateau, short ramps
    (0.4, 0.3, 0.9),  # plateau: 0.4 > 0.09/0.9
    (2.0, 0.7, 0.245),  # exactly at the switch, v0 = a²/j
]


def _ruckig(v0, a_max, j_max):
    inp = ruckig.InputParameter(1)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position = [0.0]
    inp.current_velocity = [v0]
    inp.current_acceleration = [0.0]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [abs(v0) + 1.0]
    inp.max_acceleration = [a_max]
    inp.max_jerk = [j_max]
    traj = ruckig.Trajectory(1)
    result = ruckig.Ruckig(1).calculate(inp, traj)
    assert result in (ruckig.Result.Working, ruckig.Result.Finished)
    return traj


@pytest.mark.parametrize("v0,a_max,j_max", RUCKIG_CASES)
def test_scurve_matches_ruckig(v0, a_max, j_max):
    traj = _ruckig(v0, a_max, j_max)
    law = SCurve(a_max, j_max)
    end = _meta(law, v0)[0]
    assert abs(end - traj.duration) < 1e-6
    ts = np.linspace(0.0, traj.duration + 1.0, N_T)
    k = _kin(law, ts, v0)
    ref = np.array([[c[0] for c in traj.at_time(float(t))] for t in ts])
    np.testing.assert_allclose(np.asarray(k.position), ref[:, 0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(k.speed), ref[:, 1], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(k.acceleration), ref[:, 2], rtol=0, atol=1e-6)


def test_scurve_duration_matches_ruckig_on_random_limits():
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(60):
        v0, a_max, j_max = (
            rng.uniform(-6, 6),
            rng.uniform(0.05, 2),
            rng.uniform(0.02, 3),
        )
        traj = _ruckig(v0, a_max, j_max)
        worst = max(worst, abs(_meta(SCurve(a_max, j_max), v0)[0] - traj.duration))
    print("max |T - T_ruckig| =", worst)
    assert worst < 1e-6


@pytest.mark.parametrize("v0,a_max,j_max", RUCKIG_CASES)
def test_scurve_respects_its_limits(v0, a_max, j_max):
    law = SCurve(a_max, j_max)
    t = _random_times(law, v0, seed=4)
    k = _kin(law, t, v0)
    assert np.max(np.abs(np.asarray(k.acceleration))) <= a_max * (1 + 1e-12)
    assert np.max(np.abs(np.asarray(k.jerk))) <= j_max * (1 + 1e-12)


# -- the other closed forms ----------------------------------------------------------


def test_polynomial_closed_forms():
    for law, peak in ((Polynomial345(12.0), 15 / 8), (Polynomial4567(12.0), 35 / 16)):
        assert _meta(law, 3.0)[2] == pytest.approx(18.0, rel=1e-14)
        k = _kin(law, [6.0], 3.0)
        assert float(k.acceleration[0]) == pytest.approx(-peak * 3.0 / 12.0, rel=1e-14)
        assert float(k.jerk[0]) == pytest.approx(0.0, abs=1e-14)
        ends = _kin(law, [1e-12, 12.0 - 1e-12], 3.0)
        assert np.allclose(np.asarray(ends.jerk), 0.0, atol=1e-9)  # smooth at both ends


def test_fourier_closed_forms():
    cyc = FourierDeceleration([[1.0, 0.0]], 12.0)
    t = np.linspace(0.0, 13.0, 53)
    a, b = _kin(cyc, t, 3.0), _kin(df.Cycloidal(12.0), t, 3.0)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=1e-12)
    law = LAWS["fourier"]
    c = np.asarray(law.coefficients)
    expected = (
        3.0
        * 12.0
        * (0.5 - np.sum(c[:, 1] / (2 * np.pi * np.arange(1, 4))) / c[:, 0].sum())
    )
    assert _meta(law, 3.0)[2] == pytest.approx(expected, rel=1e-13)
    ends = _kin(law, [0.0, 12.0 - 1e-12], 3.0)
    assert np.allclose(np.asarray(ends.acceleration), 0.0, atol=1e-10)


def test_free_form_is_a_monotone_stop_with_exact_distance():
    law = LAWS["free_form"]
    k = _kin(law, np.linspace(0.0, 11.0, N_T), 3.0)
    assert np.all(np.asarray(k.acceleration) <= 0.0)
    assert np.all(np.diff(np.asarray(k.speed)) <= 1e-15)
    # Stop distance by an independent adaptive quadrature of the speed.
    ref, _ = quad(
        lambda s: float(_kin(law, [s], 3.0).speed[0]),
        0.0,
        11.0,
        points=_meta(law, 3.0)[1][1:-1],
        epsabs=1e-12,
        limit=200,
    )
    assert _meta(law, 3.0)[2] == pytest.approx(ref, rel=1e-10)
    ends = _kin(law, [1e-9, 11.0 - 1e-9], 3.0)
    assert np.allclose(np.asarray(ends.acceleration), 0.0, atol=1e-12)
    assert np.allclose(np.asarray(ends.jerk), 0.0, atol=1e-8)


# -- the input shaper ----------------------------------------------------------------


def test_shaper_impulses_follow_the_phase():
    """Start delay: ∫₀^c ω_d(l(t)) dt = θ by scipy quadrature; end delay θ/ω_d(l_end);
    weights sum to 1; the fixed shaper is the classical one."""
    base = df.ConstantDeceleration(0.25)
    law = InputShaped.for_span(base, PARAMS_A, 2, "ZVD")
    v0 = V0_A
    amps, start, stretch, t_base, _ = (
        np.asarray(x) for x in _shaping_jit(law, jnp.asarray(v0))
    )
    assert amps.sum() == pytest.approx(1.0, abs=1e-15)
    p = PARAMS_A
    ea = float(p.wire_modulus * p.wire_area)
    m0 = float(p.car_mass + p.passengers_2 * p.passenger_mass)
    rho = float(p.wire_mass_per_length)
    c = float(p.wire_damping + p.car_damping)

    def omega_zeta(length):
        k, m = ea / length, m0 + rho * length / 2
        zeta = c / (2 * math.sqrt(k * m))
        return math.sqrt(k / m) * math.sqrt(1 - zeta**2), zeta

    def length(t):
        return float(p.wire_length_2) + float(base.kinematics(t, v0).position)

    for theta, ck in zip((0.0, np.pi, 2 * np.pi), start, strict=True):
        phase, _ = quad(lambda t: omega_zeta(length(t))[0], 0.0, ck, epsabs=1e-13)
        assert phase == pytest.approx(theta, abs=1e-10)
    w_end, z_end = omega_zeta(length(float(t_base)))
    d_end = start + stretch * t_base - t_base
    np.testing.assert_allclose(
        d_end, np.array([0.0, np.pi, 2 * np.pi]) / w_end, rtol=1e-12
    )
    K = math.exp(-z_end * math.pi / math.sqrt(1 - z_end**2))
    np.testing.assert_allclose(
        amps, np.array([1, 2 * K, K * K]) / (1 + K) ** 2, rtol=1e-12
    )
    # The span shortens (39 m -> 21 m), so the half-period falls along the stop.
    assert d_end[1] < 0.8 * start[1]
    # The fixed-frequency shaper: one frequency, no stretch.
    fixed = InputShaped.for_span(base, PARAMS_A, 2, "ZVD", vary=False)
    amps0, start0, stretch0, _, _ = (
        np.asarray(x) for x in _shaping_jit(fixed, jnp.asarray(v0))
    )
    w0, z0 = omega_zeta(float(p.wire_length_2))
    np.testing.assert_allclose(
        start0, np.array([0.0, np.pi, 2 * np.pi]) / w0, rtol=1e-12
    )
    np.testing.assert_allclose(stretch0, 1.0, rtol=0, atol=1e-15)
    assert _meta(fixed, v0)[0] == pytest.approx(12.0 + 2 * np.pi / w0, rel=1e-12)


def test_ei_amplitudes():
    law = InputShaped(
        df.Cycloidal(10.0),
        "EI",
        stiffness_length=1e8,
        length=100.0,
        mass=1e4,
        tolerance=0.05,
    )
    amps = np.asarray(_shaping_jit(law, jnp.asarray(2.0))[0])
    np.testing.assert_allclose(amps, [0.2625, 0.475, 0.2625], rtol=1e-14)


@pytest.mark.slow  # 15 s; the shaper impulse amplitudes and times stay in the default run
def test_varying_shaper_leaves_less_residual_oscillation():
    """Case A, capstan-driven, 30 s: wire 2 shortens from 39 m to 21 m during the stop.

    The shaper tuned to the span as it changes leaves less residual oscillation of car 2
    than the same shaper at the frequency of t = 0. With the paper's rolling friction
    (whose stick at the stop excites the car by itself) and without it.
    """
    base = df.ConstantDeceleration(0.25)
    out = {}
    for label, params in (
        ("paper", PARAMS_A),
        ("no friction", PARAMS_A.replace(rolling_friction=0.0)),
    ):
        for vary in (False, True):
            law = InputShaped.for_span(base, params, 2, "ZVD", vary=vary)
            sol = df.simulate(params, V0_A, law, duration=30.0)
            out[label, vary] = sol.metrics()["car2_residual_amplitude"]
    print(out)
    assert out["paper", True] < 0.8 * out["paper", False]
    assert out["no friction", True] < 0.01 * out["no friction", False]


@pytest.mark.slow
@pytest.mark.parametrize("shaper", ["ZV", "ZVD", "EI"])
@pytest.mark.parametrize("case,span", [("A", 2), ("B", 1)])
def test_varying_shaper_beats_fixed_and_unshaped(shaper, case, span):
    params, v0 = df.paper_case(case)
    base = df.ConstantDeceleration(0.25)
    key = f"car{span}_residual_amplitude"
    unshaped = df.simulate(params, v0, base, duration=30.0).metrics()[key]
    res = {}
    for vary in (False, True):
        law = InputShaped.for_span(base, params, span, shaper, vary=vary)
        res[vary] = df.simulate(params, v0, law, duration=30.0).metrics()[key]
    print(case, shaper, unshaped, res)
    assert res[True] < res[False] < unshaped


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_every_law_runs_in_the_planner_and_the_simulation(name):
    law = ALL_LAWS[name]
    params, v0 = df.paper_case("A")
    for sol in (
        df.plan(params, v0, law, duration=20.0),
        df.simulate(params, v0, law, duration=20.0),
    ):
        assert sol.ok
        assert abs(float(sol.car1_speed[-1])) < 0.05


# -- TOML ---------------------------------------------------------------------------


def _toml(value) -> str:
    """A minimal TOML writer for law tables: numbers, strings, arrays, inline tables."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def _all_kinds():
    laws = dict(LAWS)
    laws["constant"] = df.ConstantDeceleration(0.3)
    laws["cycloidal"] = df.Cycloidal(9.0)
    laws["free_form_stop"] = df.FreeFormStop(jnp.array([0.4, -0.3, 1.2, 0.0]), 17.5)
    laws["shaped_twice"] = InputShaped.for_span(
        LAWS["shaped_zvd_varying"], PARAMS_A, 1, "EI", tolerance=0.07
    )
    laws["shaped_fourier_explicit"] = InputShaped(
        LAWS["fourier"],
        "ZV",
        stiffness_length=7e7,
        length=500.0,
        mass=1.5e4,
        mass_per_length=3.0,
        damping=1e4,
        direction=-1,
    )
    return laws


@pytest.mark.parametrize("name", _all_kinds())
def test_toml_round_trip(name):
    law = _all_kinds()[name]
    table = df.law_to_table(law, "capstan")
    back, on = df.law_from_table(table)
    assert on == "capstan"
    assert bool(eqx.tree_equal(back, law))
    # and through TOML text, as a scenario file.
    text = "[law]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in table.items())
    sc = df.parse_scenario(tomllib.loads(text))
    assert bool(eqx.tree_equal(sc.law, law)) and sc.on == "capstan"


def test_every_kind_has_a_toml_form():
    kinds = {df.law_to_table(law, "car1")["kind"] for law in _all_kinds().values()}
    assert kinds == set(df.LAW_KINDS)


def test_toml_defaults_for_every_kind():
    for kind, (cls, _) in df.LAW_KINDS.items():
        table = {"kind": kind}
        if kind == "input_shaped":
            table["span"] = 2
        law, on = df.law_from_table(table, params=PARAMS_A)
        assert type(law) is cls and on == "car1"
        if kind == "input_shaped":
            assert law.shaper == "ZV" and float(law.tolerance) == 0.05
            assert type(law.base) is df.ConstantDeceleration
        else:
            assert _meta(law, 3.0)[2] > 0


SPAN_TOML = """
case = "A"
[law]
kind = "input_shaped"
on = "capstan"
base = {kind = "s_curve", max_deceleration = 0.3, max_jerk = 0.2}
shaper = "ZVD"
span = 2
"""


def test_toml_span_is_resolved_with_the_scenario_params():
    sc = df.parse_scenario(tomllib.loads(SPAN_TOML))
    expected = InputShaped.for_span(SCurve(0.3, 0.2), sc.params, 2, "ZVD")
    assert bool(eqx.tree_equal(sc.law, expected))
    fixed = df.parse_scenario(tomllib.loads(SPAN_TOML + "vary = false\n"))
    assert float(fixed.law.direction) == 0.0


BAD_LAW_TABLES = [
    ({"kind": "input_shaped", "span": 2}, "needs the scenario's params"),
    ({"kind": "input_shaped", "span": 3}, "span must be 1 or 2"),
    (
        {"kind": "input_shaped", "span": 2, "length": 40.0},
        "either span or the explicit",
    ),
    (
        {"kind": "input_shaped", "length": 40.0},
        "needs span = 1 or 2, or stiffness_length",
    ),
    ({"kind": "input_shaped", "shaper": "ZVDD", "span": 2}, "shaper must be"),
    ({"kind": "input_shaped", "base": 3, "span": 2}, "base must be an inline table"),
    (
        {
            "kind": "input_shaped",
            "base": {"kind": "cycloidal", "on": "car2"},
            "span": 2,
        },
        "takes no 'on'",
    ),
    (
        {
            "kind": "input_shaped",
            "base": {"kind": "cycloidal", "duration": -1.0},
            "span": 2,
        },
        r"\[law.base\] duration must be > 0 s",
    ),
    (
        {"kind": "input_shaped", "span": 2, "tolerance": 1.5},
        r"tolerance must be in \[0, 1\)",
    ),
    (
        {
            "kind": "input_shaped",
            "stiffness_length": 1e8,
            "length": 40.0,
            "mass": 1e4,
            "direction": 2,
        },
        "direction must be -1, 0 or 1",
    ),
    (
        {"kind": "free_form", "coefficients": 3.0},
        "coefficients must be an array of numbers",
    ),
    ({"kind": "free_form", "coefficients": []}, "coefficients must be an array"),
    (
        {"kind": "fourier", "coefficients": [1.0, 0.0]},
        "array of \\[cosine, sine\\] pairs",
    ),
    ({"kind": "fourier", "coefficients": [[-1.0, 0.0]]}, "must sum to > 0"),
    ({"kind": "s_curve", "max_jerk": 0.0}, r"max_jerk must be > 0 m/s\^3"),
    ({"kind": "polynomial_345", "duraton": 3.0}, "unknown key 'duraton'"),
]


@pytest.mark.parametrize("table,msg", BAD_LAW_TABLES)
def test_bad_law_tables(table, msg):
    params = None if "needs the scenario" in msg else PARAMS_A
    with pytest.raises(df.DifffunInputError, match=msg):
        df.law_from_table(table, params=params)


def test_constructor_errors():
    with pytest.raises(df.DifffunInputError, match="1-D array of N >= 1"):
        FreeFormDeceleration(jnp.zeros((2, 2)), 10.0)
    with pytest.raises(df.DifffunInputError, match=r"shape \(N, 2\)"):
        FourierDeceleration([1.0, 0.0], 10.0)
    with pytest.raises(df.DifffunInputError, match="shaper='ZVDD' is unknown"):
        InputShaped(
            df.Cycloidal(10.0), "ZVDD", stiffness_length=1e8, length=40.0, mass=1e4
        )
    with pytest.raises(df.DifffunInputError, match="direction must be -1"):
        InputShaped(
            df.Cycloidal(10.0),
            "ZV",
            stiffness_length=1e8,
            length=40.0,
            mass=1e4,
            direction=0.5,
        )
    with pytest.raises(df.DifffunInputError, match="span must be 1 or 2"):
        InputShaped.for_span(df.Cycloidal(10.0), PARAMS_A, 3)
    with pytest.raises(df.DifffunInputError, match="must sum to > 0"):
        FourierDeceleration([[-1.0, 0.0]], 10.0).end_time(3.0)
    short = InputShaped(
        df.ConstantDeceleration(0.25),
        "ZV",
        stiffness_length=1e8,
        length=10.0,
        mass=1e4,
        direction=-1,
    )
    with pytest.raises(df.DifffunInputError, match="free length"):
        short.end_time(3.0)  # wire would be 10 - 18 m long at the stop


def test_free_form_stop_covers_its_distance_in_both_directions():
    law = df.FreeFormStop(jnp.array([0.3, -1.0, 2.0, 0.5, -0.2]), 17.0)
    for v0 in (3.0, -2.0):
        assert float(law.travel(v0)) == pytest.approx(17.0 * np.sign(v0), rel=1e-12)
        assert float(law.kinematics(law.end_time(v0), v0).speed) == 0.0


class _UnsortedBreaks(df.ConstantDeceleration):
    """A user's law whose breakpoints() breaks the contract (not ascending)."""

    def breakpoints(self, v0):
        return super().breakpoints(v0)[::-1]


def test_a_law_with_unsorted_breakpoints_is_refused_before_the_run():
    # simulate saves the state at the breakpoints without sorting them (a sort is
    # not folded into a constant and slowed the forward-mode gradient by ~30%), so
    # the eager path checks the law's contract before its callback-free run.
    params, v0 = df.paper_case("A")
    with pytest.raises(df.DifffunInputError, match=r"breakpoints\(v0\) must be times "
                       r"in ascending order \(s\).*sort them"):
        df.simulate(params, v0, _UnsortedBreaks(0.25))
    # every built-in law keeps it (test_breakpoints_are_sorted_and_span_the_stop),
    # and the run of a sorted law is unchanged
    sol = df.simulate(params, v0, df.ConstantDeceleration(0.25))
    assert bool(sol.ok)
    # under jit the same law is refused at run time by diffrax's check of its save grid
    run = jax.jit(lambda p: df.simulate(p, v0, _UnsortedBreaks(0.25)).car2_position)
    with pytest.raises(Exception, match="saveat.ts must be increasing"):
        jax.block_until_ready(run(params))
