"""Event-exact stick–slip friction (issue 14.4): phases, events, gradients, refusals."""

import dataclasses

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df
from difffun import model

LAW = df.Cycloidal(duration=12.0)


@pytest.fixture(scope="module")
def case_a():
    params, v0 = df.paper_case("A", friction_model="stick_slip")
    return params, v0, df.simulate(params, v0, LAW, duration=16.0, audit=True)


def _forces(sol):
    """Every non-friction force and the normal force of each car at the samples."""
    p = sol.params
    st = model.initial_statics(p, sol.initial_speed)
    R = p.capstan_radius
    f1, f2, n1, n2, _, _ = model.car_forces(
        p, st, sol.capstan_angle * R, sol.capstan_speed * R, sol.car1_position,
        sol.car1_speed, sol.car2_position, sol.car2_speed,
    )
    return (np.asarray(f1), np.asarray(n1)), (np.asarray(f2), np.asarray(n2))


def _check_the_friction_law(sol, cars=(1, 2)):
    """At every sample: a moving car feels −μN·sign(v) (friction opposes the motion,
    so no stop was missed), a car at rest is held inside the band |f| ≤ μ_s·N (no
    breakaway was missed)."""
    p = sol.params
    masses = model.car_masses(p, sol.car1_position, sol.car2_position)
    mu, mus = float(p.rolling_friction), float(p.static_friction_coefficient)
    for car in cars:
        f, normal = _forces(sol)[car - 1]
        v = np.asarray(getattr(sol, f"car{car}_speed"))
        a = np.asarray(getattr(sol, f"car{car}_acceleration"))
        friction = np.asarray(masses[car - 1]) * a - f
        moving = v != 0
        np.testing.assert_allclose(friction[moving], -mu * normal[moving] * np.sign(
            v[moving]), rtol=1e-9, atol=1e-9)
        assert np.all(np.abs(f[~moving]) <= mus * normal[~moving] * (1 + 1e-12))


def test_cars_stick_at_zero_speed_and_stiction_holds_them(case_a):
    params, v0, sol = case_a
    assert bool(sol.ok)
    ev = sol.friction_events
    n = int(ev.count)
    assert n >= 2  # both cars stick at the end of this stop
    times = np.asarray(ev.time)
    assert np.all(np.diff(times[:n]) > 0) and np.all(np.isinf(times[n:]))
    phases = np.asarray(ev.phase[:n])
    assert np.all(phases[-1] == 0.0)  # both stuck at the end
    t = np.asarray(sol.t)
    mus = float(params.static_friction_coefficient)
    for car, (f, normal) in zip((1, 2), _forces(sol), strict=True):
        v = np.asarray(getattr(sol, f"car{car}_speed"))
        a = np.asarray(getattr(sol, f"car{car}_acceleration"))
        k = int(np.argmax(phases[:, car - 1] == 0.0))  # its (first) stick
        te = times[k]
        stuck = (t >= te) & (t < (times[k + 1] if k + 1 < n else np.inf))
        if k + 1 < n and phases[k + 1, car - 1] != 0.0:
            stuck &= t < times[k + 1]
        # Stuck: exactly at rest, not accelerating, and held inside the band.
        assert np.all(v[stuck] == 0.0) and np.all(a[stuck] == 0.0)
        assert np.all(np.abs(f[stuck]) <= mus * normal[stuck] * (1 + 1e-12))
        # Before it stuck it slid with the sign of v0, its speed going to zero at te
        # (the event is the root: the speed 10 ms before is a few mm/s at most).
        before = (t < te) & (t > te - 0.02)
        assert np.all(np.sign(v[before]) == np.sign(v0))
        assert np.all(np.abs(v[before]) < 0.02 * 0.6)  # |a| < 0.6 m/s^2
    _check_the_friction_law(sol)
    # The friction steps at every stick: the largest step is reported.
    jumps = np.abs(np.asarray(ev.acceleration_jump[:n]))
    assert float(ev.largest_jump()) == pytest.approx(jumps.max())
    assert 0.0 < jumps.max() <= float(params.rolling_friction * params.gravity) * 1.01


def test_power_balance_closes_across_the_events(case_a):
    _, _, sol = case_a
    balance = df.power_balance(sol)
    assert float(balance["relative_residual"]) < 1e-8
    # A stuck car dissipates nothing; the friction's work only grows.
    assert np.all(np.diff(np.asarray(sol.energy["friction"])) >= -1e-9)


def test_default_tanh_is_unchanged_and_stick_slip_stops_the_ringing(case_a):
    params, v0, sol = case_a
    smooth = df.simulate(params.replace(friction_model="tanh"), v0, LAW, duration=16.0)
    assert df.paper().friction_model == "tanh"
    # Same run until the cars reach standstill, then no residual oscillation.
    t = np.asarray(sol.t)
    early = t < float(sol.friction_events.time[0]) - 0.5
    np.testing.assert_allclose(
        np.asarray(sol.car1_position)[early], np.asarray(smooth.car1_position)[early],
        atol=1e-4,
    )
    m_ss, m_tanh = sol.metrics(), smooth.metrics()
    assert m_ss["car1_residual_amplitude"] < 1e-3 * m_tanh["car1_residual_amplitude"]


