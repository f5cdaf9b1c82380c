"""vmap over parameter batches, and no retracing on new values."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df


def _batch(params, name, values):
    return params.replace(**{name: jnp.asarray(values)})


@pytest.mark.slow  # 22 s; vmap over parameters is also checked by test_transforms and test_input_validation
def test_vmap_over_parameters_equals_a_python_loop():
    params, v0 = df.paper_case("C")
    loads = [0.0, 75.0, 150.0]
    moduli = [1.0e11, 1.1e11, 1.2e11]
    batch = params.replace(passengers_1=jnp.asarray(loads), wire_modulus=jnp.asarray(moduli))
    axes = df.batch_axes(batch, "passengers_1", "wire_modulus")

    def run(p):
        return df.metrics(df.plan(p, v0, df.Cycloidal(12.0)))

    batched = jax.vmap(run, in_axes=(axes,))(batch)
    for i, (n1, e) in enumerate(zip(loads, moduli, strict=True)):
        single = df.plan(params.replace(passengers_1=n1, wire_modulus=e), v0, df.Cycloidal(12.0))
        for name, value in single.metrics().items():
            np.testing.assert_allclose(float(batched[name][i]), value, rtol=1e-10, atol=1e-12)


@pytest.mark.slow  # 12 s; vmap over speeds and law parameters is also in test_transforms and test_input_validation
def test_vmap_over_initial_speed_and_law_parameters():
    params, _ = df.paper_case("C")
    speeds = jnp.asarray([2.0, 3.0])
    durations = jnp.asarray([10.0, 14.0])

    def run(v0, T):
        return df.metrics(df.simulate(params, v0, df.Cycloidal(T)))["car2_stop_distance"]

    got = jax.vmap(run)(speeds, durations)
    want = [run(float(v), float(T)) for v, T in zip(speeds, durations, strict=True)]
    np.testing.assert_allclose(got, want, rtol=1e-10)
    np.testing.assert_allclose(got, np.asarray(speeds) * np.asarray(durations) / 2, rtol=0.02)


def test_new_parameter_values_do_not_retrace():
    traces = []

    @eqx.filter_jit
    def peak(p, v0):
        traces.append(None)
        return df.metrics(df.plan(p, v0, df.ConstantDeceleration(0.25)))["car2_peak_acceleration"]

    params, v0 = df.paper_case("C")
    a = peak(params, jnp.asarray(v0))
    b = peak(params.replace(car_mass=13_000.0, wire_damping=9_000.0), jnp.asarray(v0))
    c = peak(params.replace(wire_length_1=700.0, wire_length_2=622.0), jnp.asarray(-v0))
    assert len(traces) == 1
    assert float(a) != float(b) != float(c)


def test_library_jit_cache_is_reused_across_calls():
    """df.plan itself compiles once per structure, not once per value."""
    from difffun._engine.simulate import _run  # the compiled core, on purpose

    params, v0 = df.paper_case("C")
    df.plan(params, v0, df.ConstantDeceleration(0.25))
    before = _run._cached._cache_size()
    df.plan(params.replace(car_mass=11_000.0), 2.5, df.ConstantDeceleration(0.3))
    assert _run._cached._cache_size() == before


def test_failed_member_does_not_poison_the_batch():
    params, v0 = df.paper_case("C")
    opts = df.SolverOptions(max_steps=400)
    # a tiny wire damping makes the planner stiff: that member runs out of steps
    batch = params.replace(wire_damping=jnp.asarray([12_000.0, 5.0]))
    axes = df.batch_axes(batch, "wire_damping")
    sols = jax.vmap(lambda p: df.plan(p, v0, df.Cycloidal(12.0), options=opts, throw=False),
                    in_axes=(axes,))(batch)
    ok = np.asarray(sols.ok)
    assert ok.tolist() == [True, False]
    good = df.plan(params, v0, df.Cycloidal(12.0), options=opts)
    np.testing.assert_allclose(sols.car2_position[0], good.car2_position, rtol=1e-10)
