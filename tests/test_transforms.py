"""Every public entry point under jit, grad and vmap, with the plant parameters passed
as arguments and closed over (issue 12, C.8).

Closing over concrete parameters is how users write it (``jax.jit(lambda c:
df.plan(p, v0, law(c)))``); it used to fail in ``plan`` with a
``TracerBoolConversionError``, because a jnp comparison of a concrete value inside an
outer jit is staged into the trace. Each case compares the transformed value with the
eager one, so a transform that silently changed the physics would also fail.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df

P, V0 = df.paper_case("A")
KW = dict(duration=14.0, dt_save=0.05)
PEAK = "car2_peak_acceleration"
# Eager and transformed calls compile different programs (the eager one checks the
# scenario first and runs the solve as its own jit), so rounding differs in the last
# bits and the adaptive controller (rtol = 1e-8) turns that into ~1e-8 relative in an
# acceleration peak (seen: 4.5e-8). 1e-6 still catches any change of the physics.
REL = 1e-6


def _plan(p, c, car=1):
    return df.metrics(df.plan(p, V0, df.Cycloidal(c), car=car, **KW))[PEAK]


def _simulate(p, c):
    return df.metrics(df.simulate(p, V0, df.Cycloidal(c), **KW))[PEAK]


def _torque(p, c):
    # a motor-torque drive: hold the steady torque, scaled by c
    st = df.initial_statics(p, V0)
    torque = st.torque * c

    def fn(t, state, params):
        return torque

    sol = df.simulate(p, V0, fn, duration=2.0, dt_save=0.05)
    return sol.capstan_speed[-1]


ENTRIES = {
    "plan_car1": _plan,
    "plan_car2": lambda p, c: _plan(p, c, car=2),
    "simulate_law": _simulate,
    "simulate_torque": _torque,
}
C0 = {"plan_car1": 12.0, "plan_car2": 12.0, "simulate_law": 12.0,
      "simulate_torque": 1.0}


SLOW = pytest.mark.slow  # the same code path as a default-run case; ~15-40 s each


@pytest.mark.parametrize(
    "entry",
    ["plan_car1", "simulate_torque", pytest.param("plan_car2", marks=SLOW),
     pytest.param("simulate_law", marks=SLOW)],
)
def test_jit_with_parameters_closed_over_and_as_arguments(entry):
    f, c = ENTRIES[entry], C0[entry]
    eager = float(f(P, c))
    closed = float(jax.jit(lambda cc: f(P, cc))(jnp.asarray(c)))
    args = float(jax.jit(f)(P, jnp.asarray(c)))
    assert np.isfinite(eager)
    # same program up to XLA's fusion choices
    assert closed == pytest.approx(eager, rel=REL)
    assert args == pytest.approx(eager, rel=REL)


def test_the_issue_reproducer_jit_plan_free_form_stop_closed_over():
    """The exact call of issue 12, C.8."""
    def f(c):
        return df.metrics(df.plan(P, V0, df.FreeFormStop(c, 18.0)))[PEAK]

    jitted = float(jax.jit(f)(jnp.ones(8)))
    assert jitted == pytest.approx(float(f(jnp.ones(8))), rel=REL)


@SLOW  # 25 s; gradients through plan are checked in the default run by test_gradients
@pytest.mark.parametrize("entry", ["plan_car1", "simulate_law"])
def test_grad_with_parameters_closed_over_and_as_arguments(entry):
    f, c = ENTRIES[entry], C0[entry]
    g_closed = float(jax.jit(jax.grad(lambda cc: f(P, cc)))(jnp.asarray(c)))
    g_p, g_c = jax.jit(jax.grad(f, argnums=(0, 1)))(P, jnp.asarray(c))
    assert float(g_c) == pytest.approx(g_closed, rel=REL)
    h = 1e-4
    fd = (float(f(P, c + h)) - float(f(P, c - h))) / (2 * h)
    assert g_closed == pytest.approx(fd, rel=1e-3)  # adaptive steps: FD ~1e-5 noisy
    assert np.isfinite(float(g_p.wire_damping)) and float(g_p.wire_damping) != 0.0


@pytest.mark.parametrize(
    "entry", ["plan_car1", pytest.param("simulate_law", marks=SLOW)]
)
def test_vmap_with_parameters_closed_over_and_as_arguments(entry):
    f, c = ENTRIES[entry], C0[entry]
    cs = jnp.asarray([c - 1.0, c + 1.0])
    closed = jax.vmap(lambda cc: f(P, cc))(cs)
    batch = P.replace(passengers_1=jnp.asarray([0.0, 150.0]))
    over_p = jax.vmap(f, in_axes=(df.batch_axes(batch, "passengers_1"), None))(
        batch, jnp.asarray(c)
    )
    for i, ci in enumerate([c - 1.0, c + 1.0]):
        assert float(closed[i]) == pytest.approx(float(f(P, ci)), rel=REL)
    for i, n in enumerate([0.0, 150.0]):
        assert float(over_p[i]) == pytest.approx(
            float(f(P.replace(passengers_1=n), c)), rel=REL
        )


@SLOW
def test_statics_and_power_balance_under_jit_closed_over():
    st = jax.jit(lambda v: df.initial_statics(P, v))(jnp.asarray(V0))
    eager = df.initial_statics(P, V0)
    assert float(st.tension1) == pytest.approx(float(eager.tension1), rel=1e-12)
    sol = df.simulate(P, V0, df.Cycloidal(12.0), audit=True, **KW)
    pb = jax.jit(lambda s: df.power_balance(s))(sol)
    pb_eager = df.power_balance(sol)
    for k in pb_eager:
        np.testing.assert_allclose(np.asarray(pb[k]), np.asarray(pb_eager[k]),
                                   rtol=1e-9, atol=1e-6)