def test_gradients_flow_through_the_event_times():
    params, v0 = df.paper_case("A", friction_model="stick_slip")
    options = df.SolverOptions(adjoint=diffrax.ForwardMode())

    def outputs(duration, car_damping):
        p = params.replace(car_damping=car_damping)
        sol = df.simulate(
            p, v0, df.Cycloidal(duration=duration), duration=14.0, options=options,
            throw=False,
        )
        return jnp.stack([
            sol.car1_position[-1], sol.car2_position[-1], sol.friction_events.time[0]
        ])

    # One compiled program gives the value (for the differences) and the derivative
    # along any direction (forward mode through the events).
    value_and_tangent = jax.jit(lambda x, dx: jax.jvp(outputs, tuple(x), tuple(dx)))
    x = jnp.array([12.0, 500.0])
    for i, h in enumerate((1e-3, 0.1)):
        e = jnp.zeros(2).at[i].set(1.0)
        _, tangent = value_and_tangent(x, e)
        up, _ = value_and_tangent(x + h * e, e)
        dn, _ = value_and_tangent(x - h * e, e)
        fd = (np.asarray(up) - np.asarray(dn)) / (2 * h)
        # The stop position moves with the stick time: a jump term a model without
        # the event's derivative would miss entirely.
        assert np.all(np.abs(fd) > 0)
        np.testing.assert_allclose(np.asarray(tangent), fd, rtol=1e-4)


def test_planner_keeps_the_imposed_car_on_its_law_and_events_the_other():
    params, v0 = df.paper_case("A", friction_model="stick_slip", static_friction=0.015)
    law = df.Polynomial4567(duration=12.0)
    sol = df.plan(params, v0, law, duration=16.0)
    smooth = df.plan(params.replace(friction_model="tanh"), v0, law, duration=16.0)
    n = int(sol.friction_events.count)
    assert n >= 1
    phases = np.asarray(sol.friction_events.phase[:n])
    assert np.all(phases[:, 0] >= 2)  # car 1 is imposed: never evented
    assert phases[-1, 1] == 0.0  # car 2 stuck
    k = law.kinematics(sol.t, v0)
    np.testing.assert_allclose(np.asarray(sol.car1_position), np.asarray(k.position),
                               atol=1e-12)
    _check_the_friction_law(sol, cars=(2,))
    # No step in the wire force when the law stops (stiction keeps the sliding
    # value): car 2 is not jolted, unlike the tanh friction's release.
    m, m_tanh = sol.metrics(), smooth.metrics()
    assert m["car2_peak_acceleration"] == pytest.approx(
        m_tanh["car2_peak_acceleration"], rel=1e-3
    )
    assert m["car2_peak_jerk"] < 0.5 * m_tanh["car2_peak_jerk"]


def test_from_rest_a_torque_step_breaks_both_cars_away():
    """v0 = 0: both cars start stuck; a torque step breaks car 2 loose first (its
    wire slackens), then car 1 a few ms later, inside the same solver step as far as
    the first phase goes: each transition is its own event."""
    params, _ = df.paper_case("C", friction_model="stick_slip")
    sol = df.simulate(params, 0.0, lambda t, state, p: 0.0 * t + 1.0e5, duration=3.0)
    ev = sol.friction_events
    assert int(ev.count) == 2
    times, phases = np.asarray(ev.time[:2]), np.asarray(ev.phase[:2])
    assert 0 < times[0] < times[1] < 0.05
    np.testing.assert_array_equal(phases, [[0.0, 1.0], [1.0, 1.0]])
    _check_the_friction_law(sol)


def test_too_many_transitions_is_a_reported_failure():
    params, v0 = df.paper_case("A", friction_model="stick_slip")
    options = df.SolverOptions(max_friction_events=1)
    with pytest.raises(df.SimulationError, match="max_friction_events"):
        df.simulate(params, v0, LAW, duration=16.0, options=options)
    sol = df.simulate(params, v0, LAW, duration=16.0, options=options, throw=False)
    assert sol.result == df.RESULTS.friction_events_exhausted


def test_bad_friction_options_name_the_field_and_the_fix(tmp_path):
    with pytest.raises(df.DifffunInputError, match="did you mean 'stick_slip'"):
        df.paper(friction_model="stick-slip")
    with pytest.raises(df.DifffunInputError, match="static_friction.*>= rolling_friction"):
        df.paper(friction_model="stick_slip", static_friction=0.005).validate()
    with pytest.raises(df.DifffunInputError, match="needs static_friction"):
        df.paper(friction_model="stick_slip", rolling_friction=0.0).validate()
    with pytest.raises(df.DifffunInputError, match="tension-only wires"):
        df.paper(friction_model="stick_slip", tension_only=True).validate()
    base = df.paper_scenario("C")
    ss = df.Scenario(base.params.replace(friction_model="stick_slip"), base.initial_speed,
                     base.law, on=base.on, duration=base.duration)
    with pytest.raises(df.DifffunInputError, match="engine='fast'.*engine='core'"):
        df.sweep(ss, df.grid(passengers_1=[0.0, 75.0]), engine="fast")
    with pytest.raises(df.DifffunInputError, match="casadi_dynamics.*does not support"):
        df.export.casadi_dynamics(ss.params, ss.drive(), initial_speed=3.0)
    # The scenario file: [params] friction_model and static_friction.
    doc = {"case": "C", "params": {"friction_model": "stick_slip",
                                   "static_friction": 0.012},
           "law": {"kind": "cycloidal", "duration": 12.0}}
    sc = df.parse_scenario(doc)
    assert sc.params.friction_model == "stick_slip"
    assert float(sc.params.static_friction) == 0.012
    doc["params"]["friction_model"] = "stickslip"
    with pytest.raises(df.DifffunInputError, match=r"\[params\] friction_model.*did you mean"):
        df.parse_scenario(doc)
    log = tmp_path / "log.csv"
    log.write_text("t,capstan_angle\n" + "".join(f"{0.01 * i},0\n" for i in range(20)))
    with pytest.raises(df.DifffunInputError, match="identify does not support"):
        df.identify([str(log)], sc, fit=["wire_damping"])


def test_sweep_runs_stick_slip_on_the_core_engine():
    """sweep chooses the core engine (vmap of simulate) for stick-slip friction; its
    metrics are simulate's, also where the members have different transitions (one
    none at all: it starts at rest and the law keeps it there)."""
    params, v0 = df.paper_case("C", friction_model="stick_slip")
    base = df.Scenario(params, v0, LAW, on="capstan", duration=16.0)
    names = ["car1_peak_acceleration", "car1_residual_amplitude", "car2_stop_distance"]
    points = {"passengers_1": [150.0, 0.0], "initial_speed": [3.0, 0.0]}
    table = df.sweep(base, points, metrics=names,
                     devices=jax.devices()[:1])  # one executable to compile
    assert table.info["engine"] == "core"
    counts = []
    for i, (n, v) in enumerate(zip(*points.values(), strict=True)):
        one = df.simulate(params.replace(passengers_1=n), v, LAW, duration=16.0)
        counts.append(int(one.friction_events.count))
        m = one.metrics()
        for k in names:
            assert float(table.columns[k][i]) == pytest.approx(m[k], rel=1e-9, abs=1e-12)
    assert counts[0] > 0 and counts[1] == 0


def test_cli_simulate_reports_the_transitions(tmp_path, capsys):
    import json

    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    toml = tmp_path / "ss.toml"
    # The sweep test's first point, as a file (so the same compiled run).
    toml.write_text('case = "C"\n[params]\nfriction_model = "stick_slip"\n'
                    '[law]\nkind = "cycloidal"\nduration = 12.0\n'
                    '[run]\nduration = 16.0\n')
    out = tmp_path / "out"
    assert main(["simulate", str(toml), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    (name, events), = summary["friction_events"].items()
    assert events["static_friction"] == 0.01 and events["count"] >= 1
    assert len(events["time"]) == events["count"]
    assert summary["units"]["friction_events"]["time"] == "s"
    # the summary says which friction model ran (the parameters alone do not)
    assert summary["plant_options"]["friction_model"] == "stick_slip"
    assert summary["plant_options"]["static_friction"] is None
    units = summary["units"]["plant_options"]
    assert units["slack_force_scale"] == "N"
    for kind in (df.Gearbox, df.TrackProfile):  # a unit for every field written
        name = "gearbox" if kind is df.Gearbox else "track"
        assert set(units[name]) == {f.name for f in dataclasses.fields(kind)}
    capsys.readouterr()
    toml.write_text('[params]\nfriction_model = "coulomb"\n')
    assert main(["simulate", str(toml), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "friction_model" in err[0] and "stick_slip" in err[0]


def test_planner_impulses_see_the_phase_friction_and_the_balance_closes():
    """A law whose acceleration steps at its end (the planner's capstan speed jumps
    there): the impulse is the acceleration step's, as under tanh, not a friction
    that flips to sign(0) = 0 at the breakpoint (that made it 2,405 instead of
    3,939 N m s), and the power balance with the impulses' work closes."""
    law = df.ConstantDeceleration(0.25)
    sols = {}
    for model_name in ("tanh", "stick_slip"):
        params, v0 = df.paper_case("C", friction_model=model_name)
        sols[model_name] = df.plan(params, v0, law, duration=16.0, audit=True)
    np.testing.assert_allclose(np.asarray(sols["stick_slip"].torque_impulses),
                               np.asarray(sols["tanh"].torque_impulses), rtol=1e-5)
    assert float(df.power_balance(sols["stick_slip"])["relative_residual"]) < 1e-6
